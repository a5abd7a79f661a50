import json
import subprocess
import sys

import numpy as np
import pytest

from bagreg.app.locate import LocateConfig, locate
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
    assert np.linalg.norm(bag.T_frame_bag[:3, 3] - T_true[:3, 3]) < 0.003
    assert object_symmetric_err_r(bag.T_frame_bag[:3, :3], T_true[:3, :3], SACK_SYMMETRIES) < 0.5
    assert bag.confidence > 0.9 and bag.coverage > 0.8 and bag.free_space < 0.05
    assert bag.in_view > 0.9
    assert bag.fill == pytest.approx(1.0, abs=0.05)
    assert bag.approach @ np.array([0.0, 0.0, -1.0]) > 0.95  # the tool comes down
    out = res.to_json("kuka")
    assert {"X", "A"} <= set(out["bags"][0]["pose"]["kuka"])
    assert {"confidence", "coverage", "free_space", "fill", "in_view"} <= set(out["bags"][0])


def test_sacks_stand_on_the_pallet_deck_not_on_the_larger_floor(monkeypatch):
    """A pallet world scene (seed 6: one cement sack on a deck 0.13 m over a floor that fills
    most of the view): the support is the deck, the plane with the sack on it, and the sack
    is located; with the largest plane (the floor) as support the deck is an instance of
    its own and the sack is lost in it, but for the second chance (an instance of several
    sacks' area whose fit failed is split), which finds it less well."""
    import bagreg.app.locate as loc
    from bagreg.app.locate import LocateConfig

    scene = render_scene(6, SceneConfig(kind="sacks", world="pallet"))
    cloud = _cloud(scene)
    template = scene.bags[0].template
    res = locate(cloud, template, scene.T_base_camera)
    assert len(res.bags) == 1
    T_true = scene.T_base_world @ scene.bags[0].T_world_bag
    assert np.linalg.norm(res.bags[0].T_frame_bag[:3, 3] - T_true[:3, 3]) < 0.005
    old = locate(cloud, template, scene.T_base_camera, LocateConfig(support="largest"))
    assert len(old.bags) == 1
    assert np.linalg.norm(old.bags[0].T_frame_bag[:3, 3] - T_true[:3, 3]) < 0.01
    assert old.bags[0].confidence < res.bags[0].confidence
    monkeypatch.setattr(loc, "_area_ratio", lambda ctx, i: 0.0)  # no second chance
    assert not locate(cloud, template, scene.T_base_camera, LocateConfig(support="largest")).bags
    with pytest.raises(BagregError, match="packages or largest"):
        locate(cloud, template, scene.T_base_camera, LocateConfig(support="floor"))


def test_locate_rejects_a_fit_sunk_into_the_pallet(monkeypatch):
    """A fit that puts the bag 6 cm into the pallet (FGR's coarse pose on scene 173 ended
    there, at 71% confidence) is rejected, whatever its other scores."""
    import bagreg.app.fitting as fitting

    fit_sack = fitting.fit_sack

    def sunk(*args, **kwargs):
        fit = fit_sack(*args, **kwargs)
        T = fit.T_bag_obs.copy()
        T[2, 3] += 0.06  # the points 6 cm higher in the bag frame: the bag 6 cm lower
        return fit._replace(T_bag_obs=T)

    monkeypatch.setattr(fitting, "fit_sack", sunk)
    scene = render_scene(1, ONE_BAG)
    res = locate(_cloud(scene), "cement_25kg", scene.T_base_camera)
    assert res.bags == []
    (rej,) = [r for r in res.rejected if r.check == "sunk"]
    assert "below the support plane" in rej.reason
    # the rejected pose is kept, in the result's (base) frame: the true one, 6 cm lower
    T_true = scene.T_base_world @ scene.bags[0].T_world_bag
    offset = rej.T_frame_bag[:3, 3] - T_true[:3, 3]
    assert np.linalg.norm(offset[:2]) < 0.01 and offset[2] == pytest.approx(-0.06, abs=0.01)
    out = json.loads(json.dumps(res.to_json()))  # and it goes into the JSON
    assert out["rejected"][0]["check"] == "sunk" and len(out["rejected"][0]["T_frame_bag"]) == 4


