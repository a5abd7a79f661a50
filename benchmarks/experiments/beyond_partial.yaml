# Partial overlap (PROTOCOL.md's partial protocol). Networks: clean-trained (transfer).
#   .venv/bin/python benchmarks/experiments/run.py benchmarks/experiments/beyond_partial.yaml
title: "Beyond the paper: partial overlap"
kind: bench
protocol: partial
split: paper
limit: 1000
methods: [icp, goicp, fgr, ransac, ransac+icp, pointnetlk, fmr, dcp, deepgmr, dcdnet, dcdnet+icp]
limits: {goicp: 100}
weights:
  dcdnet: training/dcdnet_cpu_clean/best.pt
  pointnetlk: training/pointnetlk_cpu_clean/best.pt
  fmr: training/fmr_cpu_clean/best.pt
  dcp: training/dcp_cpu_clean/best.pt
  deepgmr: training/deepgmr_cpu_clean/best.pt
out: benchmarks/results/beyond_partial
