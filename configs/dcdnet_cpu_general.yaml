# DCDNet-Att, cpu preset with the paper's spatial attention, trained to generalise: pairs of the
# "general" protocol (bagreg.data.general_pairs): source and template sampled independently,
# each turned by a random rotation first (no upright prior), 384-1024 distinct points, a third
# cropped by a plane, half with noise; half the shapes from ModelNet40's categories 0-19 (the
# unseen split's training part, so categories 20-39 stay unseen for the benchmark), half
# procedural (superquadrics, unions of primitives, extrusions, sacks, cartons). The procedural
# families revolution, blob and tube are never trained on (benchmarks/generalisation/).
# Started from the clean model's weights where the tensors fit (init_partial; the spatial
# attention's query/key are new), feature fitting on (the pairs do not share points).
#   bagreg train --config configs/dcdnet_cpu_general.yaml [--resume runs/dcdnet_cpu_general/checkpoint.pt]
name: dcdnet_cpu_general
preset: cpu
init_weights: training/dcdnet_cpu_clean/best.pt
init_partial: true
loss:
  feature_weight: 0.1
data:
  split: unseen
  protocol: general
  val_limit: 200
  general:
    pairs_per_epoch: 4000
optim:
  lr: 0.0005
  batch_size: 16
  epochs: 20
  # 8 until epoch 6; validation flattened (epoch 5: 18.9 deg, 6: 19.2), so the step came at
  # epoch 6 when resumed for epoch 7 (a resume follows the config's schedule)
  lr_step_epochs: 6
  lr_gamma: 0.3
train_iterations: 4
eval_iterations: 6
threads: 1
checkpoint_minutes: 5