def test_locate_rejects_a_fit_standing_on_its_edge(monkeypatch):
    """A sack fitted standing up (held-out stereo mixed scene 53009: a feed sack 88 degrees
    up on a vertical surface beside the pallet, confidence 0.74) is rejected as ``tilt``; the
    same fit turned 30 degrees is not, nor a bag lying either way up."""
    import bagreg.app.fitting as fitting
    from bagreg.app.checks import Measures, tilt
    from bagreg.geometry import make_transform

    fit_sack = fitting.fit_sack

    def standing(*args, **kwargs):  # the bag turned 80 degrees about its x axis, lifted clear
        fit = fit_sack(*args, **kwargs)
        c, s = np.cos(np.radians(80)), np.sin(np.radians(80))
        R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
        up = np.linalg.inv(make_transform(R, np.array([0.0, 0.0, 0.35])))
        return fit._replace(T_bag_obs=up @ fit.T_bag_obs)

    monkeypatch.setattr(fitting, "fit_sack", standing)
    scene = render_scene(1, ONE_BAG)
    res = locate(_cloud(scene), "cement_25kg", scene.T_base_camera)
    assert res.bags == []
    assert any(r.check == "tilt" and "degrees off lying flat" in r.reason for r in res.rejected)
    m = Measures(0.9, 0.002, 0.0, 0.15, 0.8, 0.0, 1.0, 30.0)
    assert tilt(m, LocateConfig()) is None
    assert tilt(m._replace(tilt_deg=46.0), LocateConfig()) is not None
    assert tilt(m._replace(tilt_deg=46.0), LocateConfig(max_tilt_deg=60.0)) is None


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
            "--out",
            str(tmp_path / "view"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)  # the pictures add nothing to stdout
    assert out["frame"] == "base" and len(out["bags"]) >= 1
    # --out: what demo writes, for any frame: the result, both views and the segmentation
    from PIL import Image

    view = tmp_path / "view"
    assert json.loads((view / "result.json").read_text())["bags"] == out["bags"]
    for name in ("locate.png", "segmentation.png"):
        img = np.asarray(Image.open(view / name).convert("L"), dtype=float)
        assert img.shape[0] > 200 and img.std() > 5, name  # a picture, not a blank page
    html = (view / "locate.html").read_text()
    assert "plotly" in html and f"bag {len(out['bags'])} (" in html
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
    # the bags are fitted on two threads: one gives the same bags, in the same order
    serial = locate(_cloud(scene), template, scene.T_base_camera, LocateConfig(workers=1))
    assert len(serial.bags) == len(res.bags)
    for a, b in zip(serial.bags, res.bags, strict=True):
        np.testing.assert_allclose(a.T_frame_bag, b.T_frame_bag, atol=1e-9)


def test_instance_points_from_voxels_match_the_nearest_neighbour_lookup():
    """``locate`` labels the raw points by the voxel they went into; without that map
    (Open3D's voxel grid) it asks for the nearest processed point: the same points, but
    for a few along the instance's outline."""
    from bagreg.app.instances import full_resolution
    from bagreg.app.locate import BAG_CELL
    from bagreg.preprocess import preprocess

    cloud = _cloud(render_scene(3))[::3]
    seg = preprocess(cloud, BAG_CELL)
    by_voxel = full_resolution(cloud, seg, 0.01)
    by_nearest = full_resolution(cloud, seg._replace(source=None), 0.01)
    assert len(by_voxel) == len(by_nearest) == len(seg.instances) >= 3
    for a, b in zip(by_voxel, by_nearest, strict=True):
        shared = len({tuple(p) for p in a} & {tuple(p) for p in b})
        assert shared >= 0.95 * max(len(a), len(b))


@pytest.mark.parametrize(
    "fill,sag,twist,dent",
    [
        (1.0, 0.0, 0.0, 0.0),
        (0.88, 0.0, 0.0, 0.0),
        (0.9, 0.015, -0.03, 0.0),
        (0.95, 0.01, 0.02, 0.02),
    ],
)
def test_sack_fit_recovers_pose_and_shape_of_a_deformed_half_seen_sack(fill, sag, twist, dent, rng):
    """The sack's own surface model, with fill, sag and twist free, puts the frame back on
    the undeformed sack from a rigid fit 5 mm and 1 deg off, though a neighbour hides one
    side (where a rigid template slides sideways) and a 2 cm dent pulls at the surface."""
    from bagreg.app.sack_fit import fit_sack
    from bagreg.geometry import euler_to_matrix, make_transform

    shape = get_template("cement_25kg")
    dents = np.array([[0.1, -0.05, 0.08, dent]]) if dent else np.zeros((0, 4))
    deform = Deformation(fill=fill, sag=sag, twist=twist, dents=dents)
    top = deform.apply(shape, sample_sack_top(shape, 5000, rng))
    top = top[top[:, 1] > -0.12]  # a neighbour hides one side
    top = top + rng.normal(0, 0.001, top.shape)
    off = make_transform(
        euler_to_matrix(np.array([1.0, -0.5, 0.5]), "ZYX"), np.array([0.005, -0.004, 0.005])
    )
    fit = fit_sack(top, off, shape)
    assert np.abs(fit.T_bag_obs[:3, 3]).max() < (0.003 if dent else 0.002)
    assert object_symmetric_err_r(fit.T_bag_obs[:3, :3], np.eye(3), SACK_SYMMETRIES[:1]) < 0.3
    assert fit.fill == pytest.approx(fill, abs=0.03)
    assert fit.sag == pytest.approx(sag, abs=0.004)
    assert fit.twist == pytest.approx(twist, abs=0.01)


