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


def test_numpy_and_torch_give_the_same_rotations_and_transforms():
    """Each function is written once for both array kinds (``geometry._array.ops``): numpy
    in runs NumPy, torch in runs torch; the two agree to round-off, for batched and single
    inputs, and the torch one keeps its gradient (finite at the identity and at 180 deg)."""
    from bagreg import geometry as g

    rng = np.random.default_rng(7)
    q = rng.normal(size=(64, 4))
    q[0], q[1] = [0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]  # 180 degrees, the identity
    t, pts = rng.normal(size=(64, 3)), rng.normal(size=(64, 5, 3))
    rv, ang = rng.normal(size=(64, 3)), rng.uniform(-180, 180, (64, 3))
    rv[0] = 0.0
    R = g.quaternion_to_matrix(q)
    T = g.make_transform(R, t)
    calls = {
        "quaternion_to_matrix": (q,),
        "matrix_to_quaternion": (R,),
        "quaternion_multiply": (q, q[::-1].copy()),
        "quaternion_conjugate": (q,),
        "quaternion_apply": (q, pts),
        "euler_to_matrix": (ang, "ZYX"),
        "matrix_to_euler": (R, "xyz"),
        "axis_angle_to_matrix": (rv,),
        "matrix_to_axis_angle": (R,),
        "rotation_angle": (R,),
        "skew": (rv,),
        "is_rotation_matrix": (R,),
        "make_transform": (R, t),
        "inverse": (T,),
        "apply": (T, pts),
        "compose": (T, T[::-1].copy()),
        "is_rigid_transform": (T,),
        "transform_to_quaternion": (T,),
        "transform_from_quaternion": (q, t),
    }
    for name, args in calls.items():
        fn = getattr(g, name)
        for sl in (slice(None), 3):  # batched, and one
            a_np = [a[sl] if isinstance(a, np.ndarray) else a for a in args]
            a_t = [torch.from_numpy(a) if isinstance(a, np.ndarray) else a for a in a_np]
            got_np, got_t = fn(*a_np), fn(*a_t)
            pairs = zip(
                *(o if isinstance(o, tuple) else (o,) for o in (got_np, got_t)), strict=True
            )
            for x, y in pairs:
                assert isinstance(x, np.ndarray) and isinstance(y, torch.Tensor), name
                np.testing.assert_allclose(x, y.numpy(), atol=1e-12, err_msg=name)
    rv_t = torch.from_numpy(rv[:2]).requires_grad_()
    g.matrix_to_axis_angle(g.axis_angle_to_matrix(rv_t)).sum().backward()
    assert torch.isfinite(rv_t.grad).all()
    assert (g.matrix_to_axis_angle(np.diag([-1.0, -1.0, 1.0])) ** 2).sum() > 9.8  # pi, no warning


def test_numpy_geometry_runs_without_importing_torch():
    """A numpy caller (the app, the metrics) never pays torch's import (~1.3 s here). In a
    fresh process: this one has torch loaded."""
    import subprocess
    import sys

    code = """
import sys
import numpy as np
from bagreg import geometry as g
R = g.euler_to_matrix(np.array([30.0, 10.0, -5.0]))
T = g.inverse(g.make_transform(R, np.ones(3)))
g.transform_to_quaternion(T), g.matrix_to_euler(R), g.is_rigid_transform(T)
g.matrix_to_axis_angle(R)
print("torch" in sys.modules)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False"]
