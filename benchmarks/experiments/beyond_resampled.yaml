# Source and template are different samples of the same surface (no point-to-point
# correspondence), which the paper does not test. Networks: clean-trained (transfer).
#   .venv/bin/python benchmarks/experiments/run.py benchmarks/experiments/beyond_resampled.yaml
title: "Beyond the paper: resampled (source and template sampled independently)"
kind: bench
protocol: resampled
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
out: benchmarks/results/beyond_resampled