def test_sack_fit_holds_a_bottom_layer_sack_on_its_support_plane():
    """An under-filled, wrinkled, dented sack seen from an oblique camera: the plane it rests
    on pins its seam plane, which the top alone leaves to trade against the fill (without the
    plane the fit put it ~2 mm low here, 5-10 mm on scenes where less of the slopes shows)."""
    from bagreg.app.sack_fit import fit_sack
    from bagreg.geometry import euler_to_matrix, inverse, make_transform

    shape = get_template("cement_25kg")
    deform = Deformation(
        fill=0.86,
        sag=0.007,
        twist=0.03,
        dents=np.array([[0.15, 0.05, 0.07, 0.013], [-0.2, -0.1, 0.06, 0.015]]),
        wrinkle_amplitude=0.0027,
        wrinkle_wavelength=0.1,
        wrinkle_phase=1.0,
    )
    T_cam_bag = make_transform(
        euler_to_matrix(np.array([30.0, 10.0, -5.0]), "ZYX"), np.array([0.1, -0.2, 1.8])
    )
    n = T_cam_bag[:3, 2]  # the support plane, camera frame: through the bag origin
    plane = (n, float(-n @ T_cam_bag[:3, 3]))
    off = make_transform(
        euler_to_matrix(np.array([1.0, -0.5, 0.5]), "ZYX"), np.array([0.005, -0.004, 0.005])
    )
    for seed in range(3):
        rng = np.random.default_rng(seed)
        top = deform.apply(shape, sample_sack_top(shape, 3000, rng))
        top += rng.normal(0, 0.002, top.shape)
        obs = top @ T_cam_bag[:3, :3].T + T_cam_bag[:3, 3]
        fit = fit_sack(obs, off @ inverse(T_cam_bag), shape, support=plane)
        err = fit.T_bag_obs @ T_cam_bag  # identity for a perfect fit
        assert abs(err[2, 3]) < 0.0006
        assert np.abs(err[:2, 3]).max() < 0.002
        assert fit.fill == pytest.approx(0.86, abs=0.025)


def test_sack_fit_weighs_its_residuals_by_the_sensors_noise():
    """A sack 2.6 m from a stereo camera (8 mm of noise along the rays): the residuals are
    scaled by that noise, not by a fixed 2 mm, so the support plane and the shape priors keep
    their weight against the data, and the reach (three times the noise) does not cut the
    noise's tails. Over 30 noise draws the seam plane stays within 0.8 mm of the plane (at
    2 mm: up to 1.5 mm off) and the error along the length averages under 1.5 mm (1.8)."""
    from bagreg.app.sack_fit import fit_sack
    from bagreg.geometry import euler_to_matrix, inverse, make_transform

    shape = get_template("cement_25kg")
    deform = Deformation(
        fill=0.9, sag=0.008, twist=0.02, dents=np.array([[0.15, 0.05, 0.07, 0.012]])
    )
    T_cam_bag = make_transform(
        euler_to_matrix(np.array([30.0, 10.0, -5.0]), "ZYX"), np.array([0.3, -0.2, 2.6])
    )
    n = T_cam_bag[:3, 2]
    plane = (n, float(-n @ T_cam_bag[:3, 3]))
    off = make_transform(
        euler_to_matrix(np.array([1.0, -0.5, 0.5]), "ZYX"), np.array([0.005, -0.004, 0.005])
    )
    errors = []
    for seed in range(30):
        rng = np.random.default_rng(seed)
        obs = deform.apply(shape, sample_sack_top(shape, 2000, rng))
        obs = obs @ T_cam_bag[:3, :3].T + T_cam_bag[:3, 3]
        rays = obs / np.linalg.norm(obs, axis=1, keepdims=True)
        obs = obs + rays * rng.normal(0, 0.008, (len(obs), 1))
        fit = fit_sack(obs, off @ inverse(T_cam_bag), shape, support=plane, depth_noise=0.008)
        errors.append((fit.T_bag_obs @ T_cam_bag)[:3, 3])  # zero for a perfect fit
    errors = np.abs(errors)
    assert errors[:, 2].max() < 0.0008
    assert errors[:, 0].mean() < 0.0015


