"""bagreg: packaging-bag positioning for robot grasping by point cloud registration."""

__version__ = "0.1.0"
