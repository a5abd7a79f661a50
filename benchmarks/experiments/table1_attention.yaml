# The paper's Table 1: the attention ablation (none, spatial S, channel C, S then C, C then S),
# clean protocol. Each variant trained from scratch for the same short budget, 170 steps of
# 16 pairs (configs/dcdnet_cpu_att_*.yaml, one thread), its last weights (final.pt) evaluated
# with the 2 iterations it was trained with:
#   bash benchmarks/experiments/train_table1.sh
#   .venv/bin/python benchmarks/experiments/run.py benchmarks/experiments/table1_attention.yaml
title: "Table 1: attention ablation, ModelNet40, clean"
kind: bench
paper_table: table1
protocol: clean
split: paper
limit: 1000
methods: [dcdnet@none, dcdnet@s, dcdnet@c, dcdnet@s_c, dcdnet@c_s]
labels:
  dcdnet@none: "DCDNet, no attention"
  dcdnet@s: "DCDNet, S (spatial)"
  dcdnet@c: "DCDNet, C (channel)"
  dcdnet@s_c: "DCDNet, S then C"
  dcdnet@c_s: "DCDNet-Att, C then S (the paper's)"
options:
  dcdnet: {iterations: 2}
weights:
  dcdnet@none: training/dcdnet_cpu_att_none/final.pt
  dcdnet@s: training/dcdnet_cpu_att_s/final.pt
  dcdnet@c: training/dcdnet_cpu_att_c/final.pt
  dcdnet@s_c: training/dcdnet_cpu_att_s_c/final.pt
  dcdnet@c_s: training/dcdnet_cpu_att_c_s/final.pt
out: benchmarks/results/table1_attention