def test_sack_fit_keeps_the_rigid_fit_when_only_the_flat_crown_is_seen(rng):
    from bagreg.app.sack_fit import fit_sack

    shape = get_template("cement_25kg")
    top = sample_sack_top(shape, 3000, rng)
    crown = top[top[:, 2] > 0.95 * shape.height]
    start = np.eye(4)
    start[0, 3] = 0.01
    fit = fit_sack(crown, start, shape)
    np.testing.assert_array_equal(fit.T_bag_obs, start)
    assert fit.fill == 1.0


def test_depth_index_tells_free_space_from_what_lies_behind():
    """A wall seen 2 m away: points in front of it along the same rays are in free space
    (the camera would have seen them instead), points behind it or off the seen rays not."""
    from bagreg.app.locate import DepthIndex

    g = np.linspace(-0.2, 0.2, 81)
    u, v = np.meshgrid(g, g)
    wall = np.stack([u.ravel() * 2.0, v.ravel() * 2.0, np.full(u.size, 2.0)], axis=1)
    index = DepthIndex(wall, 0.013)  # cells of several points, none on a cell boundary
    rays = wall[::7] / 2.0
    assert index.free_space(rays * 1.5, 0.03) == (1.0, 1.0)
    assert index.free_space(rays * 1.99, 0.03) == (0.0, 1.0)  # within the margin
    assert index.free_space(rays * 2.5, 0.03) == (0.0, 1.0)
    aside = np.array([[1.0, 1.0, 1.0]])  # a direction the camera did not see
    assert index.free_space(aside, 0.03) == (0.0, 0.0)
    half = np.concatenate([rays[:10] * 1.5, np.tile(aside, (10, 1))])
    assert index.free_space(half, 0.03) == (1.0, 0.5)


def test_rendered_depth_is_unbiased_on_slopes():
    """A pixel reports the depth of its centre ray: the points of an undeformed sack, with
    the sensor's noise off, lie on its surface on the crown and the slopes alike (taking
    whichever surface sample fell into a pixel biased slopes 2-3 mm toward the camera)."""
    from bagreg.data.scenes import CameraModel, SceneConfig
    from bagreg.geometry import inverse

    cam = CameraModel(noise_at_1m=0.0, quantisation=1e-6, flying_fraction=0.0)
    cfg = SceneConfig(bags=(1, 1), deformation=0.0, templates=("cement_25kg",))
    scene = render_scene(4, cfg, cam)
    pts = _cloud(scene)
    T_bag_camera = inverse(inverse(scene.T_world_camera) @ scene.bags[0].T_world_bag)
    b = pts @ T_bag_camera[:3, :3].T + T_bag_camera[:3, 3]
    shape = get_template("cement_25kg")
    q = shape.top_height(b[:, 0], b[:, 1])
    on = (q > 0.3 * shape.height) & (np.abs(b[:, 2] - q) < 0.02)
    slope = on & (q < 0.8 * shape.height)
    assert slope.sum() > 500
    assert abs(np.median(b[slope, 2] - q[slope])) < 0.0003


def test_flying_pixels_lie_between_the_two_sides_of_an_edge():
    """Every flying pixel mixes the depths across its edge: none rises above the sacks."""
    from bagreg.data.scenes import CameraModel, SceneConfig

    cam = CameraModel(noise_at_1m=0.0, quantisation=1e-6, flying_fraction=1.0)
    scene = render_scene(2, SceneConfig(second_layer_probability=0.0), cam)
    pts = _cloud(scene)
    world = pts @ scene.T_world_camera[:3, :3].T + scene.T_world_camera[:3, 3]
    tallest = get_template(scene.bags[0].template).height
    assert world[:, 2].max() < tallest + 0.01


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


def test_kmeans_separates_two_touching_footprints():
    from bagreg.app.instances import kmeans

    rng = np.random.default_rng(0)
    a = rng.uniform([0.0, 0.0], [0.8, 0.5], (300, 2))
    b = rng.uniform([0.8, 0.0], [1.6, 0.5], (300, 2))  # touching a along x = 0.8
    labels = kmeans(np.concatenate([a, b]), 2, seed=3)
    first, second = np.bincount(labels[:300]).argmax(), np.bincount(labels[300:]).argmax()
    assert first != second
    assert (labels[:300] == first).mean() > 0.9 and (labels[300:] == second).mean() > 0.9
    np.testing.assert_array_equal(labels, kmeans(np.concatenate([a, b]), 2, seed=3))


