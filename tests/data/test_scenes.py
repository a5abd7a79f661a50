"""Synthetic scenes: the old scenes unchanged, cartons, the pallet world, and the synth CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest

from bagreg.data.cartons import BoxShape, parse_box_spec
from bagreg.data.scenes import CameraModel, SceneConfig, render_scene
from bagreg.data.sensor import SENSORS, SensorModel
from bagreg.data.world import pack_rows
from bagreg.errors import BagregError
from bagreg.geometry import inverse
from bagreg.io import depth_to_points

#: no noise, no dropouts but at grazing angles: the rendered geometry
OFF = SensorModel(name="off", noise_at_1m=0.0, quantisation=1e-6, flying_fraction=0.0)


def test_default_scene_is_the_one_it_always_was():
    """Seed 0 of the default config, as rendered before the sensor models (daa1fa4): the same
    pixels without depth, the same depth sum and the same bags."""
    scene = render_scene(0)
    assert int(np.isnan(scene.depth).sum()) == 2783
    assert float(np.nansum(scene.depth)) == pytest.approx(545420.34, abs=1e-6)
    assert [(b.id, b.layer, b.visible_points, b.footprint_pixels) for b in scene.bags] == [
        (0, 0, 18853, 18609),
        (1, 0, 5707, 19141),
        (2, 1, 21825, 21281),
    ]
    assert (scene.kind, scene.sensor, scene.world) == ("sacks", "structured_light", "plane")
    # with no sensor named, a scene gets the camera's structured-light settings: the preset
    assert CameraModel().sensor() == SENSORS["structured_light"]


def test_scene_is_a_function_of_seed_kind_and_sensor():
    cfg = SceneConfig(kind="cartons")
    a, b = render_scene(1, cfg, sensor="stereo"), render_scene(1, cfg, sensor="stereo")
    assert np.array_equal(a.depth, b.depth, equal_nan=True)
    sl = render_scene(1, cfg)  # another sensor: the same geometry
    assert np.array_equal(sl.T_world_camera, a.T_world_camera)
    assert [b.template for b in sl.bags] == [b.template for b in a.bags]
    for x, y in zip(sl.bags, a.bags, strict=True):
        assert np.array_equal(x.T_world_bag, y.T_world_bag)
    other = render_scene(2, cfg, sensor="stereo")
    assert not np.array_equal(other.T_world_camera, a.T_world_camera)


def test_carton_frame_is_the_bottom_centre_with_z_up():
    """The depth at the projection of each well-seen carton's top-face centre (0, 0, H) is
    that point's depth: the truth's frame is the centre of the box's bottom, z up along its
    height (the frame of ``locate``'s ``box:`` template)."""
    scene = render_scene(1, SceneConfig(kind="cartons"), sensor=OFF)
    K = scene.intrinsics
    T_cw = inverse(scene.T_world_camera)
    checked = 0
    for b in scene.bags:
        assert b.kind == "carton" and b.template.startswith("box:")
        if b.visible_points < 0.9 * b.footprint_pixels:
            continue
        box = parse_box_spec(b.template)
        p = (T_cw @ b.T_world_bag @ np.array([0, 0, box.height, 1.0]))[:3]
        u, v = p[0] / p[2] * K.fx + K.cx, p[1] / p[2] * K.fy + K.cy
        if not (0 <= u < K.width - 1 and 0 <= v < K.height - 1):
            continue
        d = scene.depth[round(float(v)), round(float(u))]
        assert d == pytest.approx(p[2], abs=0.003)
        assert (T_cw @ b.T_world_bag)[2, 2] < -0.99  # the box's z points at the camera
        checked += 1
    assert checked >= 3


def test_pallet_world_has_a_floor_below_the_deck():
    cfg = SceneConfig(kind="cartons")
    scene = render_scene(1, cfg, sensor=OFF)
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    z = (pts @ scene.T_world_camera[:3, :3].T + scene.T_world_camera[:3, 3])[:, 2]
    floor = np.percentile(z, 1)
    assert -0.155 < floor < -0.095  # the deck stands 0.10-0.15 m above the floor
    assert np.mean(np.abs(z - floor) < 0.005) > 0.05  # the floor fills part of the view
    assert np.mean(np.abs(z) < 0.005) > 0.002  # deck boards seen between the cartons
    tops = {parse_box_spec(b.template).height for b in scene.bags}
    assert any(np.mean(np.abs(z - h) < 0.02) > 0.02 for h in tops)
    assert scene.world == "pallet" and scene.kind == "cartons"


@pytest.mark.slow
def test_stereo_loses_depth_on_a_realistic_share_of_pixels():
    """The real frame had 9% of its pixels without depth; the stereo model on pallet scenes
    loses 2-25%, always more than the structured-light sensor on the same scene."""
    for kind, seed in (("cartons", 1), ("mixed", 0), ("sacks", 2)):
        cfg = SceneConfig(kind=kind, world="pallet")
        stereo = np.isnan(render_scene(seed, cfg, sensor="stereo").depth).mean()
        sl = np.isnan(render_scene(seed, cfg).depth).mean()
        assert 0.02 < stereo < 0.25 and sl < stereo, (kind, stereo, sl)


def test_mixed_scenes_hold_cartons_and_sacks():
    kinds = set()
    for seed in range(3):
        scene = render_scene(seed, SceneConfig(kind="mixed"), sensor=OFF)
        kinds |= {b.kind for b in scene.bags}
        for b in scene.bags:
            if b.kind == "sack":
                assert not b.template.startswith("box:")
    assert kinds == {"sack", "carton"}


def test_packed_rows_never_overlap():
    rng = np.random.default_rng(3)
    placed = pack_rows(
        rng, (-0.6, 0.6), (-0.5, 0.5), [(0.4, 0.3), (0.5, 0.3)], lambda r: int(r.random() < 0.3),
        (0.0, 0.01), 3.0,
    )  # fmt: skip
    assert len(placed) >= 6
    for i, a in enumerate(placed):
        for b in placed[i + 1 :]:
            apart_x = abs(a.x - b.x) >= a.ex + b.ex - 1e-9
            apart_y = abs(a.y - b.y) >= a.ey + b.ey - 1e-9
            assert apart_x or apart_y


def test_bad_scene_settings_raise():
    with pytest.raises(BagregError, match="sacks, cartons, mixed"):
        SceneConfig(kind="crates")
    with pytest.raises(BagregError, match="plane, pallet"):
        SceneConfig(world="moon")
    with pytest.raises(BagregError, match="box:LxWxH"):
        parse_box_spec("box:0.4x0.3")
    with pytest.raises(BagregError, match="> 0"):
        BoxShape(0.4, 0.0, 0.2)
    assert BoxShape(0.4, 0.3, 0.2).spec == "box:0.40x0.30x0.20"
    assert parse_box_spec("box:0.40x0.30x0.25") == BoxShape(0.4, 0.3, 0.25)


@pytest.mark.slow
def test_synth_cli_writes_cartons_with_box_templates(tmp_path):
    cmd = [sys.executable, "-m", "bagreg.cli", "synth", "--out", str(tmp_path), "--scenes", "1"]
    r = subprocess.run(
        [*cmd, "--seed", "1", "--kind", "cartons", "--sensor", "stereo"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    truth = json.loads((tmp_path / "scene_0001_truth.json").read_text())
    assert truth["scene"] == {"kind": "cartons", "sensor": "stereo", "world": "pallet"}
    assert truth["bags"] and all(b["kind"] == "carton" for b in truth["bags"])
    assert all(parse_box_spec(b["template"]) for b in truth["bags"])
    assert (tmp_path / "scene_0001_depth.png").exists()
    bad = subprocess.run([*cmd, "--sensor", "lidar"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "structured_light, stereo" in bad.stderr


def test_bag_benchmark_records_a_template_locate_refuses():
    """bm_bags runs carton scenes with the truth's box: templates; where locate refuses one it
    records the refusal for that scene and counts its cartons as missed, not a crash."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[2] / "benchmarks" / "bags" / "bm_bags.py"
    spec = importlib.util.spec_from_file_location("bm_bags", path)
    bm = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bm)
    row = bm.run("icp", 1, first_seed=0, kind="cartons", sensor="stereo")
    assert (row["kind"], row["sensor"], row["world"]) == ("cartons", "stereo", "pallet")
    scene = render_scene(0, SceneConfig(kind="cartons"), sensor="stereo")
    templates = {b.template for b in scene.bags}
    try:  # once locate knows box: templates, there is nothing to record
        from bagreg.app.locate import locate

        locate(np.zeros((0, 3)), next(iter(templates)))
        refused = False
    except BagregError as e:
        refused = "box:" in str(e)
    if refused:
        assert row["locate_errors"] == len(templates)
        assert row["misses"].get("locate error") == row["visible_bags"] > 0
        assert "box:" in row["locate_error_examples"][0]
    # every visible carton counted once by the camera's distance to it, and found there
    bins = row["by_distance"]
    assert list(bins) == ["0.0-1.4", "1.4-2.0", "2.0-2.6", "2.6-"]
    assert sum(v for v, _, _ in bins.values()) == row["visible_bags"]
    found = sum(f for _, f, _ in bins.values())
    assert found == round(row["recall_visible"] * row["visible_bags"])
    assert sum(w for _, _, w in bins.values()) <= found
    cam = scene.T_base_camera[:3, 3]
    near = [
        np.linalg.norm((scene.T_base_world @ b.T_world_bag)[:3, 3] - cam)
        for b in scene.bags
        if b.visible_points >= 0.5 * b.footprint_pixels
    ]
    assert bins[bm._distance_bin(float(np.median(near)))][0] > 0


@pytest.mark.slow
def test_sensor_ablation_renders_the_same_scenes_with_one_effect_off(capsys):
    """benchmarks/bags/sensor_ablation.py: one row per effect, over the same scenes (the same
    visible packages); the noise off, the position error is smaller; an unknown effect
    is refused with exit 2, naming the valid ones."""
    import importlib.util
    import sys
    from pathlib import Path

    here = Path(__file__).parents[2] / "benchmarks" / "bags"
    sys.path.insert(0, str(here))
    try:
        spec = importlib.util.spec_from_file_location(
            "sensor_ablation", here / "sensor_ablation.py"
        )
        ab = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(ab)
        rows = ab.ablate("stereo", "sacks", 2, 0, ["full", "nonoise"])
    finally:
        sys.path.remove(str(here))
    assert [e for e, _ in rows] == ["full", "nonoise"]
    full, quiet = rows[0][1], rows[1][1]
    assert full["visible_bags"] == quiet["visible_bags"] > 0
    assert quiet["position_mm_median"] < full["position_mm_median"]  # 1.5 against 2.9 mm
    assert len(ab.table(rows)) == 4
    by_distance = ab.distance_table(rows)
    assert len(by_distance) == 4 and by_distance[2].startswith("| full | ")
    assert by_distance[0].count(" m |") == len(full["by_distance"])
    assert ab.main(["--effects", "full,bogus"]) == 2
    assert "unknown effect(s) ['bogus']" in capsys.readouterr().err
