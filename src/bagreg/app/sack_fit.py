"""Fitting a deformed sack: its pose together with its fill, sag and twist.

A rigid template laid on a deformed sack by ICP is pulled off the sack's frame: an
under-filled sack's slopes lie lower and closer to its middle than the template's, a sagging
one's ends are lower, and where a neighbour hides one slope the template slides sideways to
match the slope it sees (on 20 synthetic scenes fill alone made a 4.6 mm median horizontal
error, sag alone 4.1 mm; with no deformation the error was 0.8 mm). So the final fit of a
sack template is made against the analytic surface of ``bagreg.data.bags`` with the deformed
shape's parameters free:

    the surface ``z = f q(x, y) - s (2x / L)^2`` (fill ``f``, sag ``s``), whose cross-sections
    are turned about the length axis by ``a = w (2x / L)`` (twist ``w``),

fitted with the pose by robust Gauss-Newton on the points' distances to that surface. These
are the deformations of ``Deformation`` that move the surface as a whole; dents and wrinkles
are local and left to the robust weights. The sack's frame is then its undeformed frame: the
seam plane, and the middle cross-section, which sag and twist leave in place.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bagreg.data.bags import Deformation, SackShape

#: prior mean and standard deviation of (fill, sag in metres, twist in radians)
PRIOR_MEAN = np.array([1.0, 0.0, 0.0])
PRIOR_SIGMA = np.array([0.1, 0.02, 0.04])
#: ``fit_sack``'s reach is never below this many times the sensor's depth noise
REACH_NOISE = 3.0


class SackFit(NamedTuple):
    """``T_bag_obs`` (observed points into the bag frame) and the fitted shape parameters."""

    T_bag_obs: np.ndarray
    fill: float
    sag: float
    twist: float
    #: points that took part in the last step (inside the rims, near the surface)
    used: int

    def deformation(self) -> Deformation:
        return Deformation(fill=self.fill, sag=self.sag, twist=self.twist)


def _profile(u: np.ndarray, p: float) -> tuple[np.ndarray, np.ndarray]:
    """``g(u) = sqrt(1 - |u|^p)`` and its derivative, for ``|u| < 1``."""
    a = np.abs(u)
    g = np.sqrt(np.maximum(1.0 - a**p, 1e-12))
    dg = -p * a ** (p - 1) * np.sign(u) / (2.0 * g)
    return g, dg


def surface_residuals(
    b: np.ndarray, shape: SackShape, fill: float, sag: float, twist: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For bag-frame points ``b`` ``(N, 3)``: the height residual ``r`` over the deformed
    surface, its gradient ``(N, 3)`` in ``b``, its derivatives ``(N, 3)`` in (fill, sag, twist),
    and the slope of the undeformed profile at each point (to keep the fit off the rims)."""
    L, W = shape.length, shape.width
    x, y1, z1 = b[:, 0], b[:, 1], b[:, 2]
    a = twist * (2.0 * x / L)
    c, s = np.cos(a), np.sin(a)
    y = c * y1 + s * z1  # undo the twist: the point's cross-section turned back by -a
    z = -s * y1 + c * z1
    gu, dgu = _profile(2.0 * x / L, shape.flatness)
    gv, dgv = _profile(2.0 * y / W, shape.flatness)
    q = shape.height * gu * gv
    qx = shape.height * dgu * (2.0 / L) * gv
    qy = shape.height * gu * dgv * (2.0 / W)
    u2 = (2.0 * x / L) ** 2
    r = z - fill * q + sag * u2
    hx = fill * qx - sag * 2.0 * u2 / np.where(x == 0, 1.0, x)  # d/dx of (f q - s u^2)
    hy = fill * qy
    da_dx = 2.0 * twist / L
    # dz/da = -y, dy/da = z (through the twist angle, which depends on x)
    dr_dx = (-y - hy * z) * da_dx - hx
    dr_dy1 = -s - hy * c
    dr_dz1 = c - hy * s
    grad = np.stack([dr_dx, dr_dy1, dr_dz1], axis=1)
    dparams = np.stack([-q, u2, (-y - hy * z) * (2.0 * x / L)], axis=1)
    return r, grad, dparams, np.hypot(qx, qy)


