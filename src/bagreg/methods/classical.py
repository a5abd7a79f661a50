"""Classical registration methods on Open3D."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from bagreg.methods.base import Alignment, RegistrationMethod, median_spacing


def _o3d_cloud(points: np.ndarray):  # -> open3d.geometry.PointCloud
    import open3d as o3d

    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))


def cloud_radius(points: np.ndarray) -> float:
    """RMS distance of the points from their centroid: the scale ICP thresholds are relative to."""
    return float(np.sqrt(((points - points.mean(axis=0)) ** 2).sum(axis=1).mean()))


def centroid_init(source: np.ndarray, template: np.ndarray) -> np.ndarray:
    """The translation-only guess that puts the source centroid on the template centroid."""
    T = np.eye(4)
    T[:3, 3] = template.mean(axis=0) - source.mean(axis=0)
    return T


@dataclass
class ICP(RegistrationMethod):
    """Iterative closest point (Open3D), point-to-point or point-to-plane, coarse to fine.

    Without ``init`` it starts from the centroid alignment. Each stage's maximum
    correspondence distance is a multiple of the template's RMS radius, so the same settings
    work in metres and for unit-sphere ModelNet shapes. ICP is local: it converges to the
    nearest minimum and fails for large initial rotations (tens of degrees on symmetric or
    elongated shapes); pair it with a global method (``--refine icp``) for those.

    Attributes:
        stages: maximum correspondence distances, in template radii, one ICP run each.
        max_iterations: iterations per stage.
        point_to_plane: minimise point-to-plane distances (needs template normals, estimated
            here from ``normal_neighbours`` neighbours).
    """

    stages: tuple[float, ...] = (0.5, 0.15, 0.05)
    max_iterations: int = 60
    point_to_plane: bool = False
    normal_neighbours: int = 20

    name: ClassVar[str] = "icp"
    description: ClassVar[str] = "ICP point-to-point (Open3D), coarse-to-fine, local"
    requires: ClassVar[tuple[str, ...]] = ("open3d",)

    def _align(
        self, source: np.ndarray, template: np.ndarray, init: np.ndarray | None
    ) -> Alignment:
        import open3d as o3d

        reg = o3d.pipelines.registration
        src, tmpl = _o3d_cloud(source), _o3d_cloud(template)
        if self.point_to_plane:
            radius = 4.0 * median_spacing(template)
            tmpl.estimate_normals(
                o3d.geometry.KDTreeSearchParamHybrid(radius, self.normal_neighbours)
            )
            estimation = reg.TransformationEstimationPointToPlane()
        else:
            estimation = reg.TransformationEstimationPointToPoint()
        T = centroid_init(source, template) if init is None else init
        scale = cloud_radius(template)
        iterations, converged = 0, False
        criteria = reg.ICPConvergenceCriteria(1e-9, 1e-9, self.max_iterations)
        for factor in self.stages:
            res = reg.registration_icp(src, tmpl, factor * scale, T, estimation, criteria)
            if len(res.correspondence_set) < 3:
                break  # nothing within reach at this scale: keep the previous estimate
            T = np.asarray(res.transformation)
            # Open3D does not expose the iteration count; bound it by the budget.
            iterations += self.max_iterations
            converged = True
        return Alignment(T, converged, iterations)


@dataclass
class ICPPointToPlane(ICP):
    point_to_plane: bool = True
    name: ClassVar[str] = "icp_plane"
    description: ClassVar[str] = "ICP point-to-plane (Open3D), coarse-to-fine, local"


def fpfh_features(points: np.ndarray, voxel: float):  # -> (o3d PointCloud, o3d Feature)
    """Voxel-downsampled cloud with normals and its FPFH descriptors (Open3D), with the
    radii of Open3D's global registration example: normals at 2 voxels, FPFH at 5."""
    import open3d as o3d

    pc = _o3d_cloud(points).voxel_down_sample(voxel)
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(2.0 * voxel, 30))
    feat = o3d.pipelines.registration.compute_fpfh_feature(
        pc, o3d.geometry.KDTreeSearchParamHybrid(5.0 * voxel, 100)
    )
    return pc, feat


@dataclass
class FeatureMethod(RegistrationMethod):
    """Shared settings of the FPFH-based global methods.

    Attributes:
        voxel_factor: voxel size as a fraction of the template's RMS radius (0.05 is 2.5 cm on
            a 0.5 m bag and 0.03 on a unit ModelNet shape).
    """

    voxel_factor: float = 0.05
    requires: ClassVar[tuple[str, ...]] = ("open3d",)

    def _features(self, source: np.ndarray, template: np.ndarray):
        voxel = self.voxel_factor * cloud_radius(template)
        return voxel, fpfh_features(source, voxel), fpfh_features(template, voxel)


@dataclass
class FGR(FeatureMethod):
    """Fast Global Registration (Zhou et al. 2016) on FPFH correspondences (Open3D).

    Global (no initial guess needed) but needs distinctive local geometry: it degrades on
    noisy, smooth or symmetric shapes, and on sparse clouds where FPFH is unstable.
    """

    name: ClassVar[str] = "fgr"
    description: ClassVar[str] = "Fast Global Registration on FPFH (Open3D), global"

    def _align(
        self, source: np.ndarray, template: np.ndarray, init: np.ndarray | None
    ) -> Alignment:
        import open3d as o3d

        voxel, (src, fs), (tmpl, ft) = self._features(source, template)
        reg = o3d.pipelines.registration
        res = reg.registration_fgr_based_on_feature_matching(
            src,
            tmpl,
            fs,
            ft,
            reg.FastGlobalRegistrationOption(maximum_correspondence_distance=1.5 * voxel),
        )
        return Alignment(np.asarray(res.transformation), len(res.correspondence_set) >= 3, 64)


@dataclass
class RANSAC(FeatureMethod):
    """RANSAC on FPFH correspondences with edge-length and distance checks (Open3D).

    Global and robust to outliers, slower than FGR; seeded for repeatable results.

    Attributes:
        max_iterations: RANSAC hypotheses.
        confidence: stop early at this confidence.
        seed: Open3D's random seed.
    """

    max_iterations: int = 100_000
    confidence: float = 0.999
    seed: int = 0

    name: ClassVar[str] = "ransac"
    description: ClassVar[str] = "RANSAC on FPFH (Open3D), global"

    def _align(
        self, source: np.ndarray, template: np.ndarray, init: np.ndarray | None
    ) -> Alignment:
        import open3d as o3d

        o3d.utility.random.seed(self.seed)
        voxel, (src, fs), (tmpl, ft) = self._features(source, template)
        reg = o3d.pipelines.registration
        dist = 1.5 * voxel
        res = reg.registration_ransac_based_on_feature_matching(
            src,
            tmpl,
            fs,
            ft,
            True,
            dist,
            reg.TransformationEstimationPointToPoint(False),
            3,
            [
                reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
                reg.CorrespondenceCheckerBasedOnDistance(dist),
            ],
            reg.RANSACConvergenceCriteria(self.max_iterations, self.confidence),
        )
        return Alignment(
            np.asarray(res.transformation), len(res.correspondence_set) >= 3, self.max_iterations
        )
