# Partial overlap (PROTOCOL.md's partial protocol). Networks: clean-trained (transfer).
#   .venv/bin/python benchmarks/experiments/run.py benchmarks/experiments/beyond_partial.yaml
title: "Beyond the paper: partial overlap"
kind: bench
protocol: partial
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
out: benchmarks/results/beyond_partial
