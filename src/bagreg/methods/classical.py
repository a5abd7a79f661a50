"""Classical registration methods: ICP, FGR and RANSAC on Open3D, Go-ICP on py-goicp."""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from bagreg.methods.base import Alignment, PreparedTemplate, RegistrationMethod, median_spacing
from bagreg.stdio import import_open3d


def _o3d_cloud(points: np.ndarray):  # -> open3d.geometry.PointCloud
    o3d = import_open3d()

    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))


def cloud_radius(points: np.ndarray) -> float:
    """RMS distance of the points from their centroid: the scale ICP thresholds are relative to."""
    return float(np.sqrt(((points - points.mean(axis=0)) ** 2).sum(axis=1).mean()))


def centroid_init(source: np.ndarray, template: np.ndarray) -> np.ndarray:
    """The translation-only guess that puts the source centroid on the template centroid."""
    T = np.eye(4)
    T[:3, 3] = template.mean(axis=0) - source.mean(axis=0)
    return T


class IcpTarget(NamedTuple):
    """What ICP builds from a template: the Open3D target (with normals for point-to-plane)
    and the template's RMS radius, the unit of the stages."""

    cloud: Any  # open3d.geometry.PointCloud
    radius: float


@dataclass
class ICP(RegistrationMethod):
    """Iterative closest point (Open3D), point-to-point or point-to-plane, coarse to fine.

    Without ``init`` it starts from the centroid alignment. Each stage's maximum
    correspondence distance is a multiple of the template's RMS radius, so the same settings
    work in metres and for unit-sphere ModelNet shapes. ICP is local: it converges to the
    nearest minimum and fails for large initial rotations (tens of degrees on symmetric or
    elongated shapes); pair it with a global method (``--refine icp``) for those. On a
    ``PreparedTemplate`` the target and its normals are built once (``prepare``).

    Attributes:
        stages: maximum correspondence distances, in template radii, one ICP run each.
        max_iterations: iterations per stage.
        point_to_plane: minimise point-to-plane distances (needs template normals, estimated
            here from ``normal_neighbours`` neighbours).
        relative_fitness, relative_rmse: a stage ends when an iteration changes the fitness
            or the RMSE by less than this (relative), or after ``max_iterations``.
    """

    stages: tuple[float, ...] = (0.5, 0.15, 0.05)
    max_iterations: int = 60
    point_to_plane: bool = False
    normal_neighbours: int = 20
    relative_fitness: float = 1e-9
    relative_rmse: float = 1e-9

    name: ClassVar[str] = "icp"
    description: ClassVar[str] = "ICP point-to-point (Open3D), coarse-to-fine, local"
    requires: ClassVar[tuple[str, ...]] = ("open3d",)

    def _state_key(self) -> Hashable:
        return ("icp", self.point_to_plane, self.normal_neighbours)

    def _build_state(self, template: np.ndarray) -> IcpTarget:
        o3d = import_open3d()

        tmpl = _o3d_cloud(template)
        if self.point_to_plane:
            radius = 4.0 * median_spacing(template)
            tmpl.estimate_normals(
                o3d.geometry.KDTreeSearchParamHybrid(radius, self.normal_neighbours)
            )
        return IcpTarget(tmpl, cloud_radius(template))

    def _align(
        self, source: np.ndarray, template: np.ndarray, init: np.ndarray | None
    ) -> Alignment:
        return self._icp(source, template, self._build_state(template), init)

    def _align_prepared(
        self, source: np.ndarray, template: PreparedTemplate, init: np.ndarray | None
    ) -> Alignment:
        target = template.state(self._state_key(), self._build_state)
        return self._icp(source, template.points, target, init)

    def _icp(
        self, source: np.ndarray, template: np.ndarray, target: IcpTarget, init: np.ndarray | None
    ) -> Alignment:
        o3d = import_open3d()

        reg = o3d.pipelines.registration
        if self.point_to_plane:
            estimation = reg.TransformationEstimationPointToPlane()
        else:
            estimation = reg.TransformationEstimationPointToPoint()
        src = _o3d_cloud(source)
        T = centroid_init(source, template) if init is None else init
        iterations, converged = 0, False
        criteria = reg.ICPConvergenceCriteria(
            self.relative_fitness, self.relative_rmse, self.max_iterations
        )
        for factor in self.stages:
            res = reg.registration_icp(
                src, target.cloud, factor * target.radius, T, estimation, criteria
            )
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
    o3d = import_open3d()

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
        voxel_factor: voxel size as a fraction of the template's RMS radius. Each method's
            default was chosen once on the validation split, clean and noisy pairs
            (benchmarks/results/tune_fpfh.md): FGR 0.12, RANSAC 0.08.
    """

    voxel_factor: float = 0.08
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

    voxel_factor: float = 0.12
    #: Open3D's random seed (FGR's tuple test samples at random): repeatable results
    seed: int = 0

    name: ClassVar[str] = "fgr"
    description: ClassVar[str] = "Fast Global Registration on FPFH (Open3D), global"

    def _align(
        self, source: np.ndarray, template: np.ndarray, init: np.ndarray | None
    ) -> Alignment:
        o3d = import_open3d()

        o3d.utility.random.seed(self.seed)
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
        o3d = import_open3d()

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


_STDOUT_LOCK = threading.Lock()


@contextlib.contextmanager
def _quiet_stdout():
    """Silences what C++ code prints on file descriptor 1 (Go-ICP reports every bound
    improvement there); one registration at a time holds it."""
    with _STDOUT_LOCK:
        sys.stdout.flush()
        saved = os.dup(1)
        try:
            with open(os.devnull, "wb") as null:
                os.dup2(null.fileno(), 1)
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


@dataclass
class GoICP(RegistrationMethod):
    """Go-ICP (Yang et al. 2016): branch-and-bound over all of SO(3) and a translation cube,
    with ICP inside; globally optimal for the trimmed L2 error (the PyPI ``py-goicp`` build).

    The clouds are centred (source on its centroid, template on its own) and scaled together
    into the unit ball, as Go-ICP requires; the search covers every rotation and a residual
    translation of +-``translation_range`` (in units of that ball). Runtime grows with the
    data points and with how tight ``mse_threshold`` is: seconds per pair here, not
    milliseconds. It stops at the first solution under the threshold, so on symmetric shapes
    it may return a symmetric twin.

    Attributes:
        data_points: source points used (farthest point sampling); Go-ICP's cost is linear in it.
        mse_threshold: stop when the mean squared error (normalised units) is below this.
        trim_fraction: fraction of source points treated as outliers (0: none).
        translation_range: half-width of the translation search cube (normalised units).
        dt_size: distance-transform grid cells per side. Go-ICP's default of 300 costs 30 s
            of distance transform per pair here; 100 costs 0.5 s (the bounds get looser, the
            ICP inside still works on the exact points).
    """

    data_points: int = 500
    mse_threshold: float = 1e-3
    trim_fraction: float = 0.0
    translation_range: float = 0.5
    dt_size: int = 100

    name: ClassVar[str] = "goicp"
    description: ClassVar[str] = "Go-ICP (py-goicp), globally optimal, slow"
    requires: ClassVar[tuple[str, ...]] = ("py_goicp",)

    @classmethod
    def availability(cls) -> tuple[bool, str]:
        ok, why = super().availability()
        if not ok:
            return False, why + "; `make goicp` installs it (see the README)"
        return ok, why

    def _align(
        self, source: np.ndarray, template: np.ndarray, init: np.ndarray | None
    ) -> Alignment:
        import py_goicp

        from bagreg.preprocess.sampling import farthest_point_sampling

        src = source if init is None else source @ init[:3, :3].T + init[:3, 3]
        if len(src) > self.data_points:
            src = src[farthest_point_sampling(src, self.data_points, 0)]
        c_s, c_t = src.mean(axis=0), template.mean(axis=0)
        scale = max(
            float(np.linalg.norm(src - c_s, axis=1).max()),
            float(np.linalg.norm(template - c_t, axis=1).max()),
        )
        data, model = (src - c_s) / scale, (template - c_t) / scale

        def points(a: np.ndarray) -> list:
            return [py_goicp.POINT3D(float(x), float(y), float(z)) for x, y, z in a]

        g = py_goicp.GoICP()
        g.loadModelAndData(len(model), points(model), len(data), points(data))
        g.setDTSizeAndFactor(self.dt_size, 2.0)
        rot = py_goicp.ROTNODE()
        rot.a = rot.b = rot.c = -np.pi
        rot.w = 2 * np.pi
        tr = py_goicp.TRANSNODE()
        tr.x = tr.y = tr.z = -self.translation_range
        tr.w = 2 * self.translation_range
        g.setInitNodeRot(rot)
        g.setInitNodeTrans(tr)
        g.MSEThresh = self.mse_threshold
        g.trimFraction = self.trim_fraction
        g.doTrim = self.trim_fraction > 0
        with _quiet_stdout():
            g.BuildDT()
            g.Register()
        R = np.asarray(g.optimalRotation(), dtype=np.float64)
        t_n = np.asarray(g.optimalTranslation(), dtype=np.float64)
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = c_t - R @ c_s + scale * t_n  # model = R data + t in normalised units
        if init is not None:
            T = T @ init
        return Alignment(T, True, 0)
