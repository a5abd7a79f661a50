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
