# The paper's Table 6: Gaussian noise (std 0.01, clipped at 0.05) on the source. Every network
# is the clean-trained one (the paper does not say it retrained for noise); DCDNet-Att also has
# a row with its noise-fine-tuned weights (configs/dcdnet_cpu_noise.yaml), labelled: the
# baselines have no noise-trained counterpart, so compare that row with care.
#   .venv/bin/python benchmarks/experiments/run.py benchmarks/experiments/table6_noise.yaml
title: "Table 6: ModelNet40, Gaussian noise"
kind: bench
paper_table: table6
protocol: noise
split: paper
limit: 1000
methods: [icp, goicp, fgr, ransac, pointnetlk, fmr, dcp, deepgmr, dcdnet, dcdnet+icp, dcdnet@noise,
  dcdnet@noise+icp]
labels:
  dcdnet@noise: "DCDNet-Att, noise-fine-tuned"
limits: {goicp: 100}
# the shipped defaults (scripts/ship_weights.py says which training run each is)
weights:
  dcdnet: src/bagreg/weights/dcdnet_cpu_clean.pt
  pointnetlk: src/bagreg/weights/pointnetlk_cpu_clean.pt
  fmr: src/bagreg/weights/fmr_cpu_clean.pt
  dcp: src/bagreg/weights/dcp_cpu_clean.pt
  deepgmr: src/bagreg/weights/deepgmr_cpu_clean.pt
  dcdnet@noise: src/bagreg/weights/dcdnet_cpu_noise.pt
out: benchmarks/results/table6_noise
