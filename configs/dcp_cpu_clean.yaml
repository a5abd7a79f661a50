# DCP-v2 (Wang and Solomon 2019): DGCNN + transformer + soft matching + SVD, one pass.
# cpu preset, ModelNet40 paper split (7500/1000/1000), clean protocol, the same data, loss
# (pose + point distance) and optimiser as configs/dcdnet_cpu_clean.yaml; sized for two CPU
# cores. A time-limited run (--max-minutes) validates before it stops.
# bagreg train --config configs/dcp_cpu_clean.yaml [--max-minutes M] [--resume runs/dcp_cpu_clean/checkpoint.pt]
name: dcp_cpu_clean
model_type: dcp
preset: cpu
loss:
  # no extra term: DCP has none
  feature_weight: 0.0
data:
  split: paper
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
threads: 2
checkpoint_minutes: 5