def _rotation(w: np.ndarray) -> np.ndarray:
    """The rotation matrix of a rotation vector (Rodrigues), for one small step."""
    theta = float(np.linalg.norm(w))
    if theta < 1e-12:
        return np.eye(3)
    k = w / theta
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(theta) * K + (1.0 - np.cos(theta)) * (K @ K)


def _robust_weights(
    d: np.ndarray, ok: np.ndarray, nbrs: np.ndarray, dent_scale: float, huber: float
) -> np.ndarray:
    """Weights ``(ok.sum(),)`` of the points in use (``ok``), from their distances ``d``
    ``(N,)`` to the surface and their neighbours ``nbrs`` ``(N, k)``. Dents are one-sided
    (the surface is pushed in, never out) and wide: the mean residual around a point, where
    sensor noise has averaged out, tells a dent (Cauchy weight); elsewhere Huber's."""
    near = ok[nbrs]
    local = (np.where(near, d[nbrs], 0.0).sum(1) / np.maximum(near.sum(1), 1))[ok]
    return np.where(
        local < 0,
        1.0 / (1.0 + (local / dent_scale) ** 2),
        np.minimum(1.0, huber / np.maximum(np.abs(d[ok]), 1e-12)),
    )


def _gauss_newton_step(
    J: np.ndarray,
    w: np.ndarray,
    r: np.ndarray,
    scale: float,
    params: np.ndarray,
    T: np.ndarray,
    support: tuple[np.ndarray, float] | None,
    support_sigma: float,
) -> np.ndarray:
    """The step ``(9,)`` (rotation vector, translation, fill/sag/twist) of one robust
    Gauss-Newton iteration: the data's weighted normal equations (Jacobian ``J`` ``(n, 9)``,
    weights ``w``, residuals ``r``, scaled by ``scale``), weak priors on the shape, and the
    seam plane held on the ``support`` plane when given."""
    A = J.T @ (J * w[:, None]) * scale
    g = J.T @ (w * r) * scale
    A[6:, 6:] += np.diag(1.0 / PRIOR_SIGMA**2)
    g[6:] += (params - PRIOR_MEAN) / PRIOR_SIGMA**2
    if support is not None:
        # the bag origin in the obs frame, o = -R^T t, moves by -R^T dt under the step
        # (to first order): its height n . o + d changes by -(R n) . dt
        n_s, d_s = support
        js = np.zeros(9)
        js[3:6] = -(T[:3, :3] @ n_s)
        rs = float(n_s @ (-T[:3, :3].T @ T[:3, 3]) + d_s)
        A += np.outer(js, js) / support_sigma**2
        g += js * rs / support_sigma**2
    A[np.diag_indices(9)] *= 1.0 + 1e-6  # a touch of damping
    return -np.linalg.solve(A, g)


