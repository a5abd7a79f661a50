"""Preprocessing of camera frames (the paper's section 2): crop, voxel grid, RANSAC plane
removal, statistical outlier removal, clustering into instances, farthest point sampling."""

from bagreg.preprocess.cluster import dbscan_labels, euclidean_cluster_labels
from bagreg.preprocess.config import (
    ClusterConfig,
    CropConfig,
    OutlierConfig,
    PlaneConfig,
    PreprocessConfig,
    SamplingConfig,
    VoxelConfig,
)
from bagreg.preprocess.outliers import (
    knn_distances,
    radius_outlier_mask,
    statistical_outlier_mask,
)
from bagreg.preprocess.pipeline import (
    BELOW,
    CLUTTER,
    OUTLIER,
    PLANE,
    Instance,
    SceneSegmentation,
    check_scene_units,
    preprocess,
)
from bagreg.preprocess.plane import PlaneFit, fit_plane_lsq, segment_plane
from bagreg.preprocess.sampling import (
    farthest_point_sampling,
    farthest_point_sampling_reference,
    voxel_downsample,
)

__all__ = [
    "BELOW",
    "CLUTTER",
    "OUTLIER",
    "PLANE",
    "ClusterConfig",
    "CropConfig",
    "Instance",
    "OutlierConfig",
    "PlaneConfig",
    "PlaneFit",
    "PreprocessConfig",
    "SamplingConfig",
    "SceneSegmentation",
    "VoxelConfig",
    "check_scene_units",
    "dbscan_labels",
    "euclidean_cluster_labels",
    "farthest_point_sampling",
    "farthest_point_sampling_reference",
    "fit_plane_lsq",
    "knn_distances",
    "preprocess",
    "radius_outlier_mask",
    "segment_plane",
    "statistical_outlier_mask",
    "voxel_downsample",
]
