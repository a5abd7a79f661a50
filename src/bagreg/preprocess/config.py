"""Settings of the preprocessing pipeline, in metres, one small section per stage."""

from __future__ import annotations

from dataclasses import dataclass, field

from bagreg.errors import ConfigError


@dataclass(frozen=True)
class CropConfig:
    #: axis-aligned box (camera frame) to keep, as (xmin, ymin, zmin); None keeps everything
    box_min: tuple[float, float, float] | None = None
    #: the box's (xmax, ymax, zmax)
    box_max: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if (self.box_min is None) != (self.box_max is None):
            raise ConfigError("crop: give both box_min and box_max, or neither")
        if self.box_min is not None and any(
            a >= b
            for a, b in zip(self.box_min, self.box_max, strict=True)  # type: ignore[arg-type]
        ):
            raise ConfigError(f"crop: box_min {self.box_min} must be below box_max {self.box_max}")


@dataclass(frozen=True)
class VoxelConfig:
    #: voxel edge in metres; 0 disables downsampling
    size: float = 0.004
    #: downsample only frames with more points than this
    min_points: int = 60000
    #: "open3d" (fast) or "numpy" (the reference)
    backend: str = "open3d"

    def __post_init__(self) -> None:
        if self.size < 0:
            raise ConfigError(f"voxel.size must be >= 0, got {self.size}")
        if self.backend not in ("numpy", "open3d"):
            raise ConfigError(f"voxel.backend must be numpy or open3d, got {self.backend!r}")


@dataclass(frozen=True)
class PlaneConfig:
    #: remove the dominant plane (pallet, conveyor, table)
    enabled: bool = True
    #: inlier distance to the plane, metres (structured-light noise is 1-3 mm at 2 m)
    distance: float = 0.01
    #: RANSAC hypotheses
    iterations: int = 500
    #: also remove everything on the far side of the plane (below a pallet, behind a table)
    remove_below: bool = True
    #: "numpy" (batched hypotheses, scored on a subset) or "open3d"
    backend: str = "numpy"
    seed: int = 0

    def __post_init__(self) -> None:
        if self.distance <= 0 or self.iterations < 1:
            raise ConfigError("plane: distance must be > 0 and iterations >= 1")
        if self.backend not in ("numpy", "open3d"):
            raise ConfigError(f"plane.backend must be numpy or open3d, got {self.backend!r}")


@dataclass(frozen=True)
class OutlierConfig:
    #: "statistical" (paper eq. 1), "radius" or "none"
    method: str = "statistical"
    #: neighbours per point for the statistical filter
    k: int = 20
    #: keep points within mean +- std_ratio * sigma (the paper's 3 sigma)
    std_ratio: float = 3.0
    #: "paper" (sigma over all neighbour distances, eq. 1) or "pcl" (sigma of per-point means)
    variant: str = "paper"
    #: radius filter: neighbourhood radius in metres and neighbours required
    radius: float = 0.01
    min_neighbors: int = 4

    def __post_init__(self) -> None:
        if self.method not in ("statistical", "radius", "none"):
            raise ConfigError(
                f"outliers.method must be statistical, radius or none, got {self.method!r}"
            )
        if self.k < 1 or self.std_ratio <= 0:
            raise ConfigError("outliers: k >= 1 and std_ratio > 0 are required")


@dataclass(frozen=True)
class ClusterConfig:
    #: "euclidean" (connected components within eps) or "dbscan" (Open3D)
    method: str = "euclidean"
    #: linking distance in metres
    eps: float = 0.015
    #: DBSCAN's core-point neighbour count
    min_points: int = 10
    #: clusters smaller than this are discarded as clutter
    min_size: int = 200
    #: clusters larger than this are discarded (0 means no limit)
    max_size: int = 0

    def __post_init__(self) -> None:
        if self.method not in ("euclidean", "dbscan"):
            raise ConfigError(f"cluster.method must be euclidean or dbscan, got {self.method!r}")
        if self.eps <= 0 or self.min_size < 1 or self.max_size < 0:
            raise ConfigError("cluster: eps > 0, min_size >= 1 and max_size >= 0 are required")


@dataclass(frozen=True)
class SamplingConfig:
    #: points per instance after farthest point sampling (the model's N); 0 disables it
    num_points: int = 1024
    #: seed of the random start point
    seed: int = 0
    #: "open3d" or "numpy"
    backend: str = "open3d"


@dataclass(frozen=True)
class PreprocessConfig:
    crop: CropConfig = field(default_factory=CropConfig)
    voxel: VoxelConfig = field(default_factory=VoxelConfig)
    plane: PlaneConfig = field(default_factory=PlaneConfig)
    outliers: OutlierConfig = field(default_factory=OutlierConfig)
    cluster: ClusterConfig = field(default_factory=ClusterConfig)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    #: scenes whose extent exceeds this (metres) are taken to be in millimetres and refused
    max_extent_m: float = 30.0
