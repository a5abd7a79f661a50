"""The checks a bag's final fit must pass before it is reported, each a named function that
returns why the fit fails it (a ``Failure``) or ``None``; and what they judge a fit by.

In order: ``sunk`` (the bag reaches deep below the support plane), ``coverage`` (the points
cover too little of the template), ``in_view`` (the fitted bag lies mostly where the camera
saw nothing), ``free_space`` (it would hide surfaces the camera saw through it),
``confidence`` (too few of its points lie on the template); and across the fits of a frame,
``duplicates`` (two fits of one bag).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from bagreg.app.config import LocateConfig
from bagreg.app.instances import cell_keys
from bagreg.app.results import Candidate, Rejected
from bagreg.geometry import inverse
from bagreg.preprocess.plane import PlaneFit

#: a fitted bag's surface more than this in front of what the camera saw is in free space
FREE_SPACE_MARGIN = 0.03


class DepthIndex:
    """The nearest depth the camera saw along each direction, on a grid of ray directions
    (``x/z, y/z`` in the camera frame) ``cell`` wide: what a single-viewpoint cloud says
    about free space, without the camera's intrinsics."""

    def __init__(self, points: np.ndarray, cell: float) -> None:
        z = points[:, 2]
        front = z > 1e-6
        p, z = points[front], z[front]
        self.cell = cell
        keys = self._keys(p[:, 0] / z, p[:, 1] / z)
        order = np.argsort(keys, kind="stable")
        keys, z = keys[order], z[order]
        self.keys, start = np.unique(keys, return_index=True)
        self.nearest = np.minimum.reduceat(z, start)

    def _keys(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return cell_keys(np.floor(np.stack([u, v], axis=1) / self.cell).astype(np.int64))

    def free_space(self, points: np.ndarray, margin: float) -> tuple[float, float]:
        """``(hidden, seen)`` for ``points`` ``(N, 3)`` (camera frame): ``seen`` is the
        fraction along directions the camera saw, ``hidden`` the fraction of those that lie
        more than ``margin`` in front of everything it saw there (a surface there would have
        hidden what the camera saw)."""
        z = points[:, 2]
        front = z > 1e-6
        if not front.any() or len(self.keys) == 0:
            return 0.0, 0.0
        k = self._keys(points[front, 0] / z[front], points[front, 1] / z[front])
        j = np.clip(np.searchsorted(self.keys, k), 0, len(self.keys) - 1)
        seen = self.keys[j] == k
        if not seen.any():
            return 0.0, 0.0
        hidden = float((self.nearest[j[seen]] > z[front][seen] + margin).mean())
        return hidden, float(seen.sum() / len(points))


class Measures(NamedTuple):
    """What the checks judge one final fit by."""

    #: the fraction of the fit's points within ``inlier_distance`` of the (deformed) template
    confidence: float
    #: RMS distance of those points, metres
    rmse: float
    #: how far the undeformed template at the fitted pose reaches below the support plane, m
    sunk: float
    #: the template's height (``sunk`` is judged against it), metres
    template_height: float
    #: the fraction of the template that the points cover at the fitted pose
    coverage: float
    #: the fraction of the bag's upper part that lies in front of surfaces the camera saw
    free_space: float
    #: the fraction of the bag's upper part along directions the camera saw
    in_view: float
    #: the angle of the bag's own z axis (its thickness) from the support plane's normal,
    #: degrees (0: lying flat on it; either way up)
    tilt_deg: float = 0.0


class Failure(NamedTuple):
    """The check a fit failed, and why in words."""

    check: str
    reason: str


def measure(
    obs: np.ndarray,
    T_bag_camera: np.ndarray,
    template: np.ndarray,
    deformed: np.ndarray,
    deformed_tree,  # scipy.spatial.cKDTree of ``deformed``
    plane: PlaneFit,
    depth_index: DepthIndex,
    inlier_distance: float,
) -> Measures:
    """The measures of a fit of points ``obs`` ``(N, 3)`` (camera frame) at ``T_bag_camera``,
    against the undeformed ``template`` ``(M, 3)`` and the fitted shape ``deformed`` (the
    same template for a rigid fit)."""
    from scipy.spatial import cKDTree

    d, _ = deformed_tree.query(obs @ T_bag_camera[:3, :3].T + T_bag_camera[:3, 3])
    inl = d <= inlier_distance
    rmse = float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else float("inf")
    T_camera_bag = inverse(T_bag_camera)
    # a bag rests on the pallet or on other bags: its frame (the undeformed template; a
    # sagging sack's modelled ends dip below its seam plane) lies not deep below the pallet
    moved_tmpl = template @ T_camera_bag[:3, :3].T + T_camera_bag[:3, 3]
    sunk = -float(plane.signed_distance(moved_tmpl).min())
    moved = obs @ T_bag_camera[:3, :3].T + T_bag_camera[:3, 3]
    dcov, _ = cKDTree(moved).query(deformed, distance_upper_bound=2 * inlier_distance)
    # the bag's upper part only: along its outline, a direction cell holds the bag's
    # edge and what lies beyond it, and the edge itself is often lost at grazing angles
    upper = deformed[deformed[:, 2] > 0.4 * deformed[:, 2].max()]
    hidden, seen = depth_index.free_space(
        upper @ T_camera_bag[:3, :3].T + T_camera_bag[:3, 3], FREE_SPACE_MARGIN
    )
    cos_tilt = abs(float(T_camera_bag[:3, 2] @ plane.normal))
    return Measures(
        float(inl.mean()),
        rmse,
        sunk,
        float(np.ptp(template[:, 2])),
        float(np.isfinite(dcov).mean()),
        hidden,
        seen,
        float(np.degrees(np.arccos(min(cos_tilt, 1.0)))),
    )


def sunk(m: Measures, cfg: LocateConfig) -> Failure | None:
    if m.sunk > max(0.02, 0.3 * m.template_height):
        return Failure(
            "sunk",
            f"at the fitted pose the bag reaches {m.sunk * 1000:.0f} mm below the support "
            "plane (a fit sunk into the pallet)",
        )
    return None


def tilt(m: Measures, cfg: LocateConfig) -> Failure | None:
    if m.tilt_deg > cfg.max_tilt_deg:
        return Failure(
            "tilt",
            f"at the fitted pose the bag stands {m.tilt_deg:.0f} degrees off lying flat on the "
            f"support plane (over {cfg.max_tilt_deg:.0f}: a fit on the side of something)",
        )
    return None


def coverage(m: Measures, cfg: LocateConfig) -> Failure | None:
    if m.coverage < cfg.min_coverage:
        return Failure(
            "coverage",
            f"it covers only {m.coverage:.0%} of the template (a fragment, or mostly hidden)",
        )
    return None


def in_view(m: Measures, cfg: LocateConfig) -> Failure | None:
    if m.in_view < cfg.min_in_view:
        return Failure(
            "in_view",
            f"at the fitted pose only {m.in_view:.0%} of the bag lies in the camera's view "
            "(a pose the camera mostly did not see)",
        )
    return None


def free_space(m: Measures, cfg: LocateConfig) -> Failure | None:
    if m.free_space > cfg.max_free_space:
        return Failure(
            "free_space",
            f"at the fitted pose {m.free_space:.0%} of the bag would lie in front of surfaces "
            "the camera saw through it (a fit slid off a partly seen bag)",
        )
    return None


def confidence(m: Measures, cfg: LocateConfig) -> Failure | None:
    if m.confidence < cfg.min_confidence:
        return Failure(
            "confidence",
            f"only {m.confidence:.0%} of its points lie within "
            f"{cfg.inlier_distance * 1000:.0f} mm of the template "
            "(not this product, merged bags, or a bad registration)",
        )
    return None


#: the checks of one fit, in the order they are reported (the first failed one is)
CHECKS: tuple[Callable[[Measures, LocateConfig], Failure | None], ...] = (
    sunk,
    tilt,
    coverage,
    in_view,
    free_space,
    confidence,
)


def first_failure(m: Measures, cfg: LocateConfig) -> Failure | None:
    """The first of ``CHECKS`` the fit fails, or ``None`` when it passes them all."""
    for check in CHECKS:
        failure = check(m, cfg)
        if failure is not None:
            return failure
    return None


def duplicates(
    candidates: list[Candidate], min_distance: float
) -> tuple[list[Candidate], list[Rejected]]:
    """``(kept, rejected)``: of fits whose origins lie within ``min_distance`` of each other
    (one bag found twice: two parts of a split instance that settled on the same sack), the
    best-supported is kept."""
    keep: list[Candidate] = []
    rejected: list[Rejected] = []
    for cand in sorted(candidates, key=lambda c: -c.support):
        T = cand.T_camera_bag
        if all(np.linalg.norm(T[:3, 3] - k.T_camera_bag[:3, 3]) > min_distance for k in keep):
            keep.append(cand)
        else:
            rejected.append(
                Rejected(
                    cand.instance,
                    cand.num_points,
                    cand.confidence,
                    "a second fit of a bag already located",
                    "duplicate",
                    T,
                )
            )
    return keep, rejected
