import numpy as np
import torch
from scipy.spatial.transform import Rotation

from bagreg.geometry import (
    apply,
    compose,
    identity,
    inverse,
    is_rigid_transform,
    make_transform,
    transform_from_quaternion,
    transform_to_quaternion,
)

N = 10_000


def random_transforms(n, seed=3):
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=seed).as_matrix()
    return make_transform(R, rng.uniform(-5, 5, (n, 3)))


def test_compose_inverse_round_trip():
    T = random_transforms(N)
    np.testing.assert_allclose(
        compose(T, inverse(T)), np.broadcast_to(np.eye(4), T.shape), atol=1e-9
    )
    np.testing.assert_allclose(inverse(inverse(T)), T, atol=1e-9)
    np.testing.assert_allclose(inverse(T), np.linalg.inv(T), atol=1e-9)


def test_apply_matches_homogeneous_product():
    T = random_transforms(50)
    pts = np.random.default_rng(1).normal(size=(50, 20, 3))
    homo = np.concatenate([pts, np.ones((50, 20, 1))], axis=-1)
    ref = (homo @ np.swapaxes(T, 1, 2))[..., :3]
    np.testing.assert_allclose(apply(T, pts), ref, atol=1e-12)
    # frames chain: apply(T_a_b @ T_b_c) == apply(T_a_b, apply(T_b_c))
    T2 = random_transforms(50, seed=9)
    np.testing.assert_allclose(apply(compose(T, T2), pts), apply(T, apply(T2, pts)), atol=1e-9)


def test_quaternion_form_round_trip():
    T = random_transforms(N)
    q, t = transform_to_quaternion(T)
    np.testing.assert_allclose(transform_from_quaternion(q, t), T, atol=1e-9)


def test_rigidity_check_and_identity():
    T = random_transforms(10)
    assert is_rigid_transform(T).all()
    bad = T.copy()
    bad[:, 0, 0] *= 1.1
    assert not is_rigid_transform(bad).any()
    reflect = np.diag([1.0, 1.0, -1.0, 1.0])
    assert not is_rigid_transform(reflect)
    I = identity(2, 3)
    assert isinstance(I, torch.Tensor) and I.shape == (2, 3, 4, 4)
