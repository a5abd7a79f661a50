import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from bagreg.geometry import apply, make_transform, weighted_procrustes


def test_recovers_random_transforms_exactly():
    rng = np.random.default_rng(0)
    B, N = 64, 50
    T = make_transform(Rotation.random(B, random_state=1).as_matrix(), rng.normal(size=(B, 3)))
    src = rng.normal(size=(B, N, 3))
    est = weighted_procrustes(src, apply(T, src))
    np.testing.assert_allclose(est, T, atol=1e-9)


def test_zero_weights_ignore_outliers():
    rng = np.random.default_rng(1)
    T = make_transform(Rotation.random(1, random_state=2).as_matrix(), rng.normal(size=(1, 3)))
    src = rng.normal(size=(1, 40, 3))
    tgt = apply(T, src)
    tgt[:, :10] += rng.normal(scale=5.0, size=(1, 10, 3))  # corrupted correspondences
    w = np.ones((1, 40))
    w[:, :10] = 0
    np.testing.assert_allclose(weighted_procrustes(src, tgt, w), T, atol=1e-9)
    assert not np.allclose(weighted_procrustes(src, tgt), T, atol=1e-3)


def test_reflection_fix_returns_a_rotation():
    # A mirrored target: the unconstrained optimum is a reflection; the result must not be.
    rng = np.random.default_rng(2)
    src = rng.normal(size=(1, 30, 3))
    tgt = src * np.array([1.0, 1.0, -1.0])
    R = weighted_procrustes(src, tgt)[0, :3, :3]
    assert np.isclose(np.linalg.det(R), 1.0)


def test_planar_points_still_exact():
    rng = np.random.default_rng(3)
    src = np.concatenate([rng.normal(size=(1, 30, 2)), np.zeros((1, 30, 1))], axis=-1)
    T = make_transform(
        Rotation.from_euler("zyx", [30, 20, 10], True).as_matrix()[None],
        np.array([[0.1, 0.2, 0.3]]),
    )
    np.testing.assert_allclose(weighted_procrustes(src, apply(T, src)), T, atol=1e-9)


def test_differentiable_and_shape_errors():
    src = torch.randn(2, 10, 3, dtype=torch.float64, requires_grad=True)
    weighted_procrustes(src, src.detach() + 1.0)[..., :3, 3].sum().backward()
    assert torch.isfinite(src.grad).all()
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        weighted_procrustes(np.zeros((2, 10, 3)), np.zeros((2, 9, 3)))