def test_an_empty_frame_is_refused_with_a_box_template():
    from bagreg.errors import BagregError

    with pytest.raises(BagregError, match="finite point"):
        locate(np.zeros((0, 3)), "box:0.4x0.3x0.2")


def test_a_template_larger_than_the_whole_frame_is_refused(rng):
    """A 5 m carton in a frame 1 m across: wrong template or units, said at once (CLI exit 2)."""
    g = np.mgrid[-0.5:0.5:0.01, -0.4:0.4:0.01].reshape(2, -1).T
    floor = np.c_[g, 1.5 + rng.normal(0, 0.001, len(g))]
    for template in ("box:5x5x1", "cement_25kg,box:4x3x1"):
        with pytest.raises(BagregError, match="larger than the whole frame"):
            locate(floor, template)
    assert locate(floor, "box:0.4x0.3x0.2").bags == []  # a carton that fits: searched


def test_sacks_pressed_together_without_a_seam_are_split_when_one_fit_fails(monkeypatch):
    """Pallet scene 37 of the sack generator: two pellet sacks side by side whose seam does
    not show (one of them 57% in view), one instance of 1.5 sacks' footprint. Fitted as one
    sack it is rejected; split all the same (the second chance in ``locate._fit_bags``), the
    sack wholly in view is found, in its place. (Their crowns do tell them apart at the first
    split; here they are taken not to, as where a far camera's noise hides them.)"""
    import bagreg.app.instances as instances
    import bagreg.app.locate as loc
    from bagreg.app.demo import measure
    from bagreg.data.scenes import SceneConfig

    monkeypatch.setattr(instances, "crown_labels", lambda *args: None)

    scene = render_scene(37, SceneConfig(kind="sacks", world="pallet"))
    template = scene.bags[0].template
    errs = measure(locate(_cloud(scene), template, scene.T_base_camera), scene)
    assert [e.truth_id for e in errs] == [1]
    assert errs[0].position_mm < 10 and errs[0].rotation_deg < 3
    monkeypatch.setattr(loc, "_area_ratio", lambda ctx, i: 0.0)  # no second chance
    # the fit as one sack is claimed then (``fitting.claim``: the rest, mostly out of view,
    # fails only ``in_view``): the same sack, from its inliers
    again = measure(locate(_cloud(scene), template, scene.T_base_camera), scene)
    assert [e.truth_id for e in again] == [1] and again[0].position_mm < 10
    monkeypatch.setattr(loc, "claim", lambda ctx, fitted: None)  # nor that
    assert not locate(_cloud(scene), template, scene.T_base_camera).bags


def test_a_second_sack_in_a_fit_rejected_for_its_confidence_is_fitted_too(monkeypatch):
    """Structured-light pallet scene 23001: two cement sacks side by side, one cut by the
    image border (58% in view), one instance of 1.3 sacks' footprint (under ``split_ratio``:
    not split). The sack wholly in view is fitted right, but only 48% of the instance's
    points lie on it and the fit is rejected. Claimed (``fitting.claim``): its inliers
    refitted and the rest fitted as a second sack, both are found within 5 mm, with the
    fraction of the instance the two explain (0.84) as their confidence."""
    import bagreg.app.locate as loc
    from bagreg.app.demo import measure
    from bagreg.data.scenes import SceneConfig

    scene = render_scene(23001, SceneConfig(kind="sacks", world="pallet"))
    template = scene.bags[0].template
    res = locate(_cloud(scene), template, scene.T_base_camera)
    errs = measure(res, scene)
    assert sorted(e.truth_id for e in errs) == [0, 1]
    assert all(e.position_mm < 5 and e.rotation_deg < 3 for e in errs)
    assert all(0.6 < b.confidence < 0.95 for b in res.bags)
    # the two must explain min_confidence of the instance together
    strict = LocateConfig(min_confidence=0.9)
    assert not locate(_cloud(scene), template, scene.T_base_camera, strict).bags
    monkeypatch.setattr(loc, "claim", lambda ctx, fitted: None)
    res = locate(_cloud(scene), template, scene.T_base_camera)
    assert not res.bags and [r.check for r in res.rejected] == ["confidence"]


