# Preprocessing for a sack-picking cell: a camera 1.5-2.5 m above a pallet or conveyor.
# 1.5 cm voxels leave about 3000 points on the top of a 0.80 x 0.50 m sack (the network
# samples 1024), and bring a 640x480 frame under 150 ms on two cores (benchmarks/bm_preprocess.py).
voxel:
  size: 0.015
  min_points: 60000
plane:
  distance: 0.01
outliers:
  method: statistical
  k: 10
  std_ratio: 3.0
cluster:
  eps: 0.0375
  min_size: 200
