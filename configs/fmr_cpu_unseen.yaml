# Table 2 (unseen categories): as fmr_cpu_clean.yaml, trained on labels 0-19 only.
# FMR (Huang et al. 2020), semi-supervised: PointNetLK's solver on an encoder trained with a
# decoder (Chamfer reconstruction) and the feature-metric residual, plus the pose loss.
# cpu preset, ModelNet40 unseen split (labels 0-19: 4614 train / 500 val; labels 20-39: 1266 test), clean protocol, the same data, loss
# (pose + point distance) and optimiser as configs/dcdnet_cpu_clean.yaml; sized for two CPU
# cores. A time-limited run (--max-minutes) validates before it stops.
# bagreg train --config configs/fmr_cpu_unseen.yaml [--max-minutes M] [--resume runs/fmr_cpu_unseen/checkpoint.pt]
name: fmr_cpu_unseen
model_type: fmr
preset: cpu
loss:
  # weight of FMR's own term (reconstruction + feature-metric residual)
  feature_weight: 1.0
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
train_iterations: 5
eval_iterations: 10
threads: 1
checkpoint_minutes: 5
