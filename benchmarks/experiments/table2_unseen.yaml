# The paper's Table 2: unseen categories. Networks trained on labels 0-19 of ModelNet40
# (the `unseen` split's training part) and tested on the shapes of labels 20-39.
#   train each: bagreg train --config configs/<method>_cpu_unseen.yaml
#   .venv/bin/python benchmarks/experiments/run.py benchmarks/experiments/table2_unseen.yaml
title: "Table 2: ModelNet40, unseen categories"
kind: bench
paper_table: table2
protocol: clean
split: unseen
limit: 1000
methods: [icp, goicp, fgr, ransac, pointnetlk, fmr, dcp, deepgmr, dcdnet, dcdnet+icp]
limits: {goicp: 100}
weights:
  dcdnet: training/dcdnet_cpu_unseen/best.pt
  pointnetlk: training/pointnetlk_cpu_unseen/best.pt
  fmr: training/fmr_cpu_unseen/best.pt
  dcp: training/dcp_cpu_unseen/best.pt
  deepgmr: training/deepgmr_cpu_unseen/best.pt
out: benchmarks/results/table2_unseen
