# The paper's Table 5: every method on the clean protocol (the same points in both clouds).
#   .venv/bin/python benchmarks/experiments/run.py benchmarks/experiments/table5_clean.yaml
title: "Table 5: ModelNet40, clean"
kind: bench
paper_table: table5
protocol: clean
split: paper
limit: 1000
methods: [icp, goicp, fgr, ransac, pointnetlk, fmr, dcp, deepgmr, dcdnet, dcdnet+icp]
# Go-ICP takes seconds per pair here: the first 100 pairs only
limits: {goicp: 100}
weights:
  dcdnet: training/dcdnet_cpu_clean/best.pt
  pointnetlk: training/pointnetlk_cpu_clean/best.pt
  fmr: training/fmr_cpu_clean/best.pt
  dcp: training/dcp_cpu_clean/best.pt
  deepgmr: training/deepgmr_cpu_clean/best.pt
out: benchmarks/results/table5_clean
