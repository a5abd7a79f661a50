# Source and template are different samples of the same surface (no point-to-point
# correspondence), which the paper does not test. Networks: clean-trained (transfer).
#   .venv/bin/python benchmarks/experiments/run.py benchmarks/experiments/beyond_resampled.yaml
title: "Beyond the paper: resampled (source and template sampled independently)"
kind: bench
protocol: resampled
split: paper
limit: 1000
# Go-ICP is left out: on partial views its untrimmed error never reaches the threshold and
# its search ran past a minute on the first pair; it needs trimming set per protocol.
methods: [icp, fgr, ransac, ransac+icp, pointnetlk, fmr, dcp, deepgmr, dcdnet, dcdnet+icp]
# the shipped defaults (scripts/ship_weights.py says which training run each is)
weights:
  dcdnet: src/bagreg/weights/dcdnet_cpu_clean.pt
  pointnetlk: src/bagreg/weights/pointnetlk_cpu_clean.pt
  fmr: src/bagreg/weights/fmr_cpu_clean.pt
  dcp: src/bagreg/weights/dcp_cpu_clean.pt
  deepgmr: src/bagreg/weights/deepgmr_cpu_clean.pt
out: benchmarks/results/beyond_resampled
