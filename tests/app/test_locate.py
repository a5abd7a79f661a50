import json
import subprocess
import sys

import numpy as np
import pytest

from bagreg.app.locate import locate
from bagreg.data.bags import SACK_SYMMETRIES, TEMPLATES, Deformation, get_template, sample_sack_top
from bagreg.data.scenes import SceneConfig, render_scene, write_scene
from bagreg.errors import BagregError
from bagreg.eval.metrics import object_symmetric_err_r
from bagreg.io import depth_to_points

ONE_BAG = SceneConfig(
    deformation=0.0, bags=(1, 1), second_layer_probability=0.0, templates=("cement_25kg",)
)


def _cloud(scene):
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    return pts[np.isfinite(pts).all(axis=1)]


def test_eight_templates_and_deformations(rng):
    assert len(TEMPLATES) == 8
    shape = get_template("cement_25kg")
    top = sample_sack_top(shape, 2000, rng)
    assert top[:, 2].max() == pytest.approx(0.12, abs=0.005) and top[:, 2].min() >= 0
    assert np.ptp(top[:, 0]) == pytest.approx(0.8, abs=0.02)
    assert np.allclose(Deformation().apply(shape, top), top)
    bent = Deformation.random(shape, rng).apply(shape, top)
    assert 0.0005 < np.abs(bent - top).mean() < 0.05
    with pytest.raises(BagregError, match="unknown bag template"):
        get_template("potatoes")


def test_scenes_are_deterministic_with_truth(tmp_path):
    a, b = render_scene(5), render_scene(5)
    np.testing.assert_array_equal(a.depth, b.depth)
    assert a.bags and all(t.visible_points >= 0 for t in a.bags)
    files = write_scene(a, tmp_path, "s")
    truth = json.loads((tmp_path / "s_truth.json").read_text())
    assert len(truth["bags"]) == len(a.bags) and all(f.exists() for f in files)


def test_locate_one_undeformed_bag_in_the_base_frame():
    scene = render_scene(1, ONE_BAG)
    res = locate(_cloud(scene), "cement_25kg", scene.T_base_camera)
    assert res.frame == "base" and len(res.bags) == 1
    bag = res.bags[0]
    T_true = scene.T_base_world @ scene.bags[0].T_world_bag
    assert np.linalg.norm(bag.T_frame_bag[:3, 3] - T_true[:3, 3]) < 0.005
    assert object_symmetric_err_r(bag.T_frame_bag[:3, :3], T_true[:3, :3], SACK_SYMMETRIES) < 0.5
    assert bag.confidence > 0.9
    assert bag.approach @ np.array([0.0, 0.0, -1.0]) > 0.95  # the tool comes down
    out = res.to_json("kuka")
    assert {"X", "A"} <= set(out["bags"][0]["pose"]["kuka"])


def test_locate_rejects_a_wrong_template_and_an_empty_pallet():
    scene = render_scene(1, ONE_BAG)
    small = locate(_cloud(scene), "flour_10kg", scene.T_base_camera)  # far smaller sack
    assert not small.bags and small.rejected
    pallet = render_scene(1, SceneConfig(bags=(0, 0)))
    empty = locate(_cloud(pallet), "cement_25kg")
    assert empty.bags == [] and empty.warnings


