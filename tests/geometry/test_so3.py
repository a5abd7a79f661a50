import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from bagreg.geometry import (
    axis_angle_to_matrix,
    euler_to_matrix,
    is_rotation_matrix,
    matrix_to_axis_angle,
    matrix_to_euler,
    matrix_to_quaternion,
    quaternion_apply,
    quaternion_conjugate,
    quaternion_multiply,
    quaternion_to_matrix,
    random_euler_rotation,
    random_rotation,
    rotation_angle,
    skew,
)

N = 10_000
SEQUENCES = ["zyx", "xyz", "yxz", "ZYX", "XYZ", "ZXY"]


@pytest.fixture(scope="module")
def rotations():
    r = Rotation.random(N, random_state=7)
    return r, r.as_matrix()


def test_quaternion_matrix_round_trip(rotations):
    _, M = rotations
    q = matrix_to_quaternion(M)
    assert q.shape == (N, 4) and (q[:, 0] >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(quaternion_to_matrix(q), M, atol=1e-9)


def test_quaternion_matches_scipy(rotations):
    r, M = rotations
    ref = r.as_quat(scalar_first=True)
    ref[ref[:, 0] < 0] *= -1
    np.testing.assert_allclose(matrix_to_quaternion(M), ref, atol=1e-9)
    np.testing.assert_allclose(quaternion_to_matrix(ref), M, atol=1e-9)


@pytest.mark.parametrize("seq", SEQUENCES)
def test_euler_matches_scipy_and_round_trips(rotations, seq):
    r, M = rotations
    ref = r.as_euler(seq, degrees=True)
    np.testing.assert_allclose(matrix_to_euler(M, seq), ref, atol=1e-9)
    np.testing.assert_allclose(euler_to_matrix(ref, seq), M, atol=1e-9)


def test_euler_zyx_is_dcp_composition():
    # extrinsic zyx (a, b, c) == Rx(c) @ Ry(b) @ Rz(a), DCP's R_ab = Rx @ Ry @ Rz
    a, b, c = 30.0, -20.0, 10.0
    R = euler_to_matrix(np.array([a, b, c]), "zyx")
    ref = (Rotation.from_euler("x", c, True).as_matrix() @ Rotation.from_euler("y", b, True)
           .as_matrix() @ Rotation.from_euler("z", a, True).as_matrix())  # fmt: skip
    np.testing.assert_allclose(R, ref, atol=1e-12)


def test_euler_gimbal_lock_reconstructs_matrix():
    R = euler_to_matrix(np.array([[40.0, 90.0, 0.0], [-25.0, -90.0, 0.0]]), "zyx")
    ang = matrix_to_euler(R, "zyx")
    assert np.allclose(ang[:, 2], 0.0)  # extrinsic: the last reported angle (x) is zeroed
    np.testing.assert_allclose(euler_to_matrix(ang, "zyx"), R, atol=1e-7)


def test_axis_angle_round_trip_and_scipy(rotations):
    r, M = rotations
    rv = matrix_to_axis_angle(M)
    np.testing.assert_allclose(rv, r.as_rotvec(), atol=1e-9)
    np.testing.assert_allclose(axis_angle_to_matrix(rv), M, atol=1e-9)


def test_axis_angle_tiny_and_half_turn():
    tiny = np.array([1e-9, -2e-9, 3e-9])
    np.testing.assert_allclose(matrix_to_axis_angle(axis_angle_to_matrix(tiny)), tiny, atol=1e-15)
    half = np.array([0.0, 0.0, np.pi])
    np.testing.assert_allclose(axis_angle_to_matrix(half), np.diag([-1.0, -1.0, 1.0]), atol=1e-12)
    assert np.isclose(np.linalg.norm(matrix_to_axis_angle(np.diag([-1.0, -1.0, 1.0]))), np.pi)


def test_quaternion_algebra(rotations):
    _, M = rotations
    q = matrix_to_quaternion(M[:100])
    p = matrix_to_quaternion(M[100:200])
    np.testing.assert_allclose(quaternion_to_matrix(quaternion_multiply(q, p)),
                               M[:100] @ M[100:200], atol=1e-9)  # fmt: skip
    ident = quaternion_multiply(q, quaternion_conjugate(q))
    np.testing.assert_allclose(ident, np.tile([1.0, 0, 0, 0], (100, 1)), atol=1e-12)
    pts = np.random.default_rng(0).normal(size=(100, 5, 3))
    np.testing.assert_allclose(quaternion_apply(q, pts), pts @ np.swapaxes(M[:100], 1, 2),
                               atol=1e-12)  # fmt: skip


def test_torch_in_torch_out_and_gradients():
    q = torch.randn(8, 4, dtype=torch.float64, requires_grad=True)
    R = quaternion_to_matrix(q)
    assert isinstance(R, torch.Tensor) and R.dtype == torch.float64
    assert torch.autograd.gradcheck(quaternion_to_matrix, (q,))
    assert is_rotation_matrix(R.detach()).all()


def test_random_rotations_are_rotations_and_bounded():
    g = torch.Generator().manual_seed(0)
    R = random_rotation(1000, g)
    assert is_rotation_matrix(R).all()
    # uniform on SO(3): mean trace is 0 (the Haar expectation), within sampling error
    assert abs(torch.diagonal(R, dim1=-2, dim2=-1).sum(-1).mean()) < 0.1
    Re = random_euler_rotation(1000, 45.0, g)
    ang = matrix_to_euler(Re, "zyx")
    assert ang.min() >= -1e-9 and ang.max() <= 45.0 + 1e-9


def test_rotation_angle_and_skew():
    R = axis_angle_to_matrix(np.array([0.0, 0.3, 0.4]))
    assert np.isclose(rotation_angle(R), np.degrees(0.5))
    a, b = np.array([1.0, 2.0, 3.0]), np.array([-1.0, 0.5, 2.0])
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b))


@pytest.mark.parametrize("seq", ["zz", "zyz", "zYx", "abc"])
def test_bad_euler_sequence(seq):
    with pytest.raises(ValueError, match="Euler sequence"):
        euler_to_matrix(np.zeros(3), seq)


@pytest.mark.parametrize("seq", ["zyx", "ZYX", "xyz"])
def test_gimbal_lock_matches_scipy(seq):
    import warnings

    ang = np.array([[40.0, 90.0, 15.0], [-25.0, -90.0, 5.0]])
    R = euler_to_matrix(ang, seq)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy warns about gimbal lock
        ref = Rotation.from_matrix(R).as_euler(seq, degrees=True)
    np.testing.assert_allclose(matrix_to_euler(R, seq), ref, atol=1e-6)
