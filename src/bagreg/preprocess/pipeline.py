"""The preprocessing pipeline: camera frame -> one clean, fixed-size cloud per object.

crop -> voxel grid (large frames) -> RANSAC plane removal -> outlier removal -> clustering
-> farthest point sampling per instance. Each stage is a function of its own module; this
module only chains them, records what each removed and how long it took.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from bagreg.errors import BagregError
from bagreg.preprocess.cluster import dbscan_labels, euclidean_cluster_labels
from bagreg.preprocess.config import PreprocessConfig
from bagreg.preprocess.outliers import radius_outlier_mask, statistical_outlier_mask
from bagreg.preprocess.plane import PlaneFit, segment_plane
from bagreg.preprocess.sampling import farthest_point_sampling, voxel_downsample

# Labels of points that belong to no instance.
PLANE, BELOW, OUTLIER, CLUTTER = -1, -2, -3, -4
LABEL_NAMES = {PLANE: "plane", BELOW: "below plane", OUTLIER: "outlier", CLUTTER: "clutter"}


class Instance(NamedTuple):
    """One object found in the scene.

    Attributes:
        points: ``(M, 3)`` its points in the processed cloud (camera frame).
        indices: ``(M,)`` their indices into ``SceneSegmentation.points``.
        sampled: ``(n, 3)`` farthest point sample (``n = sampling.num_points``), or the
            points themselves when sampling is disabled.
        height: its highest point's distance above the plane (0 without a plane), metres.
        centroid: ``(3,)``.
    """

    points: np.ndarray
    indices: np.ndarray
    sampled: np.ndarray
    height: float
    centroid: np.ndarray


class SceneSegmentation(NamedTuple):
    """The pipeline's result.

    Attributes:
        points: ``(P, 3)`` the cloud after crop and voxel downsampling.
        labels: ``(P,)`` instance index, or PLANE / BELOW / OUTLIER / CLUTTER.
        plane: the background plane, or ``None`` when disabled.
        instances: objects, highest first (top layer first).
        timings_ms: wall time of each stage.
        warnings: what the user should know (too few points, everything on the plane, ...).
        source: ``(N,)`` for each input point, the index into ``points`` of the point it
            became (its voxel's), -1 where it was dropped (not finite, outside the crop box);
            ``None`` when the voxel grid's backend does not tell (Open3D's).
    """

    points: np.ndarray
    labels: np.ndarray
    plane: PlaneFit | None
    instances: list[Instance]
    timings_ms: dict[str, float]
    warnings: list[str]
    source: np.ndarray | None = None


def check_scene_units(points: np.ndarray, max_extent_m: float) -> None:
    """Refuses clouds whose size is implausible for metres (millimetre files, mostly)."""
    extent = float(np.ptp(points, axis=0).max())
    if extent > max_extent_m:
        raise BagregError(
            f"the cloud spans {extent:.0f} units; in metres that is larger than "
            f"any cell ({max_extent_m:g} m), so it is probably in millimetres. "
            "Convert it to metres (multiply by 0.001) and try again."
        )


def preprocess(
    points: np.ndarray,
    cfg: PreprocessConfig | None = None,
    given_plane: tuple[np.ndarray, float] | None = None,
) -> SceneSegmentation:
    """Runs the pipeline on a camera-frame cloud ``(N, 3)`` in metres. ``given_plane``: the
    background plane ``(normal, offset)`` when the caller chose it (``locate``: the plane under
    the packages, which need not be the largest in view); else RANSAC's dominant plane."""
    cfg = cfg or PreprocessConfig()
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise BagregError(f"expected an (N, 3) cloud, got shape {pts.shape}")
    finite = np.isfinite(pts).all(axis=1)
    n_input = len(pts)
    kept = None  # indices of the input points still in ``pts`` (None: all of them)
    warnings: list[str] = []
    if not finite.all():
        warnings.append(f"dropped {int((~finite).sum())} non-finite points")
        pts = pts[finite]
        kept = np.flatnonzero(finite)
    if len(pts) == 0:
        raise BagregError("the scene has no points")
    check_scene_units(pts, cfg.max_extent_m)
    timings: dict[str, float] = {}
    t = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal t
        now = time.perf_counter()
        timings[stage] = (now - t) * 1000.0
        t = now

    if cfg.crop.box_min is not None:
        lo, hi = np.asarray(cfg.crop.box_min), np.asarray(cfg.crop.box_max)
        inside = ((pts >= lo) & (pts <= hi)).all(axis=1)
        pts = pts[inside]
        kept = np.flatnonzero(inside) if kept is None else kept[inside]
        if len(pts) == 0:
            raise BagregError(
                f"no point lies inside the crop box {cfg.crop.box_min} to "
                f"{cfg.crop.box_max}; check its frame and units"
            )
        lap("crop")
    into = np.arange(len(pts))  # each point of ``pts`` -> its processed point
    if cfg.voxel.size > 0 and len(pts) > cfg.voxel.min_points:
        if cfg.voxel.backend == "numpy":
            pts, into = voxel_downsample(pts, cfg.voxel.size, "numpy", return_inverse=True)
        else:
            pts, into = voxel_downsample(pts, cfg.voxel.size, cfg.voxel.backend), None
        lap("voxel")
    source = None
    if into is not None:
        source = into if kept is None else np.full(n_input, -1, dtype=np.int64)
        if kept is not None:
            source[kept] = into
    labels = np.zeros(len(pts), dtype=np.int64)
    free = np.ones(len(pts), dtype=bool)  # points not yet assigned to plane/outlier/clutter

    plane = None
    if cfg.plane.enabled and len(pts) >= 3:
        pc = cfg.plane
        if given_plane is None:
            plane = segment_plane(pts, pc.distance, pc.iterations, pc.seed, backend=pc.backend)
        else:  # given: its inliers are the points within the distance
            n, d = np.asarray(given_plane[0], np.float64), float(given_plane[1])
            on = np.abs(pts @ n + d) <= pc.distance
            plane = PlaneFit(n, d, on, float(on.mean()))
        labels[plane.inliers] = PLANE
        free &= ~plane.inliers
        if pc.remove_below:
            below = free & (plane.signed_distance(pts) < -pc.distance)
            labels[below] = BELOW
            free &= ~below
        lap("plane")
        if not free.any():
            warnings.append("every point lies on (or below) the plane: nothing stands on it")

    oc = cfg.outliers
    idx = np.flatnonzero(free)
    if oc.method != "none" and len(idx) > oc.k:
        sub = pts[idx]
        if oc.method == "statistical":
            keep = statistical_outlier_mask(sub, oc.k, oc.std_ratio, oc.variant)
        else:
            keep = radius_outlier_mask(sub, oc.radius, oc.min_neighbors)
        labels[idx[~keep]] = OUTLIER
        free[idx[~keep]] = False
        lap("outliers")

    cc = cfg.cluster
    idx = np.flatnonzero(free)
    instances: list[Instance] = []
    if len(idx):
        sub = pts[idx]
        if cc.method == "euclidean":
            lab = euclidean_cluster_labels(sub, cc.eps)
        else:
            lab = dbscan_labels(sub, cc.eps, cc.min_points)
        lap("cluster")
        sizes = np.bincount(lab[lab >= 0]) if (lab >= 0).any() else np.zeros(0, int)
        good = [
            c
            for c in range(len(sizes))
            if sizes[c] >= cc.min_size and (cc.max_size == 0 or sizes[c] <= cc.max_size)
        ]
        labels[idx] = CLUTTER
        heights = []
        for c in good:
            members = idx[lab == c]
            h = float(plane.signed_distance(pts[members]).max()) if plane is not None else 0.0
            heights.append(h)
        order = np.argsort(-np.asarray(heights), kind="stable") if good else []
        n = cfg.sampling.num_points
        for rank, j in enumerate(order):
            members = idx[lab == good[j]]
            labels[members] = rank
            obj = pts[members]
            if n <= 0:
                sampled = obj
            elif len(obj) >= n:
                sampled = obj[
                    farthest_point_sampling(obj, n, cfg.sampling.seed, cfg.sampling.backend)
                ]
            else:
                warnings.append(
                    f"instance {rank}: {len(obj)} points, fewer than the {n} to "
                    "sample; points were repeated to reach it"
                )
                rng = np.random.default_rng(cfg.sampling.seed)
                extra = rng.choice(len(obj), n - len(obj), replace=True)
                sampled = np.concatenate([obj, obj[extra]])
            instances.append(Instance(obj, members, sampled, heights[j], obj.mean(axis=0)))
        lap("sample")
    if not instances:
        warnings.append(
            "no object found: no cluster of at least "
            f"{cc.min_size} points remains after background and outlier removal"
        )
    timings["total"] = sum(timings.values())
    return SceneSegmentation(pts, labels, plane, instances, timings, warnings, source)