def test_a_sack_beside_one_mostly_out_of_view_is_claimed_alone(monkeypatch):
    """Structured-light pallet scene 38003: a feed sack wholly in view, end to end with one
    cut by the image border, in one instance; fitted as one sack, only 47% of the points lie
    on it. Claimed, the rest's fit lies on the cut sack (within 2 cm) but fails ``in_view``
    (it is mostly out of view): the sack in view is reported, the cut one rejected for that
    alone. Where the rest's fit fails any other check, nothing is claimed."""
    import bagreg.app.fitting as fitting
    from bagreg.app.demo import measure
    from bagreg.data.scenes import SceneConfig

    scene = render_scene(38003, SceneConfig(kind="sacks", world="pallet"))
    template = scene.bags[0].template
    res = locate(_cloud(scene), template, scene.T_base_camera)
    errs = {e.truth_id: e for e in measure(res, scene)}
    assert 1 in errs and errs[1].position_mm < 5 and errs[1].rotation_deg < 2
    cut = scene.T_base_world @ scene.bags[0].T_world_bag
    assert 0 not in errs
    assert any(
        r.check == "in_view" and np.linalg.norm(r.T_frame_bag[:3, 3] - cut[:3, 3]) < 0.02
        for r in res.rejected
    )
    monkeypatch.setattr(fitting, "UNSEEN_CHECKS", frozenset())
    res = locate(_cloud(scene), template, scene.T_base_camera)
    assert 1 not in {e.truth_id for e in measure(res, scene)}


def test_points_too_thin_to_be_a_bag_hold_none():
    from types import SimpleNamespace

    from bagreg.app.fitting import holds_no_bag

    ctx = SimpleNamespace(
        segmentation=SimpleNamespace(plane=SimpleNamespace(normal=np.array([0.0, 0.0, -1.0]))),
        footprint=0.65 * 0.42,
    )
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 1, 4000)
    # films round a load seen edge-on: four lines 1.3 x 1.1 m, 1 cm thick, up to 15 cm high
    x = np.concatenate([s[:1000] * 1.3, s[1000:2000] * 1.3, np.zeros(1000), np.full(1000, 1.3)])
    y = np.concatenate([np.zeros(1000), np.full(1000, 1.1), s[2000:3000] * 1.1, s[3000:] * 1.1])
    film = np.column_stack([x, y, 2.0 + rng.uniform(0, 0.15, 4000)])
    film[:, :2] += rng.normal(0, 0.003, (4000, 2))
    assert holds_no_bag(ctx, film)
    # a sack's part 15 x 30 cm
    part = np.column_stack(
        [rng.uniform(0, 0.15, 3000), rng.uniform(0, 0.3, 3000), np.full(3000, 2.0)]
    )
    assert not holds_no_bag(ctx, part)
    assert not holds_no_bag(ctx, np.concatenate([film, part]))


@pytest.mark.slow
@pytest.mark.parametrize("seed, kind", [(40048, "mixed"), (43044, "sacks")])
def test_a_sack_joined_to_the_stretch_wrap_round_its_load_is_claimed_alone(seed, kind):
    """Stereo pallet scenes. Mixed 40048: a salt sack at the load's edge, its instance joined
    to the stretch wrap's four films round the load (42% of its points), fitted 3 mm off and
    rejected for its confidence (0.58); the rest, films seen edge-on, holds no bag
    (``fitting.holds_no_bag``), and the sack is reported alone. Sacks 43044: one rice sack,
    the wrap round it 5-10 cm from its sides (confidence 0.58 too), lost while the rest had
    also to reach 20 cm beyond the sack (session 31's ``reaches_far``)."""
    from bagreg.app.demo import measure
    from bagreg.data.scenes import SceneConfig

    scene = render_scene(seed, SceneConfig(kind=kind, world="pallet"), sensor="stereo")
    sack = next(b for b in scene.bags if not b.template.startswith("box:"))
    res = locate(_cloud(scene), sack.template, scene.T_base_camera)
    errs = {e.truth_id: e for e in measure(res, scene._replace(bags=[sack]))}
    assert 0 in errs and errs[0].position_mm < 5 and errs[0].rotation_deg < 2


@pytest.mark.slow
@pytest.mark.parametrize("sensor", ["structured_light", "stereo"])
def test_a_sack_beside_one_cut_by_the_border_is_claimed_off_its_footprint(sensor):
    """Used sack scene 44008: two sacks side by side 1.3 m under the camera, one 60% in
    view, one instance. Fitted as one it is rejected for its confidence (0.49); refitted on
    its inliers the sack wholly in view passes every check, but the rest also held that
    sack's rounded edges and sides, and its fit sank 4 cm into the pallet and slid into free
    space: both sacks were lost. The rest less the first sack's footprint is fitted instead
    (``fitting.claim``): the sack in view is found, and the cut one too (structured light)
    or rejected as mostly out of view (stereo)."""
    from bagreg.app.demo import measure
    from bagreg.data.scenes import SceneConfig

    scene = render_scene(44008, SceneConfig(kind="sacks", world="pallet"), sensor=sensor)
    res = locate(_cloud(scene), scene.bags[0].template, scene.T_base_camera)
    errs = {e.truth_id: e for e in measure(res, scene)}
    assert 1 in errs and errs[1].position_mm < 5 and errs[1].rotation_deg < 2
    if sensor == "structured_light":
        assert 0 in errs and errs[0].position_mm < 10 and errs[0].rotation_deg < 3
    else:
        assert [r.check for r in res.rejected] == ["in_view"]


