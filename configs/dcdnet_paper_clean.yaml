# DCDNet-Att as the paper trained it: paper widths, Adam lr 1e-4 x0.1 every 50 epochs,
# 300 epochs, batch 64, seed 1234, 7500/1000/1000 split. A GPU job (--device cuda).
name: dcdnet_paper_clean
preset: paper
data:
  split: paper
  protocol: clean
  val_limit: 1000
optim:
  lr: 0.0001
  batch_size: 64
  epochs: 300
  lr_step_epochs: 50
  lr_gamma: 0.1
train_iterations: 2
eval_iterations: 6
