"""Rotations: unit quaternions (w, x, y, z), matrices, Euler angles, rotation vectors.

Conventions (docs/conventions.md):
- rotation matrices act on column vectors, ``p' = R @ p``; batched as ``(*, 3, 3)``;
- quaternions are Hamilton, scalar first ``(w, x, y, z)``, ``(*, 4)``; functions that return
  a quaternion return the one with ``w >= 0``;
- Euler angles follow scipy's ``Rotation.from_euler`` / ``as_euler``: lower-case axes are
  extrinsic (fixed frame), upper-case intrinsic (moving frame); angles in the order of the
  sequence string, in degrees unless ``degrees=False``. The protocols and metrics use ``"zyx"``.

All functions take torch tensors or numpy arrays (numpy in, float64 numpy out, without torch;
``bagreg.geometry._array``), except the random ones, which draw with torch's generators.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from bagreg.geometry._array import array_function, ops

if TYPE_CHECKING:
    import torch

_AXES = {"x": 0, "y": 1, "z": 2}


@array_function
def quaternion_to_matrix(q_wxyz: torch.Tensor) -> torch.Tensor:
    """Unit quaternion ``(*, 4)`` (w, x, y, z) -> rotation matrix ``(*, 3, 3)``.

    The quaternion is normalised first, so any non-zero quaternion is accepted.

    >>> quaternion_to_matrix(torch.tensor([1.0, 0, 0, 0]))
    tensor([[1., 0., 0.],
            [0., 1., 0.],
            [0., 0., 1.]])
    """
    xp = ops(q_wxyz)
    q = q_wxyz / xp.norm(q_wxyz, keepdims=True)
    w, x, y, z = xp.unbind(q)
    rows = (
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    )  # fmt: skip
    return xp.stack(rows, -1).reshape(*q.shape[:-1], 3, 3)


@array_function
def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrix ``(*, 3, 3)`` -> unit quaternion ``(*, 4)`` (w, x, y, z) with ``w >= 0``.

    Shepperd's method: of the four algebraically equal formulas, each sample uses the one
    with the largest denominator, which keeps it accurate near 180 degrees.
    """
    xp = ops(R)
    m = R
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # Four candidate quaternions (unnormalised), each well conditioned in one region.
    cand = xp.stack(
        [
            xp.stack(
                [
                    1 + m00 + m11 + m22,
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                ],
                -1,
            ),
            xp.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + m00 - m11 - m22,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            xp.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 - m00 + m11 - m22,
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            xp.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 - m00 - m11 + m22,
                ],
                -1,
            ),
        ],
        -2,
    )  # (*, 4 candidates, 4)
    diag = xp.stack([m00 + m11 + m22, m00, m11, m22], -1)  # (*, 4)
    best = xp.argmax(diag, -1)  # (*,)
    q = xp.pick_row(cand, best)
    q = q / xp.norm(q, keepdims=True)
    return xp.where(q[..., :1] < 0, -q, q)