def test_no_second_bag_is_claimed_over_the_first(monkeypatch):
    """Plane scene 1033: two second-layer sacks 14 cm apart on a bottom one. Their fit as one
    (45 mm off) is rejected for its confidence; refitted on its inliers (35 mm off) and with
    the rest fitted (13 mm off), the two pass every check, but they lie one over the other
    (70% of a footprint shared): no side-by-side pair, nothing claimed
    (``fitting.MAX_CLAIM_OVERLAP``)."""
    import bagreg.app.fitting as fitting
    from bagreg.app.demo import measure

    scene = render_scene(1033)
    template = scene.bags[0].template
    errs = measure(locate(_cloud(scene), template, scene.T_base_camera), scene)
    assert errs and all(e.position_mm < 20 for e in errs)
    monkeypatch.setattr(fitting, "MAX_CLAIM_OVERLAP", 1.0)
    errs = measure(locate(_cloud(scene), template, scene.T_base_camera), scene)
    assert any(e.position_mm > 20 for e in errs)  # the guard is what keeps it out


@pytest.mark.parametrize("seed", [22002, 23018])
def test_a_lone_sack_stands_on_the_deck_not_on_a_plane_its_crown_s_height_under_it(seed):
    """Structured-light pallet scenes: one sack on a deck whose crown stands at 0.8 of its
    template's height (filled to 85-100%, and a dome). Counted only at the template's
    height, the plane of the cross boards under the deck's gaps (22002, 22 mm under it) or
    the floor (23018, seen from 3.1 m) scored best, the deck was fitted with the sack, and
    the fit was rejected for its confidence; counted over the crown
    (``support.SACK_TOP_LOW``), the deck is the support and the sack is found."""
    from bagreg.app.demo import measure
    from bagreg.data.scenes import SceneConfig

    scene = render_scene(seed, SceneConfig(kind="sacks", world="pallet"))
    res = locate(_cloud(scene), scene.bags[0].template, scene.T_base_camera)
    errs = measure(res, scene)
    assert len(errs) == 1 and errs[0].position_mm < 5 and errs[0].rotation_deg < 2


def _domes(sacks, turn_deg, length=0.55, width=0.35, height=0.09, seed=0):
    """Filled sacks seen from above: each ``(x, y, yaw_deg)`` a dome ``height`` high on a
    ``length x width`` footprint, whose seams with its neighbours sag to a third of that, the
    whole layout turned by ``turn_deg``, with 4 mm of depth noise; and each point's sack."""
    g = np.random.default_rng(seed)

    def rotation(deg):
        c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
        return np.array([[c, -s], [s, c]])

    pts, owner = [], []
    for k, (cx, cy, yaw) in enumerate(sacks):
        u = g.uniform(-length / 2, length / 2, 4000)
        v = g.uniform(-width / 2, width / 2, 4000)
        dome = np.sqrt(1 - (2 * u / length) ** 2) * np.sqrt(1 - (2 * v / width) ** 2)
        z = height * (0.33 + 0.67 * dome) + g.normal(0, 0.004, len(u))
        xy = np.c_[u, v] @ rotation(yaw).T + [cx, cy]
        pts.append(np.c_[xy @ rotation(turn_deg).T, z])
        owner.append(np.full(len(u), k))
    return np.vstack(pts), np.concatenate(owner)


def test_touching_sacks_in_two_rows_are_split_along_their_seams():
    """Five sacks in two rows, two lengthwise and three crosswise, the layout turned 30
    degrees (stereo sack scene 19030's): each part holds one sack. k-means on the footprint
    cut across the crosswise ones."""
    from bagreg.app.locate import footprint_area, split_touching

    up = np.array([0.0, 0.0, 1.0])
    sacks = [(0.0, 0.0, 0), (0.57, 0.0, 0), (-0.09, 0.47, 90), (0.3, 0.47, 90), (0.69, 0.47, 90)]
    points, owner = _domes(sacks, 30.0)
    one = _domes([(0.0, 0.0, 0)], 30.0)[0]
    area = footprint_area(one[:, :2])
    for seed in range(3):  # k-means' seed: it merged all five or cut two sacks in each
        masks = split_touching(points, up, 0.0, area, 0.09, 1.5, seed)
        assert len(masks) == 5
        for m in masks:  # each part is one sack's (but for cells astride a seam) ...
            assert np.bincount(owner[m], minlength=5).max() >= 0.95 * m.sum()
        # ... and each sack has a part
        owners = sorted(np.bincount(owner[m], minlength=5).argmax() for m in masks)
        assert owners == list(range(5))
    assert len(split_touching(one, up, 0.0, area, 0.09, 1.5, 0)) == 1  # one sack stays whole


