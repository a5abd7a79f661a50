"""Reading and writing point clouds, meshes and depth images (all in metres)."""

from bagreg.io.depth import (
    CameraIntrinsics,
    depth_to_points,
    read_depth_image,
    read_intrinsics,
    write_depth_png,
)
from bagreg.io.formats import (
    POINT_CLOUD_SUFFIXES,
    read_mesh,
    read_off,
    read_point_cloud,
    read_scene,
    sample_mesh_surface,
)
from bagreg.io.ply import write_ply
from bagreg.io.types import Mesh, PointCloud

__all__ = [
    "POINT_CLOUD_SUFFIXES",
    "CameraIntrinsics",
    "Mesh",
    "PointCloud",
    "depth_to_points",
    "read_depth_image",
    "read_intrinsics",
    "read_mesh",
    "read_off",
    "read_point_cloud",
    "read_scene",
    "sample_mesh_surface",
    "write_depth_png",
    "write_ply",
]
