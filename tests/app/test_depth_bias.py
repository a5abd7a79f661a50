"""The frame's depth offset measured on the calibrated floor and removed (``floor_z``)."""

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from bagreg.app.depth_bias import corrected_frame, measure_depth_bias, remove_depth_bias
from bagreg.errors import BagregError
from bagreg.geometry.se3 import make_transform
from bagreg.geometry.so3 import euler_to_matrix

FLOOR_Z = -0.4  # the floor's height in the base frame


def _camera(tilt_deg: float = 12.0) -> np.ndarray:
    """T_base_camera: 2 m above the floor, looking down, tilted."""
    R = euler_to_matrix(np.array([30.0, tilt_deg, -5.0]), "ZYX") @ np.diag([1.0, -1.0, -1.0])
    return make_transform(R, np.array([0.1, -0.2, FLOOR_Z + 2.0]))


def _frame(T_bc: np.ndarray, offset: float, rng, with_floor: bool = True) -> np.ndarray:
    """Camera-frame points of a 640 x 480 view: the floor (where ``with_floor``) and a 1.2 x 0.8
    pallet load 0.9 m above it under the camera, every depth off by ``offset``, 2 mm noise."""
    fx, cx, cy = 500.0, 319.5, 239.5
    u, v = np.meshgrid(np.arange(0, 640, 2.0), np.arange(0, 480, 2.0))
    rays = np.stack([(u - cx) / fx, (v - cy) / fx, np.ones_like(u)], -1).reshape(-1, 3)
    R, t = T_bc[:3, :3], T_bc[:3, 3]
    up = rays @ R[2]  # the base z of a ray's direction
    floor = (FLOOR_Z - t[2]) / up  # depth at which each ray meets the floor ...
    load = (FLOOR_Z + 0.9 - t[2]) / up  # ... and the load's top
    hit = rays * load[:, None] @ R.T + t
    on_load = (np.abs(hit[:, 0] - t[0]) < 0.6) & (np.abs(hit[:, 1] - t[1]) < 0.4)
    z = np.where(on_load, load, floor)
    keep = on_load | with_floor
    z = z[keep] + offset + rng.normal(0.0, 0.002, keep.sum())
    return rays[keep] * z[:, None]


@pytest.mark.parametrize("offset", [-0.006, 0.0, 0.0035])
def test_the_offset_measured_on_the_floor_is_the_frames(offset):
    T_bc = _camera()
    pts = _frame(T_bc, offset, np.random.default_rng(1))
    bias = measure_depth_bias(pts, T_bc, FLOOR_Z)
    assert bias.offset == pytest.approx(offset, abs=2e-4)
    assert 0.0015 < bias.spread < 0.0025  # the frame's 2 mm noise
    # removed: the load's top back at its height, 0.9 m above the floor
    fixed = remove_depth_bias(pts, bias.offset) @ T_bc[:3, :3].T + T_bc[2, 3]
    top = fixed[np.abs(fixed[:, 2] - (FLOOR_Z + 0.9)) < 0.02, 2]
    assert np.median(top) == pytest.approx(FLOOR_Z + 0.9, abs=3e-4)
    before = pts @ T_bc[:3, :3].T + T_bc[2, 3]
    top_before = before[np.abs(before[:, 2] - (FLOOR_Z + 0.9)) < 0.02, 2]
    if abs(offset) > 0.003:  # the uncorrected top is off by about the offset
        assert abs(np.median(top_before) - (FLOOR_Z + 0.9)) > 0.5 * abs(offset)


def test_no_floor_in_view_leaves_the_frame_and_says_so():
    T_bc = _camera()
    pts = _frame(T_bc, 0.004, np.random.default_rng(2), with_floor=False)
    out, bias, warnings = corrected_frame(pts, T_bc, FLOOR_Z)
    assert not np.isfinite(bias.offset) and np.array_equal(out, pts)
    assert len(warnings) == 1 and "too few to measure the depth offset" in warnings[0]
    assert bias.as_dict(FLOOR_Z)["corrected"] is False


def test_a_floor_far_from_its_calibration_is_warned_about():
    T_bc = _camera()
    pts = _frame(T_bc, 0.03, np.random.default_rng(3))
    _, bias, warnings = corrected_frame(pts, T_bc, FLOOR_Z)
    assert bias.offset == pytest.approx(0.03, abs=5e-4)
    assert any("check both" in w for w in warnings)