@pytest.mark.slow
def test_far_stereo_sacks_do_not_stand_on_their_own_crowns_plane():
    """Used stereo sack scene 43027: two sugar sacks 2.85 m under the camera, the deck a
    lesser peak of the heights (scoring 0.069), the floor a plane scoring 0.017 and the
    plane of the sacks' crowns, on which nothing stands, 0.002: within a tenth of the
    floor's, it was chosen as the support, and both sacks were lost. A plane scoring under
    ``WEAK_PLANES_BELOW`` does not tie with one scoring over it: the floor is chosen, the
    deck found in its noise (``_deck_in_noise``), and both sacks are found."""
    from bagreg.app.demo import measure

    scene = render_scene(43027, SceneConfig(kind="sacks", world="pallet"), sensor="stereo")
    res = locate(_cloud(scene), scene.bags[0].template, scene.T_base_camera)
    T_world_camera = np.linalg.inv(scene.T_base_world) @ scene.T_base_camera
    deck_offset = T_world_camera[2, 3]  # the camera's height over the deck (world z = 0)
    assert res.settings["support_plane"]["offset_camera"] == pytest.approx(deck_offset, abs=0.01)
    errs = measure(res, scene)
    assert len(res.bags) == len(scene.bags) == len(errs) == 2
    assert all(e.position_mm < 10 and e.rotation_deg < 3 for e in errs)


@pytest.mark.slow
def test_the_support_s_direction_is_the_floor_s_not_the_crowns_of_two_large_sacks():
    """Used stereo sack scene 43029: two sugar sacks fill much of the view 1.27 m under the
    camera, and RANSAC's plane of most points is their crowns', 2.7 degrees off level; in
    the stereo noise the floor's direction stacked the points only 1.14 times as sharply,
    under the 1.5 a switch needed, so the support plane came out 1.9 degrees off, 14-19 mm
    low under the sacks, which were fitted 11-16 mm off. A plane as bumpy as crowns is left
    for a flat one's direction that stacks the points as sharply (``LAYERING_MARGIN``)."""
    from bagreg.app.demo import measure

    scene = render_scene(43029, SceneConfig(kind="sacks", world="pallet"), sensor="stereo")
    res = locate(_cloud(scene), scene.bags[0].template, scene.T_base_camera)
    normal = np.array(res.settings["support_plane"]["normal_camera"])
    up = scene.T_base_camera[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    assert np.degrees(np.arccos(abs(normal @ up))) < 0.3
    errs = measure(res, scene)
    assert len(errs) == 2 and all(e.position_mm < 6 and e.rotation_deg < 2 for e in errs)


@pytest.mark.slow
def test_sacks_seen_from_far_rest_on_the_deck_not_the_floor():
    """A stereo camera 2.8 m over the floor, five 0.10 m sacks hiding most of a deck 0.10 m
    above it (realistic sack scene 24006): the deck is only a lesser peak of the heights in
    10 mm of noise, and the floor scored as the support with the deck's own points for sack
    tops, so the sacks were fitted free of it, 7-15 mm high. The support is the deck, at its
    height to a few millimetres (the frame's own depth bias included), and the sacks rest on
    it."""
    scene = render_scene(24006, SceneConfig(kind="sacks", world="pallet"), sensor="stereo")
    res = locate(_cloud(scene), scene.bags[0].template, scene.T_base_camera)
    T_world_camera = np.linalg.inv(scene.T_base_world) @ scene.T_base_camera
    deck_offset = T_world_camera[2, 3]  # the camera's height over the deck (world z = 0)
    assert res.settings["support_plane"]["offset_camera"] == pytest.approx(deck_offset, abs=0.005)
    truths = [scene.T_base_world @ b.T_world_bag for b in scene.bags]
    assert len(res.bags) >= 4
    for b in res.bags:
        t = min(truths, key=lambda t: np.linalg.norm(t[:3, 3] - b.T_frame_bag[:3, 3]))
        assert abs(b.T_frame_bag[2, 3] - t[2, 3]) < 0.008  # base z: up
