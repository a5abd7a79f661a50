import numpy as np
import pytest

from bagreg.eval.metrics import err_r
from bagreg.geometry import apply, axis_angle_to_matrix, inverse, make_transform
from bagreg.methods import get_method


@pytest.mark.parametrize("name", ["ransac", "fgr"])
def test_global_methods_recover_a_large_rotation(modelnet_test, name):
    tmpl = modelnet_test.points[0].astype(np.float64)  # an airplane: distinctive geometry
    T = make_transform(
        axis_angle_to_matrix(np.radians(120.0) * np.array([0.0, 0.6, 0.8])),
        np.array([0.3, -0.2, 0.1]),
    )
    src = apply(inverse(T), tmpl)[np.random.default_rng(1).permutation(1024)]
    res = get_method(name).register(src, tmpl)
    # coarse (their FPFH voxels are sized for noisy input); ICP below makes it precise
    assert err_r(res.T_template_source[:3, :3], T[:3, :3]) < 3.0
    assert res.fitness > 0.9
    # ICP from the global result removes what is left
    fine = get_method("icp", stages=(0.05, 0.02)).register(src, tmpl, init=res.T_template_source)
    assert err_r(fine.T_template_source[:3, :3], T[:3, :3]) < 0.05


def test_ransac_is_repeatable(modelnet_test):
    tmpl = modelnet_test.points[5].astype(np.float64)
    src = apply(
        inverse(make_transform(axis_angle_to_matrix(np.array([0.0, 0.0, 1.0])), np.zeros(3))), tmpl
    )
    a = get_method("ransac", seed=3).register(src, tmpl).T_template_source
    b = get_method("ransac", seed=3).register(src, tmpl).T_template_source
    # the same hypothesis both times; Open3D's threaded sums may differ in the last bits
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


def test_goicp_recovers_a_large_rotation_globally(modelnet_test):
    from bagreg.methods import METHODS

    ok, why = METHODS["goicp"].availability()
    if not ok:
        pytest.skip(f"Go-ICP is not installed here: {why}")
    tmpl = modelnet_test.points[0].astype(np.float64)
    T = make_transform(
        axis_angle_to_matrix(np.radians(120.0) * np.array([0.0, 0.6, 0.8])),
        np.array([0.3, -0.2, 0.1]),
    )
    src = apply(inverse(T), tmpl)[np.random.default_rng(1).permutation(1024)]
    res = get_method("goicp", data_points=200).register(src, tmpl)  # about 5 s here
    assert err_r(res.T_template_source[:3, :3], T[:3, :3]) < 0.1
    assert np.linalg.norm(res.T_template_source[:3, 3] - T[:3, 3]) < 1e-3