def test_cli_synth_and_locate(tmp_path):
    py = [sys.executable, "-m", "bagreg.cli"]
    r = subprocess.run(
        [*py, "synth", "--out", str(tmp_path), "--scenes", "1", "--seed", "2"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    truth = json.loads((tmp_path / "scene_0002_truth.json").read_text())
    r = subprocess.run(
        [
            *py,
            "locate",
            str(tmp_path / "scene_0002_depth.png"),
            "--intrinsics",
            str(tmp_path / "scene_0002_intrinsics.json"),
            "--template",
            truth["bags"][0]["template"],
            "--hand-eye",
            str(tmp_path / "scene_0002_hand_eye.json"),
            "--pose-format",
            "ros",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["frame"] == "base" and isinstance(out["bags"], list)
    r = subprocess.run(
        [*py, "locate", str(tmp_path / "scene_0002.ply"), "--template", "potatoes"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2 and "potatoes" in r.stderr


def _slab(x0, y0, z0, w=0.8, d=0.5, h=0.12, n=3000, seed=0):
    """The top and sides of a box lying on the plane z = 0, as a camera above sees it."""
    g = np.random.default_rng(seed)
    top = np.c_[g.uniform(x0, x0 + w, n), g.uniform(y0, y0 + d, n), np.full(n, z0 + h)]
    side = np.c_[g.uniform(x0, x0 + w, n // 4), np.full(n // 4, y0), g.uniform(z0, z0 + h, n // 4)]
    return np.vstack([top, side])


def test_split_touching_bags_side_by_side_and_in_layers():
    from bagreg.app.locate import footprint_area, split_touching

    up = np.array([0.0, 0.0, 1.0])
    area, height = footprint_area(_slab(0, 0, 0)[:, :2]), 0.12

    def parts(points):
        return split_touching(points, up, 0.0, area, height, 1.5, 0)

    one = _slab(0, 0, 0)
    assert len(parts(one)) == 1  # a single bag stays whole
    two = np.vstack([_slab(0, 0, 0), _slab(0, 0.5, 0, seed=1)])
    masks = parts(two)
    assert len(masks) == 2
    for m in masks:  # each part is one bag: its points on one side of the seam at y = 0.5
        y = two[m, 1]
        assert (y <= 0.5).mean() > 0.95 or (y >= 0.5).mean() > 0.95
    # a bag lying across two others whose ends show: the top one, then each exposed end
    layered = np.vstack([_slab(-0.3, 0, 0, w=1.4, d=1.0), _slab(0, 0.25, 0.12, seed=2)])
    masks = parts(layered)
    top = max(masks, key=lambda m: layered[m, 2].mean())
    assert layered[top, 2].min() >= 0.12 - 1e-9 and top.sum() >= 3000
    assert len(masks) >= 2


def test_locate_finds_touching_sacks_that_form_one_cluster():
    """Scene 3 of the default generator: three sacks on top of a layer whose tops show,
    clustered together. Splitting finds all six visible sacks, none of them wrong."""
    from bagreg.app.demo import measure
    from bagreg.app.locate import LocateConfig

    scene = render_scene(3)
    visible = {
        b.id
        for b in scene.bags
        if b.footprint_pixels and b.visible_points / b.footprint_pixels > 0.5
    }
    template = scene.bags[0].template
    whole = locate(_cloud(scene), template, scene.T_base_camera, LocateConfig(split=False))
    res = locate(_cloud(scene), template, scene.T_base_camera)
    errs = measure(res, scene)
    assert len(visible) == 6 and len(whole.bags) < len(res.bags) == 6
    assert {e.truth_id for e in errs} == visible
    assert all(e.position_mm < 20 and e.rotation_deg < 10 for e in errs)


@pytest.mark.parametrize("fill,sag", [(1.0, 0.0), (0.88, 0.0), (0.9, 0.015)])
def test_fill_fit_puts_an_under_filled_sack_back_on_its_seam_plane(fill, sag, rng):
    from bagreg.app.locate import fit_fill

    shape = get_template("cement_25kg")
    top = Deformation(fill=fill, sag=sag).apply(shape, sample_sack_top(shape, 4000, rng))
    top = top + rng.normal(0, 0.001, top.shape)
    sunk = np.eye(4)
    sunk[2, 3] = 0.008  # the frame ICP leaves: the observed top fitted 8 mm too low
    T, f = fit_fill(top, sunk, shape)
    assert abs(T[2, 3]) < 0.002  # back on the true seam plane, within 2 mm
    assert f == pytest.approx(fill, abs=0.02)
    np.testing.assert_allclose(T[:3, :3], np.eye(3))  # only the height changes


def test_locate_with_dcdnet_uses_the_bag_weights_or_says_so(monkeypatch, tmp_path):
    import bagreg.app.locate as loc

    scene = render_scene(1, ONE_BAG)
    T_true = scene.T_base_world @ scene.bags[0].T_world_bag
    for bag_weights in (loc.BAG_WEIGHTS, tmp_path / "absent.pt"):
        monkeypatch.setattr(loc, "BAG_WEIGHTS", bag_weights)
        res = locate(
            _cloud(scene), "cement_25kg", scene.T_base_camera, loc.LocateConfig(method="dcdnet")
        )
        assert len(res.bags) == 1
        bag = res.bags[0]
        assert np.linalg.norm(bag.T_frame_bag[:3, 3] - T_true[:3, 3]) < 0.005
        assert object_symmetric_err_r(bag.T_frame_bag[:3, :3], T_true[:3, :3], SACK_SYMMETRIES) < 1
        fell_back = any("bag-trained" in w for w in res.warnings)
        assert fell_back == (not bag_weights.is_file())
