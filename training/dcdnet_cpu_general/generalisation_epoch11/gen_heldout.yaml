# Generalisation (issue: DCDNet-Att that works on data it was not trained on): every method on
# the same pairs; split heldout_shapes, protocol heldout. heldout_shapes: the procedural families revolution,
# blob and tube (bagreg.data.shapes), which no model trained on; unseen: ModelNet40 categories
# 20-39, which neither the general model nor the *_unseen baselines saw.
#   .venv/bin/python benchmarks/experiments/run.py benchmarks/experiments/generalisation_heldout.yaml
title: "Generalisation: heldout_shapes, heldout"
kind: bench
protocol: heldout
split: heldout_shapes
limit: 60
methods: [dcdnet@general, dcdnet@general+icp]
weights:
  dcdnet: src/bagreg/weights/dcdnet_cpu_clean.pt
  # the general model is still in training (training/dcdnet_cpu_general/); not shipped yet
  dcdnet@general: training/dcdnet_cpu_general/best.pt  # epoch 11
  pointnetlk: src/bagreg/weights/pointnetlk_cpu_clean.pt
  fmr: src/bagreg/weights/fmr_cpu_clean.pt
  dcp: src/bagreg/weights/dcp_cpu_clean.pt
  deepgmr: src/bagreg/weights/deepgmr_cpu_clean.pt
out: /tmp/gen11/gen_heldout
