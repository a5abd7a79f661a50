# The paper's Table 6: Gaussian noise (std 0.01, clipped at 0.05) on the source, clean-trained
# networks (the paper does not say it retrained for noise; neither do we, yet).
#   .venv/bin/python benchmarks/experiments/run.py benchmarks/experiments/table6_noise.yaml
title: "Table 6: ModelNet40, Gaussian noise"
kind: bench
paper_table: table6
protocol: noise
split: paper
limit: 1000
methods: [icp, goicp, fgr, ransac, pointnetlk, fmr, dcp, deepgmr, dcdnet, dcdnet+icp]
limits: {goicp: 100}
weights:
  dcdnet: training/dcdnet_cpu_clean/best.pt
  pointnetlk: training/pointnetlk_cpu_clean/best.pt
  fmr: training/fmr_cpu_clean/best.pt
  dcp: training/dcp_cpu_clean/best.pt
  deepgmr: training/deepgmr_cpu_clean/best.pt
out: benchmarks/results/table6_noise
