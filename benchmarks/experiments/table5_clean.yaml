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
# the shipped defaults (scripts/ship_weights.py says which training run each is)
weights:
  dcdnet: src/bagreg/weights/dcdnet_cpu_clean.pt
  pointnetlk: src/bagreg/weights/pointnetlk_cpu_clean.pt
  fmr: src/bagreg/weights/fmr_cpu_clean.pt
  dcp: src/bagreg/weights/dcp_cpu_clean.pt
  deepgmr: src/bagreg/weights/deepgmr_cpu_clean.pt
out: benchmarks/results/table5_clean
