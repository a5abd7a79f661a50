"""The frame's depth offset, measured on the floor and removed (``LocateConfig.floor_z``).

A depth camera's depth drifts by millimetres from frame to frame and with its temperature: every
depth is off by the same offset ``b`` (the stereo sensor model draws it with a 2 mm std; Intel
calls its own correction of it "tare"). It moves the packages and the pallet deck alike, so
nothing in the frame tells it, and it goes straight into every package's height: of the stereo
cartons' misses on series 22000, the offset was most (87% of the located cartons within 5 mm
and 2 degrees with it, 93% without it; ``benchmarks/bags/results_ablation``).

A cell that knows the floor's height in its base frame (measured once, at calibration) can
measure ``b`` on every frame: a point ``p`` the camera reports at depth ``z`` lies truly at
``p (1 - b / z)``, so a floor point's distance to the calibrated floor plane is
``n.p - d = b (n.p / z)`` with ``n, d`` the plane in the camera frame. ``b`` is the robust
mean of ``(n.p - d) / (n.p / z)`` over the points near the plane, and the whole frame is
scaled back along its rays. The floor must be in view beside the pallet (the pallet world's
cameras see it on most frames); where it is not, nothing is corrected and a warning says so.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bagreg.errors import BagregError
from bagreg.io.types import finite_rows

#: points within this distance of the calibrated floor plane are floor candidates: wider than
#: an offset and the far noise (stereo at 3 m: ~11 mm), narrower than a pallet deck's 0.1 m
FLOOR_BAND = 0.05
#: fewer floor points than this (in the regular subsample of ``RAW_POINTS``) measure nothing
MIN_FLOOR_POINTS = 1000
#: an offset larger than this is more likely a wrong ``floor_z`` or hand-eye: said in a warning
LARGE_OFFSET = 0.02
#: points of the frame looked at to measure the offset (a regular subsample)
SAMPLE_POINTS = 100_000


class DepthBias(NamedTuple):
    """The depth offset measured on a frame (``offset`` metres, positive: the camera reported
    the floor farther than it is), the floor points it was measured on and their spread (the
    robust std of their distances to the corrected floor, metres). ``offset`` is NaN where the
    floor was not in view."""

    offset: float
    floor_points: int
    spread: float

    def as_dict(self, floor_z: float) -> dict:
        ok = bool(np.isfinite(self.offset))
        return {
            "floor_z": floor_z,
            "corrected": ok,
            "offset_mm": round(self.offset * 1000, 2) if ok else None,
            "floor_points": self.floor_points,
            "floor_spread_mm": round(self.spread * 1000, 2) if ok else None,
        }


def floor_in_camera(T_base_camera: np.ndarray, floor_z: float) -> tuple[np.ndarray, float]:
    """The floor plane ``z = floor_z`` of the base frame in the camera frame: ``(n, d)`` with
    ``n . p = d`` on it (``n`` the base frame's up axis)."""
    T = np.asarray(T_base_camera, np.float64)
    return T[2, :3].copy(), float(floor_z - T[2, 3])


def measure_depth_bias(points: np.ndarray, T_base_camera: np.ndarray, floor_z: float) -> DepthBias:
    """The depth offset of a camera-frame frame ``(N, 3)`` measured on the floor at base height
    ``floor_z`` (the module's docstring): a median, narrowed twice to 3 robust stds of the
    points around it, then the mean of those points."""
    pts = np.asarray(points, np.float64)
    pts = pts[:: -(-len(pts) // SAMPLE_POINTS) or 1]
    pts = pts[finite_rows(pts) & (pts[:, 2] > 0)]
    n, d = floor_in_camera(T_base_camera, floor_z)
    along = pts @ n
    a = along / pts[:, 2]  # d(n.p)/d(offset): the ray's cosine to the floor's normal, ~1
    r = along - d
    near = (np.abs(r) < FLOOR_BAND) & (np.abs(a) > 0.2)
    if near.sum() < MIN_FLOOR_POINTS:
        return DepthBias(float("nan"), int(near.sum()), float("nan"))
    r, a = r[near], a[near]
    b = float(np.median(r / a))
    keep = np.ones(len(r), bool)
    for _ in range(2):
        res = r - b * a
        spread = 1.4826 * float(np.median(np.abs(res[keep])))
        keep = np.abs(res) < max(3 * spread, 0.003)
        if keep.sum() < MIN_FLOOR_POINTS:
            return DepthBias(float("nan"), int(keep.sum()), float("nan"))
        b = float(np.median(r[keep] / a[keep]))
    b = float(np.mean(r[keep] / a[keep]))
    spread = 1.4826 * float(np.median(np.abs(r[keep] - b * a[keep])))
    return DepthBias(b, int(keep.sum()), spread)


def remove_depth_bias(points: np.ndarray, offset: float) -> np.ndarray:
    """The frame with its depth offset removed: each point moved along its ray to depth
    ``z - offset``."""
    pts = np.asarray(points, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = 1.0 - offset / pts[:, 2:3]
    return pts * np.where(np.isfinite(scale), scale, 1.0)


def corrected_frame(
    points: np.ndarray, T_base_camera: np.ndarray | None, floor_z: float
) -> tuple[np.ndarray, DepthBias, list[str]]:
    """``points`` with the depth offset measured on the floor removed, the measurement, and
    the warnings a user should read (no floor in view; an offset too large to be the
    camera's)."""
    if T_base_camera is None:
        raise BagregError(
            "floor_z is the floor's height in the base frame: it needs the camera's pose there "
            "(a hand-eye: locate --hand-eye FILE, or the request's hand_eye)"
        )
    if not np.isfinite(floor_z):
        raise BagregError(f"floor_z={floor_z} must be a finite height in metres")
    bias = measure_depth_bias(points, T_base_camera, floor_z)
    if not np.isfinite(bias.offset):
        return (
            np.asarray(points, np.float64),
            bias,
            [
                f"floor_z={floor_z:g}: only {bias.floor_points} point(s) of the frame lie near "
                "that floor, too few to measure the depth offset on; the frame is used as the "
                "camera gave it"
            ],
        )
    warnings = []
    if abs(bias.offset) > LARGE_OFFSET:
        warnings.append(
            f"the floor lies {bias.offset * 1000:.0f} mm along the camera's rays from where "
            f"floor_z={floor_z:g} and the hand-eye put it: check both (a depth camera's offset "
            "is a few millimetres)"
        )
    return remove_depth_bias(points, bias.offset), bias, warnings
