# Table 2 (unseen categories): as dcp_cpu_clean.yaml, trained on labels 0-19 only.
# DCP-v2 (Wang and Solomon 2019): DGCNN + transformer + soft matching + SVD, one pass.
# cpu preset, ModelNet40 unseen split (labels 0-19: 4614 train / 500 val; labels 20-39: 1266 test), clean protocol, the same data, loss
# (pose + point distance) and optimiser as configs/dcdnet_cpu_clean.yaml; sized for two CPU
# cores. A time-limited run (--max-minutes) validates before it stops.
# bagreg train --config configs/dcp_cpu_unseen.yaml [--max-minutes M] [--resume runs/dcp_cpu_unseen/checkpoint.pt]
name: dcp_cpu_unseen
model_type: dcp
preset: cpu
loss:
  # no extra term: DCP has none
  feature_weight: 0.0
data:
  split: unseen
  protocol: clean
  val_limit: 300
optim:
  lr: 0.001
  batch_size: 16
  epochs: 12
  lr_step_epochs: 4
  lr_gamma: 0.3
train_iterations: 1
eval_iterations: 1
threads: 1
checkpoint_minutes: 5
