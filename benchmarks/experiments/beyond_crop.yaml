# The half-space crop of RPM-Net (70% of each cloud kept, independently), noise 0.01: the
# protocol on which RPM-Net reports 1.71 deg and CFE 1.23 deg isotropic error. The networks
# are the clean-trained ones (no crop training yet): their rows measure transfer, not
# what a crop-trained model reaches.
#   .venv/bin/python benchmarks/experiments/run.py benchmarks/experiments/beyond_crop.yaml
title: "Beyond the paper: crop (RPM-Net's partial-visibility protocol)"
kind: bench
protocol: crop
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
out: benchmarks/results/beyond_crop
reported: "Published on this protocol (isotropic Error(R), degrees; PROTOCOL.md), not computed here: FGR 31.4, DCP-v2 12.6, RPM-Net 1.71 (Error(t) 0.018), RGM 1.56, CFE 1.23."