def fit_sack(
    obs: np.ndarray,
    T_bag_obs: np.ndarray,
    shape: SackShape,
    iterations: int = 12,
    reach: float = 0.015,
    huber: float = 0.003,
    dent_scale: float = 0.0005,
    neighbours: int = 16,
    noise: float = 0.002,
    independent: int = 100,
    max_slope: float = 3.0,
    rim: float = 0.97,
    support: tuple[np.ndarray, float] | None = None,
    support_sigma: float = 0.002,
    depth_noise: float = 0.0,
) -> SackFit:
    """Refines ``T_bag_obs`` for observed top-surface points ``obs`` ``(N, 3)`` of one sack,
    with its fill, sag and twist, starting from a rigid fit (ICP) that is already close.

    Points further than ``reach`` from the surface (a neighbour's, the pallet's) take no part,
    nor do those within ``1 - rim`` of the seams or steeper than ``max_slope``, where the
    profile's height is no measure of distance. The rest are weighted: where the surface
    around a point (its ``neighbours`` nearest) lies below the model it is in a dent, and
    loses weight quickly (Cauchy, scale ``dent_scale``); elsewhere Huber's rule (``huber``).
    Falls back to the rigid fit, unchanged, when too little of the sack's profile is seen to
    tell its shape (a flat crown alone fixes neither fill nor position).

    ``support`` is the plane ``(n, d)`` (obs frame, ``n . p + d`` the height above it) the
    sack rests on, for a sack of the bottom layer: its seam plane, the bag frame's origin,
    lies on it (the sack's bottom is flat on the pallet), to within ``support_sigma``. The
    top alone leaves the sack's height and its fill nearly interchangeable: wrinkles' crests,
    which keep their weight where troughs lose it, raised the fitted fill by ~0.07 and put
    the seam plane 5-10 mm low.

    ``depth_noise`` is the sensor's noise (metres, a standard deviation per point: the one
    measured on the support plane). A dent is told from noise by the mean residual of a
    point's ``neighbours``, whose own noise is ``depth_noise / sqrt(neighbours)``; the dent
    scale is never below that. (A stereo camera 2-3 m up has 7-10 mm of noise: the local
    mean of a smooth crown then swings by 2 mm, and at a fixed 0.5 mm scale half the crown
    counted as dents, the fit hugging the noise's upper side. Scaled, the stereo sacks of
    used series 22000 within 5 mm and 2 deg went from 55% to 75%: docs/bags.md, step 4.)
    Likewise the residuals' scale ``noise`` is never below ``depth_noise``, nor ``reach``
    below ``REACH_NOISE`` times it. At a fixed 2 mm a stereo camera's residuals outweighed
    the shape priors and the support plane by ``(depth_noise / 2 mm)^2`` (at 8 mm the seam
    plane came off the plane by up to 2 mm, where it holds within 0.4), and a fixed 15 mm
    reach cut the noise at 2 sigma, more on the side the fit is off to, which holds a fit
    near where it started (session 36: used stereo sacks within 5 mm and 2 deg, series
    46000 77% -> 83%, 45000 85% -> 87%).

    On 30 synthetic scenes (all deformations, `benchmarks/bags/diagnose.py`) the bags within
    5 mm and 2 deg went from 69% with Huber weights on both sides to 91%; with dents alone,
    from 73% to 99%.
    """
    from scipy.spatial import cKDTree

    T = np.asarray(T_bag_obs, np.float64).copy()
    params = PRIOR_MEAN.copy()  # fill, sag, twist
    lo, hi = np.array([0.7, -0.05, -0.1]), np.array([1.15, 0.05, 0.1])
    _, nbrs = cKDTree(obs).query(obs, min(neighbours, len(obs)))
    nbrs = nbrs.reshape(len(obs), -1)
    dent_scale = max(dent_scale, depth_noise / np.sqrt(nbrs.shape[1]))
    noise, reach = max(noise, depth_noise), max(reach, REACH_NOISE * depth_noise)
    used = 0
    for it in range(iterations):
        b = obs @ T[:3, :3].T + T[:3, 3]
        r, grad, dpar, slope = surface_residuals(b, shape, *params)
        norm = np.linalg.norm(grad, axis=1)
        d = r / norm  # ~ distance to the surface, for a surface that is smooth on this scale
        ok = (
            (np.abs(2 * b[:, 0] / shape.length) < rim)
            & (np.abs(2 * b[:, 1] / shape.width) < rim)
            & (slope < max_slope)
            & (np.abs(d) < reach)
        )
        used = int(ok.sum())
        if used < 50 or (it == 0 and np.ptp(b[ok, 2]) < 0.3 * shape.height):
            return SackFit(np.asarray(T_bag_obs, np.float64), 1.0, 0.0, 0.0, used)
        n = grad[ok] / norm[ok, None]
        J = np.concatenate([np.cross(b[ok], n), n, dpar[ok] / norm[ok, None]], axis=1)
        w = _robust_weights(d, ok, nbrs, dent_scale, huber)
        # the residuals are in units of the sensor noise, and counted as ``independent``
        # points at most: what is left after the fit (dents, wrinkles) is correlated over
        # the surface, so thousands of points do not know the shape thousands of times
        # better than a hundred. That lets the priors hold the shape where the view cannot
        # tell it (a sack cut by the image border to one corner: without them its fit went
        # to 32 mm and 5 deg with the sag and twist at their bounds; with them 2.4 mm).
        scale = min(1.0, independent / used) / noise**2
        step = _gauss_newton_step(J, w, d[ok], scale, params, T, support, support_sigma)
        dT = np.eye(4)
        dT[:3, :3], dT[:3, 3] = _rotation(step[:3]), step[3:6]
        T = dT @ T
        params = np.clip(params + step[6:], lo, hi)
        if it > 1 and np.abs(step[:6]).max() < 3e-5:  # 30 micrometres, 3e-5 rad
            break
    return SackFit(T, float(params[0]), float(params[1]), float(params[2]), used)
