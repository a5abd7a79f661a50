# The paper's Tables 3-4 (Figures 6-7): DCDNet-Att errors after 1..7 iterations, one run.
#   .venv/bin/python benchmarks/experiments/run.py benchmarks/experiments/table34_iterations.yaml
title: "Tables 3-4: DCDNet-Att by iteration count, clean"
kind: iterations
paper_table: table3_4
protocol: clean
split: paper
limit: 1000
iterations: 7
weights:
  dcdnet: src/bagreg/weights/dcdnet_cpu_clean.pt
out: benchmarks/results/table34_iterations
