# The half-space crop of RPM-Net (70% of each cloud kept, independently), noise 0.01: the
# protocol on which RPM-Net reports 1.71 deg and CFE 1.23 deg isotropic error. The networks
# are the clean-trained ones (their rows measure transfer); DCDNet-Att also has a row with
# its crop-fine-tuned weights (configs/dcdnet_cpu_crop.yaml), labelled.
#   .venv/bin/python benchmarks/experiments/run.py benchmarks/experiments/beyond_crop.yaml
title: "Beyond the paper: crop (RPM-Net's partial-visibility protocol)"
kind: bench
protocol: crop
split: paper
limit: 1000
# Go-ICP is left out: on partial views its untrimmed error never reaches the threshold and
# its search ran past a minute on the first pair; it needs trimming set per protocol.
methods: [icp, fgr, ransac, ransac+icp, pointnetlk, fmr, dcp, deepgmr, dcdnet, dcdnet+icp,
  dcdnet@crop, dcdnet@crop+icp]
labels:
  dcdnet@crop: "DCDNet-Att, crop-fine-tuned"
# the shipped defaults (scripts/ship_weights.py says which training run each is)
weights:
  dcdnet: src/bagreg/weights/dcdnet_cpu_clean.pt
  pointnetlk: src/bagreg/weights/pointnetlk_cpu_clean.pt
  fmr: src/bagreg/weights/fmr_cpu_clean.pt
  dcp: src/bagreg/weights/dcp_cpu_clean.pt
  deepgmr: src/bagreg/weights/deepgmr_cpu_clean.pt
  dcdnet@crop: src/bagreg/weights/dcdnet_cpu_crop.pt
out: benchmarks/results/beyond_crop
reported: "Published on this protocol (isotropic Error(R), degrees; PROTOCOL.md), not computed here: FGR 31.4, DCP-v2 12.6, RPM-Net 1.71 (Error(t) 0.018), RGM 1.56, CFE 1.23."
