# Table 2 (unseen categories): as deepgmr_cpu_clean.yaml, trained on labels 0-19 only.
# DeepGMR (Yuan et al. 2020): learned Gaussian mixtures on rotation-invariant features,
# closed-form pose, one pass.
# cpu preset, ModelNet40 unseen split (labels 0-19: 4614 train / 500 val; labels 20-39: 1266 test), clean protocol, the same data, loss
# (pose + point distance) and optimiser as configs/dcdnet_cpu_clean.yaml; sized for two CPU
# cores. A time-limited run (--max-minutes) validates before it stops.
# bagreg train --config configs/deepgmr_cpu_unseen.yaml [--max-minutes M] [--resume runs/deepgmr_cpu_unseen/checkpoint.pt]
name: deepgmr_cpu_unseen
model_type: deepgmr
preset: cpu
loss:
  # no extra term: DeepGMR has none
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