@array_function
def quaternion_multiply(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``q1 * q2`` of ``(*, 4)`` quaternions; the rotation of q2 acts first."""
    xp = ops(q1)
    w1, x1, y1, z1 = xp.unbind(q1)
    w2, x2, y2, z2 = xp.unbind(q2)
    return xp.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        -1,
    )


@array_function
def quaternion_conjugate(q: torch.Tensor) -> torch.Tensor:
    """Conjugate ``(*, 4)``: the inverse rotation for a unit quaternion."""
    return q * ops(q).const([1.0, -1.0, -1.0, -1.0], q)


@array_function
def quaternion_apply(q_wxyz: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Rotates points ``(*, N, 3)`` by unit quaternions ``(*, 4)``."""
    R = quaternion_to_matrix(q_wxyz)  # (*, 3, 3)
    return points @ ops(R).mT(R)


def _elementary(axis: int, angle: torch.Tensor) -> torch.Tensor:
    """Rotation by ``angle`` (radians, ``(*,)``) about coordinate ``axis`` -> ``(*, 3, 3)``."""
    xp = ops(angle)
    c, s = xp.cos(angle), xp.sin(angle)
    one, zero = xp.ones_like(angle), xp.zeros_like(angle)
    if axis == 0:
        rows = (one, zero, zero, zero, c, -s, zero, s, c)
    elif axis == 1:
        rows = (c, zero, s, zero, one, zero, -s, zero, c)
    else:
        rows = (c, -s, zero, s, c, zero, zero, zero, one)
    return xp.stack(rows, -1).reshape(*angle.shape, 3, 3)


def _parse_seq(seq: str) -> tuple[list[int], bool]:
    if len(seq) != 3 or not (seq.islower() or seq.isupper()):
        raise ValueError(
            f"Euler sequence {seq!r}: expected three axes, all lower-case "
            "(extrinsic, e.g. 'zyx') or all upper-case (intrinsic, e.g. 'ZYX')"
        )
    axes = [_AXES.get(c.lower(), -1) for c in seq]
    if -1 in axes or len(set(axes)) != 3:
        raise ValueError(
            f"Euler sequence {seq!r}: only Tait-Bryan sequences of three "
            "distinct axes from x, y, z are supported"
        )
    return axes, seq.isupper()


@array_function
def euler_to_matrix(angles: torch.Tensor, seq: str = "zyx", degrees: bool = True) -> torch.Tensor:
    """Euler angles ``(*, 3)`` -> rotation matrices ``(*, 3, 3)``, as scipy's ``from_euler``.

    Extrinsic ``"zyx"`` with angles ``(a, b, c)`` is ``Rx(c) @ Ry(b) @ Rz(a)``: rotate about the
    fixed z axis first. Intrinsic ``"ZYX"`` is ``Rz(a) @ Ry(b) @ Rx(c)`` (KUKA's A, B, C).
    """
    axes, intrinsic = _parse_seq(seq)
    ang = ops(angles).deg2rad(angles) if degrees else angles
    mats = [_elementary(ax, ang[..., i]) for i, ax in enumerate(axes)]
    if intrinsic:
        return mats[0] @ mats[1] @ mats[2]
    return mats[2] @ mats[1] @ mats[0]


@array_function
def matrix_to_euler(R: torch.Tensor, seq: str = "zyx", degrees: bool = True) -> torch.Tensor:
    """Rotation matrices ``(*, 3, 3)`` -> Euler angles ``(*, 3)``, as scipy's ``as_euler``.

    The middle angle lies in [-90, 90] degrees, the others in (-180, 180]. At gimbal lock
    (middle angle at +-90 degrees) the third angle is set to zero, as scipy does.
    """
    axes, intrinsic = _parse_seq(seq)
    xp = ops(R)
    # Work with the intrinsic form R = Rp(a) @ Rq(b) @ Rr(c); extrinsic "ijk" with angles
    # (a, b, c) equals intrinsic "KJI" with angles (c, b, a).
    p, q, r = axes if intrinsic else axes[::-1]
    e = 1.0 if (p, q, r) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0  # permutation parity
    s = xp.clip(e * R[..., p, r], -1.0, 1.0)
    b = xp.asin(s)
    a = xp.atan2(-e * R[..., q, r], R[..., r, r])
    c = xp.atan2(-e * R[..., p, q], R[..., p, p])
    # Gimbal lock: only a +- c is defined. As scipy does, the angle that comes last in the
    # sequence's own order is set to zero: c for intrinsic, a (reported last) for extrinsic.
    locked = abs(s) > 1.0 - 1e-12
    if intrinsic:
        a = xp.where(locked, xp.atan2(e * R[..., r, q], R[..., q, q]), a)
        c = xp.where(locked, xp.zeros_like(c), c)
    else:
        c = xp.where(locked, xp.atan2(e * R[..., q, p], R[..., q, q]), c)
        a = xp.where(locked, xp.zeros_like(a), a)
    out = xp.stack([a, b, c] if intrinsic else [c, b, a], -1)
    return xp.rad2deg(out) if degrees else out


@array_function
def axis_angle_to_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    """Rotation vector ``(*, 3)`` (axis times angle in radians) -> ``(*, 3, 3)`` (Rodrigues)."""
    xp = ops(rotvec)
    theta = xp.norm(rotvec, keepdims=True)  # (*, 1)
    half = theta / 2
    # sin(theta/2)/theta, with its Taylor series near zero so small rotations stay exact.
    small = theta < 1e-6
    safe = xp.where(small, xp.ones_like(theta), theta)
    k = xp.where(small, 0.5 - theta * theta / 48, xp.sin(half) / safe)
    q = xp.cat([xp.cos(half), rotvec * k], -1)  # (*, 4)
    return quaternion_to_matrix(q)


@array_function
def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrix ``(*, 3, 3)`` -> rotation vector ``(*, 3)``, angle in [0, pi]."""
    q = matrix_to_quaternion(R)  # w >= 0, so the angle is in [0, pi]
    xp = ops(q)
    v = q[..., 1:]
    sin_half = xp.norm(v, keepdims=True)
    angle = 2 * xp.atan2(sin_half, q[..., :1])
    small = sin_half < 1e-8
    w = q[..., :1]  # ~1 where small; never divided by where it may be 0 (180 degrees)
    scale = xp.where(small, 2.0 / xp.where(small, w, 1.0), angle / xp.where(small, 1.0, sin_half))
    return v * scale


@array_function
def rotation_angle(R: torch.Tensor, degrees: bool = True) -> torch.Tensor:
    """Angle of rotation ``(*,)`` of ``(*, 3, 3)`` matrices, via the quaternion (stable at 0)."""
    xp = ops(R)
    ang = xp.norm(matrix_to_axis_angle(R))
    return xp.rad2deg(ang) if degrees else ang


def random_quaternion(
    n: int, generator: torch.Generator | None = None, dtype: torch.dtype | None = None
) -> torch.Tensor:
    """``n`` rotations uniform on SO(3), as unit quaternions ``(n, 4)`` with ``w >= 0``
    (float64 unless ``dtype`` says otherwise)."""
    import torch

    dtype = torch.float64 if dtype is None else dtype
    q = torch.randn(n, 4, generator=generator, dtype=dtype)
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[:, :1] < 0, -q, q)


def random_rotation(
    n: int, generator: torch.Generator | None = None, dtype: torch.dtype | None = None
) -> torch.Tensor:
    """``n`` rotation matrices ``(n, 3, 3)`` uniform on SO(3) (normalised Gaussian quaternions)."""
    return quaternion_to_matrix(random_quaternion(n, generator, dtype))


def random_euler_rotation(
    n: int,
    max_deg: float,
    generator: torch.Generator | None = None,
    dtype: torch.dtype | None = None,
    seq: str = "zyx",
) -> torch.Tensor:
    """``n`` rotations ``(n, 3, 3)`` with each Euler angle drawn from U[0, max_deg] (DCP style)."""
    import torch

    dtype = torch.float64 if dtype is None else dtype
    ang = torch.rand(n, 3, generator=generator, dtype=dtype) * max_deg
    return euler_to_matrix(ang, seq)


@array_function
def skew(v: torch.Tensor) -> torch.Tensor:
    """Cross-product matrix ``(*, 3, 3)`` of vectors ``(*, 3)``: ``skew(a) @ b == cross(a, b)``."""
    xp = ops(v)
    x, y, z = xp.unbind(v)
    zero = xp.zeros_like(x)
    return xp.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(*v.shape, 3)


@array_function
def is_rotation_matrix(R: torch.Tensor, atol: float = 1e-6) -> torch.Tensor:
    """``(*,)`` bool: orthonormal with determinant +1 within ``atol``."""
    xp = ops(R)
    ortho = xp.amax(abs(R @ xp.mT(R) - xp.eye(3, R)), (-1, -2)) <= atol
    return ortho & (abs(xp.det(R) - 1) <= atol)