def test_floor_z_needs_the_hand_eye_and_a_finite_height():
    pts = _frame(_camera(), 0.0, np.random.default_rng(4))
    with pytest.raises(BagregError, match="hand-eye"):
        corrected_frame(pts, None, FLOOR_Z)
    with pytest.raises(BagregError, match="finite"):
        corrected_frame(pts, _camera(), float("nan"))


def test_the_stereo_sensors_offset_is_measured_on_a_rendered_pallet_frame():
    """The scene's own floor and a frame rendered with and without the sensor's offset: the
    measurement is the difference (fails if the ray geometry or the sign were wrong)."""
    from bagreg.data.scenes import SceneConfig, render_scene
    from bagreg.data.sensor import SENSORS
    from bagreg.io import depth_to_points

    cfg = SceneConfig(kind="cartons", world="pallet")
    for seed in (22008, 24013):  # offsets of 6.0 and -6.6 mm
        scene = render_scene(seed, cfg, sensor="stereo")
        plain = render_scene(seed, cfg, sensor=replace(SENSORS["stereo"], bias_std=0.0))
        both = np.isfinite(scene.depth) & np.isfinite(plain.depth)
        diff = (scene.depth - plain.depth)[both]
        true = float(np.mean(diff[np.abs(diff) < 0.02]))
        pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
        bias = measure_depth_bias(
            pts[np.isfinite(pts).all(axis=1)], scene.T_base_camera, scene.floor_z
        )
        assert abs(true) > 0.004 and bias.offset == pytest.approx(true, abs=3e-4)


def test_locate_with_floor_z_reports_the_offset_and_removes_it():
    """A carton on a pallet, every depth 5 mm too far: without ``floor_z`` its height is off by
    the offset, with it the top is where it is and the JSON says what was measured."""
    from bagreg.app.locate import LocateConfig, locate

    T_bc = _camera(tilt_deg=4.0)
    rng = np.random.default_rng(5)
    fx, cx, cy = 500.0, 319.5, 239.5
    u, v = np.meshgrid(np.arange(640.0), np.arange(480.0))
    rays = np.stack([(u - cx) / fx, (v - cy) / fx, np.ones_like(u)], -1).reshape(-1, 3)
    R, t = T_bc[:3, :3], T_bc[:3, 3]
    up = rays @ R[2]
    z = (FLOOR_Z - t[2]) / up
    deck, top = FLOOR_Z + 0.12, FLOOR_Z + 0.12 + 0.3
    for h, half in ((deck, (0.6, 0.4)), (top, (0.2, 0.15))):  # the deck, then the carton
        d = (h - t[2]) / up
        p = rays * d[:, None] @ R.T + t
        inside = (np.abs(p[:, 0] - t[0]) < half[0]) & (np.abs(p[:, 1] - t[1]) < half[1])
        z = np.where(inside, d, z)
    z = z + 0.005 + rng.normal(0.0, 0.0015, len(z))
    pts = rays * z[:, None]
    plain = locate(pts, "box:0.4x0.3x0.3", T_bc, LocateConfig())
    fixed = locate(pts, "box:0.4x0.3x0.3", T_bc, LocateConfig(floor_z=FLOOR_Z))
    assert len(plain.bags) == 1 and len(fixed.bags) == 1
    assert abs(plain.bags[0].T_frame_bag[2, 3] - deck) > 0.003
    assert fixed.bags[0].T_frame_bag[2, 3] == pytest.approx(deck, abs=0.0015)
    info = fixed.to_json()["settings"]["depth_bias"]
    assert info["corrected"] and info["offset_mm"] == pytest.approx(5.0, abs=0.3)
    assert info["floor_z"] == FLOOR_Z and "depth_bias" in fixed.timing_ms
    assert "depth_bias" not in (plain.settings or {})


def test_cli_floor_z_without_a_hand_eye_exits_2(tmp_path):
    from bagreg.io import write_ply

    write_ply(tmp_path / "f.ply", _frame(_camera(), 0.0, np.random.default_rng(6)))
    cli = [sys.executable, "-m", "bagreg.cli", "locate", str(tmp_path / "f.ply")]
    r = subprocess.run(
        [*cli, "--template", "box:0.4x0.3x0.3", "--floor-z", "-0.4", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2 and "hand-eye" in r.stderr and "Traceback" not in r.stderr
    assert r.stdout == ""
