"""``locate`` with box templates, mixed pallets and an ROI (``app.mixed``), and its CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest

from bagreg.app.locate import LocateConfig, locate
from bagreg.data.carton_pallet import DECK_SIZE, render
from bagreg.errors import BagregError
from bagreg.io import depth_to_points

PALLET = (-0.02, DECK_SIZE[0] + 0.03, -0.02, DECK_SIZE[1] + 0.05)


def _located(seed: int, kind: str, sensor: str | None = None):
    """A pallet-world scene of ``kind`` and ``locate`` on it with every template it holds, in
    one call (as the realistic report calls it)."""
    from bagreg.data.scenes import SceneConfig, render_scene

    scene = render_scene(seed, SceneConfig(kind=kind, world="pallet"), sensor=sensor)
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    templates = list(dict.fromkeys(b.template for b in scene.bags))
    res = locate(pts[np.isfinite(pts).all(axis=1)], ",".join(templates), scene.T_base_camera)
    return scene, res


def _one_within(scene, res, bag, reach: float, tol: float) -> None:
    """Of the packages ``res`` reports within ``reach`` (metres, horizontally) of the scene's
    ``bag``, there is one, with its template, and its origin lies within ``tol`` of the truth."""
    from bagreg.app.templates import parse_templates

    T = scene.T_base_world @ bag.T_world_bag
    near = [f for f in res.bags if np.linalg.norm(f.T_frame_bag[:2, 3] - T[:2, 3]) < reach]
    assert [f.template for f in near] == [parse_templates(bag.template)[0].name]
    assert np.linalg.norm(near[0].T_frame_bag[:3, 3] - T[:3, 3]) < tol


@pytest.mark.slow
def test_locate_reports_each_carton_once_with_its_template():
    scene = render(21)  # a seed that chose no setting
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    res = locate(
        pts,
        "cement_25kg,box:0.4x0.3x0.2,box:0.6x0.4x0.25",
        scene.T_base_camera,
        LocateConfig(roi=PALLET, tool_yaw_deg=90.0),
    )
    assert res.frame == "base" and len(res.bags) == 13 and not res.rejected
    names = sorted(b.template for b in res.bags)
    assert names.count("box:0.6x0.4x0.25") == 2 and names.count("box:0.4x0.3x0.2") == 11
    for b in res.bags:
        truth = min(
            scene.cartons,
            key=lambda c: np.hypot(c.x - b.T_frame_bag[0, 3], c.y - b.T_frame_bag[1, 3]),
        )
        top = np.array([truth.x, truth.y, truth.z + truth.height])
        assert np.linalg.norm(b.grasp_point - top) < 0.012
        assert b.approach @ np.array([0.0, 0.0, -1.0]) > 0.999
        assert b.T_frame_bag[1, 0] >= 0.0  # of its two poses, the one whose x is nearer 90 deg
        assert b.confidence > 0.8 and b.coverage > 0.5
    out = res.to_json()
    assert out["settings"]["roi"][:4] == list(PALLET) and out["settings"]["roi_frame"] == "base"
    assert "support_plane" in out["settings"]
    assert [b["id"] for b in out["bags"]] == list(range(13))


def test_roi_without_points_is_a_clear_error():
    scene = render(21, cartons=[])
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    with pytest.raises(BagregError, match="no point of the frame lies in it"):
        locate(pts, "box:0.4x0.3x0.2", scene.T_base_camera, LocateConfig(roi=(5, 6, 5, 6)))


@pytest.mark.parametrize(
    "args, message",
    [
        (["--template", "box:0.4x0.3"], "expected box:LxWxH"),
        (["--template", "box:0.4x0.3x-1"], "positive"),
        (["--template", "box:0.4x0.3x0.2", "--roi", "1,2,3"], "xmin,xmax,ymin,ymax"),
    ],
)
def test_cli_bad_template_or_roi_exits_2(tmp_path, args, message):
    pts = tmp_path / "s.xyz"
    np.savetxt(pts, np.random.default_rng(0).uniform(0, 1, (50, 3)))
    r = subprocess.run(
        [sys.executable, "-m", "bagreg.cli", "locate", str(pts), *args, "--json"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and message in r.stderr and r.stdout == ""
    assert "Traceback" not in r.stderr


def test_sack_by_size_uses_the_parametric_model():
    from bagreg.data.bags import SackShape, sample_sack_top
    from bagreg.geometry import make_transform

    shape = SackShape(0.7, 0.45, 0.13, 4.0)
    top = sample_sack_top(shape, 6000, np.random.default_rng(1))
    T_camera_bag = make_transform(np.diag([1.0, -1.0, -1.0]), np.array([0.05, -0.02, 1.8]))
    plane = np.stack(np.meshgrid(np.linspace(-1, 1, 120), np.linspace(-1, 1, 120)), -1).reshape(
        -1, 2
    )
    plane = np.concatenate([plane, np.zeros((len(plane), 1))], axis=1)
    plane = plane[(np.abs(plane[:, 0]) > 0.4) | (np.abs(plane[:, 1]) > 0.28)]
    pts = np.concatenate([top, plane]) @ T_camera_bag[:3, :3].T + T_camera_bag[:3, 3]
    res = locate(pts, "sack:0.7x0.45x0.13")
    assert len(res.bags) == 1 and res.bags[0].template == "sack:0.7x0.45x0.13"
    assert np.linalg.norm(res.bags[0].T_frame_bag[:3, 3] - T_camera_bag[:3, 3]) < 0.01
    out = json.loads(json.dumps(res.to_json()))
    assert out["bags"][0]["template"] == "sack:0.7x0.45x0.13"


def test_sacks_of_a_mixed_pallet_stand_on_the_cartons_deck():
    """On a mixed pallet the sacks stand on the deck the cartons were found on. Of the points
    the cartons leave, the sack's own choice of plane took a layer 9 cm over the deck (its
    crowns with the cartons' rims), and its fit was rejected as sunk (stereo mixed scene
    10001, camera 1.9 m over the deck)."""
    scene, res = _located(10001, "mixed", "stereo")
    sack = next(b for b in scene.bags if b.kind == "sack")
    T = scene.T_base_world @ sack.T_world_bag
    mine = [b for b in res.bags if b.template == sack.template]
    assert any(np.linalg.norm(b.T_frame_bag[:3, 3] - T[:3, 3]) < 0.02 for b in mine)
    deck = res.settings["support_plane"]
    own = res.settings["per_template"][sack.template]["support_plane"]
    assert own["offset_camera"] == pytest.approx(deck["offset_camera"])


def test_a_cartons_yaw_is_its_outlines_not_the_gaps_beside_it():
    """Cartons of a row jittered a few degrees apart leave wedge-shaped gaps, and the score's
    1 cm strips outside a carton's sides prefer the yaw that runs along them. The outline fit
    is exact to a fraction of a degree: its small correction is kept (structured-light
    carton scene 12031, two 0.25 x 0.18 m cartons near 45 degrees, refined 2.4-2.6 degrees
    off; their outlines gave 0.0-0.1)."""
    scene, res = _located(12031, "cartons")
    for i in (5, 10):
        T = scene.T_base_world @ scene.bags[i].T_world_bag
        b = min(res.bags, key=lambda b: np.linalg.norm(b.T_frame_bag[:2, 3] - T[:2, 3]))
        assert np.linalg.norm(b.T_frame_bag[:2, 3] - T[:2, 3]) < 0.005
        R = T[:3, :3].T @ b.T_frame_bag[:3, :3]
        yaw = np.degrees(np.arctan2(R[1, 0], R[0, 0]))
        assert abs((yaw + 90.0) % 180.0 - 90.0) < 1.0


@pytest.mark.slow
def test_a_far_stereo_cameras_cartons_are_scored_on_their_cells_noise():
    """A height-map cell's height is the mean of its points: its noise is the camera's over
    the square root of their number, and the band of a carton's own top is that noise's.
    With the camera's own noise (11 mm here, the cells' 7 mm), the band took in the 2 cm
    dip a stereo camera leaves between touching cartons: two cartons scored too low to be
    kept and a third beside them was lost with them (stereo carton scene 25, camera 2.8 m
    over the deck)."""
    scene, res = _located(25, "cartons", "stereo")
    from bagreg.app.templates import parse_templates

    for i in (2, 3, 4):  # the three it lost, each found once with its own size
        T = scene.T_base_world @ scene.bags[i].T_world_bag
        near = [b for b in res.bags if np.linalg.norm(b.T_frame_bag[:2, 3] - T[:2, 3]) < 0.01]
        assert [b.template for b in near] == [parse_templates(scene.bags[i].template)[0].name]
    truths = [scene.T_base_world @ b.T_world_bag for b in scene.bags]
    for b in res.bags:  # and nothing where no carton is
        assert min(np.linalg.norm(b.T_frame_bag[:2, 3] - T[:2, 3]) for T in truths) < 0.02


@pytest.mark.slow
def test_of_two_sizes_the_better_scoring_takes_the_carton():
    """Two carton sizes compete on a carton by their score on its top. Weighed by their
    footprints' areas, a 0.30 x 0.20 footprint scoring 0.42 took a 0.25 x 0.18 carton that
    scored 0.51 as itself, and its neighbour's place (stereo mixed scene 14009)."""
    from bagreg.app.templates import parse_templates

    scene, res = _located(14009, "mixed", "stereo")
    for i in (7, 8):
        T = scene.T_base_world @ scene.bags[i].T_world_bag
        near = [b for b in res.bags if np.linalg.norm(b.T_frame_bag[:2, 3] - T[:2, 3]) < 0.02]
        assert [b.template for b in near] == [parse_templates(scene.bags[i].template)[0].name]


@pytest.mark.slow
def test_a_carton_cut_by_the_border_takes_the_template_its_height_fits():
    """Two templates of one footprint, 0.40 x 0.30 x 0.20 and x 0.25: on a carton cut by the
    frame's border the better score decided, whatever the heights, and a 0.20 m carton was
    reported as the 0.25 m one, its origin 5 cm under the deck (structured-light carton
    scene 24041, its first carton). Cut or whole, the template whose layer's height is
    nearer the carton's top wins."""
    scene, res = _located(24041, "cartons")
    assert len(res.bags) == len(scene.bags) == 5
    for b in scene.bags:
        _one_within(scene, res, b, 0.02, 0.005)


@pytest.mark.slow
def test_two_small_footprints_tiling_a_larger_cartons_top_are_that_carton():
    """Two 0.40 x 0.30 footprints tile a 0.60 x 0.40 top, each with its inner side on the flat
    top and its other three on the carton's outline: both halves were reported, the 0.60 x
    0.40 carton not (structured-light mixed scene 23048, its second package). A carton kept
    with one side that shows no outline is tried as a larger template across that side."""
    scene, res = _located(23048, "mixed")
    assert len(res.bags) == len(scene.bags) == 3
    _one_within(scene, res, scene.bags[1], 0.2, 0.005)  # the 0.60 x 0.40 carton


@pytest.mark.slow
def test_a_sacks_flat_top_is_no_support_for_the_cartons():
    """A feed sack's top is flat, 7 cm over the deck, and nearer the camera: scoring a tenth
    of the deck's as a support it was chosen, and none of the six cartons beside it was
    found, nor the sack, which stands on the cartons' support (structured-light mixed scene
    16015). The deck, the best-scoring plane, is tried too, and the plane on which the
    search finds more cartons holds them."""
    scene, res = _located(16015, "mixed")
    sp = res.settings["support_plane"]
    best = max(sp["candidates_offset_score"], key=lambda c: c[1])
    assert sp["offset_camera"] == pytest.approx(best[0])
    assert len(scene.bags) == 7
    for b in scene.bags:
        T = scene.T_base_world @ b.T_world_bag
        assert any(np.linalg.norm(f.T_frame_bag[:3, 3] - T[:3, 3]) < 0.01 for f in res.bags)


@pytest.mark.slow
def test_a_deck_as_high_as_the_cartons_is_their_support_not_the_floor():
    """The deck stands 0.147 m over the floor, the cartons are 0.15 m tall: from the floor its
    bare strips beside them look like cartons, and the floor's search found 11 (the 8 cartons
    and 3 strips) against the deck's 8. Cartons whose tops lie in a nearer plane that holds
    cartons itself do not count for the farther one (stereo mixed scene 27019)."""
    scene, res = _located(27019, "mixed", "stereo")
    boxes = [f for f in res.bags if f.template.startswith("box:")]
    truths = [scene.T_base_world @ b.T_world_bag for b in scene.bags if b.kind == "carton"]
    assert len(boxes) == len(truths) == 8
    for f in boxes:  # (a strip was 15 cm under its nearest carton)
        assert min(np.linalg.norm(f.T_frame_bag[:3, 3] - T[:3, 3]) for T in truths) < 0.02


def test_cartons_in_a_nearer_plane_that_holds_cartons_do_not_count_for_a_farther_one():
    from bagreg.app.boxes import _held
    from bagreg.app.footprints import Candidate, Footprint, HeightMap
    from bagreg.app.instances_search import SearchResult
    from bagreg.app.support import SupportPlane

    def plane(offset):
        return SupportPlane(np.array([0.0, 0.0, -1.0]), offset, 0.1, [])

    def carton(z_top, layer, template=0):
        return Candidate(template, 0.0, 0.0, 0.0, z_top, layer, 0.5)

    fps = [Footprint(0.30, 0.20, 0.15), Footprint(0.30, 0.25, 0.20)]
    unseen = HeightMap(np.full((4, 4), np.nan), np.array([-1.0, -1.0]), 0.5)  # nothing beside

    def result(found):
        return SearchResult(found, unseen, 0)

    floor, deck = plane(2.0), plane(1.87)  # the deck 0.13 m over the floor
    on_deck = [carton(0.15, 1)] * 3
    # from the floor: the deck's cartons one carton high (their bottoms in the deck), two
    # bare strips of the deck, a 0.15 m carton over the deck's 0.20 m one (its bottom 5 cm
    # over the deck) and a carton on the floor beside the pallet
    on_floor = [carton(0.28, 2)] * 3 + [carton(0.128, 1)] * 2 + [carton(0.33, 2), carton(0.2, 1)]
    tried = [(deck, None, None, result(on_deck)), (floor, None, None, result(on_floor))]
    assert _held(floor, result(on_floor), tried, fps) == 2
    assert _held(deck, result(on_deck), tried, fps) == 3
    # a nearer plane that holds no carton (a sack's flat top) takes nothing from the deck's
    empty = [(plane(1.70), None, None, result([])), tried[0]]
    assert _held(deck, result(on_deck), empty, fps) == 3
    # a bottom-layer carton whose top is not at the deck's height counts, and so does one of
    # the 0.20 m template standing on a carton out of sight, its bottom 7 cm over the deck
    assert _held(floor, result([carton(0.10, 1), carton(0.40, 2, template=1)]), tried, fps) == 2


def test_a_carton_of_the_floor_inside_the_decks_area_does_not_count_for_the_floor():
    """From the floor, a 0.20 m "carton" on a sack's flat top (held-out stereo mixed 49048):
    the deck, 0.13 m over the floor, is in view beside two of its sides, so it stands inside
    the deck's area, not on the floor, even where the deck's own search found nothing. One
    with the deck beside one side only (a carton on the floor by the pallet) counts."""
    from bagreg.app.boxes import _held
    from bagreg.app.footprints import Candidate, Footprint, HeightMap
    from bagreg.app.instances_search import SearchResult
    from bagreg.app.support import SupportPlane

    def plane(offset):
        return SupportPlane(np.array([0.0, 0.0, -1.0]), offset, 0.1, [])

    cell = 0.005
    xs = np.arange(-0.6, 0.6, cell) + cell / 2  # cell centres, x and y alike
    X, Y = np.meshgrid(xs, xs)
    fps = [Footprint(0.35, 0.25, 0.20)]
    on_sack = Candidate(0, 0.0, 0.0, 0.0, 0.23, 1, 0.5)  # its top 0.23 m over the floor

    def heights(deck_beside):  # the sack's top around the carton, the deck where asked
        h = np.full(X.shape, 0.23)
        h[deck_beside(X, Y)] = 0.13
        return HeightMap(h, np.array([-0.6, -0.6]), cell)

    floor, deck = plane(2.0), plane(1.87)
    both = heights(lambda x, y: np.abs(y) > 0.25)  # the deck past both long sides
    corner = heights(lambda x, y: (y > 0.25) | (x > 0.3))  # past a side and an end
    one = heights(lambda x, y: y > 0.25)  # past one
    none = heights(lambda x, y: np.zeros_like(x, dtype=bool))
    for hm, held in ((both, 0), (corner, 0), (one, 1), (none, 1)):
        res = SearchResult([on_sack], hm, 0)
        tried = [(deck, None, None, SearchResult([], hm, 0)), (floor, None, None, res)]
        assert _held(floor, res, tried, fps) == held
    # the deck's own cartons are not affected: no nearer plane
    res = SearchResult([on_sack._replace(z_top=0.2)], both, 0)
    assert _held(deck, res, [(deck, None, None, res)], fps) == 1


@pytest.mark.slow
def test_cartons_standing_in_a_nearer_deck_are_the_decks_not_the_floors():
    """A mixed pallet's deck 0.13 m over the floor: from the floor, its 0.15 m cartons stand
    one carton high, their bottoms in the deck, and with a 0.20 m carton on the floor where
    a sack lies on the deck and a 0.15 m one over the deck's 0.20 m carton the floor's search
    outnumbered the deck's and was chosen: two wrong poses, the sack missed (held-out
    structured-light mixed scene 33015). Every package is found, each within 5 mm."""
    scene, res = _located(33015, "mixed", "structured_light")
    assert len(res.bags) == len(scene.bags) == 6
    for bag in scene.bags:
        _one_within(scene, res, bag, 0.1, 0.005 if bag.kind == "carton" else 0.01)


@pytest.mark.slow
def test_a_dark_label_at_a_cartons_end_does_not_make_it_another_size():
    """A dark label that returns no depth runs up to an end's rounded edge and opens the top's
    region there: the end's outline lay around the label, the fit inset the ends 22 mm and
    the sides 8, and the carton was dropped as another size's (stereo carton scene 27058,
    0.9 m under the camera). On the outline where it faces depth, it is the carton's own."""
    scene, res = _located(27058, "cartons", "stereo")
    bag = scene.bags[2]
    assert bag.template == "box:0.30x0.20x0.15"
    T = scene.T_base_world @ bag.T_world_bag
    near = [f for f in res.bags if np.linalg.norm(f.T_frame_bag[:3, 3] - T[:3, 3]) < 0.05]
    assert len(near) == 1
    assert np.linalg.norm(near[0].T_frame_bag[:3, 3] - T[:3, 3]) < 0.005


@pytest.mark.slow
def test_a_taller_size_fitted_to_a_lower_cartons_top_is_rejected_as_sunk():
    """Of two sizes with one footprint (0.40 x 0.30, 0.20 and 0.25 m tall), the taller was
    fitted to a 0.20 m carton's top, its bottom 47 mm under the deck it stands on: a pose no
    carton can have, reported until the check (stereo mixed scene 27041, from 2.6 m)."""
    scene, res = _located(27041, "mixed", "stereo")
    assert "sunk" in [r.check for r in res.rejected]
    deck = [scene.T_base_world @ b.T_world_bag for b in scene.bags if b.kind == "carton"]
    low = min(T[2, 3] for T in deck)  # the cartons' bottoms: the deck
    for f in res.bags:
        if f.template.startswith("box:"):
            assert f.T_frame_bag[2, 3] > low - 0.02


def test_a_sack_passing_through_a_located_carton_is_rejected():
    from bagreg.app.mixed import _through_cartons
    from bagreg.app.results import LocatedBag
    from bagreg.app.templates import parse_templates

    sack, box = parse_templates("feed_10kg,box:0.30x0.20x0.15")
    names = {sack.name: sack, box.name: box}

    def bag(template, x, z, id_=0):
        T = np.eye(4)
        T[:3, 3] = (x, 0.0, z)
        return LocatedBag(id_, T, T[:3, 3], np.array([0, 0, -1.0]), 1.0, 0.001, 500, template)

    carton = bag(box.name, 0.0, 0.30)
    # beside the carton, touching it: kept; its end 5 cm into the carton: rejected
    beside = bag(sack.name, (box.length + sack.length) / 2 + 0.002, 0.30, 1)
    into = bag(sack.name, (box.length + sack.length) / 2 - 0.05, 0.40, 2)
    kept, through = _through_cartons([beside, into], sack, [carton], names)
    assert [b.id for b in kept] == [1]
    assert [(r.instance, r.check) for r in through] == [(2, "overlap")]
    assert "pass through the box:0.3x0.2x0.15 carton located at (0.000, 0.000, 0.300)" in (
        through[0].reason
    )
    assert _through_cartons([into], sack, [], names) == ([into], [])  # no carton located


def test_a_carton_on_a_sacks_spot_on_the_same_layer_is_one_package():
    from bagreg.app.mixed import _one_spot
    from bagreg.app.results import LocatedBag
    from bagreg.app.templates import parse_templates

    sack, box = parse_templates("rice_50kg,box:0.30x0.20x0.15")
    names = {sack.name: sack, box.name: box}

    def bag(template, x, y, z, conf, id_):
        T = np.eye(4)
        T[:3, 3] = (x, y, z)
        return LocatedBag(id_, T, T[:3, 3], np.array([0, 0, -1.0]), conf, 0.001, 500, template)

    rice = bag(sack.name, 0.0, 0.0, 0.30, 0.98, 0)
    inside = bag(box.name, 0.1, 0.1, 0.30, 0.86, 1)  # on the deck, inside the sack's outline
    on_top = bag(box.name, 0.0, 0.0, 0.30 + sack.height, 0.95, 2)  # stacked on the sack
    beside = bag(box.name, (sack.length + box.length) / 2 - 0.04, 0.0, 0.30, 0.9, 3)  # touching
    kept, out = _one_spot([rice, inside, on_top, beside], names)
    assert [b.id for b in kept] == [0, 2, 3]
    assert [(r.instance, r.check) for r in out] == [(1, "overlap")]
    assert f"on the spot of the {sack.name} located at (0.000, 0.000, 0.300)" in out[0].reason
    # the better-supported of the two is kept: here the carton
    kept, out = _one_spot([rice._replace(confidence=0.5), inside], names)
    assert [b.id for b in kept] == [1] and [r.instance for r in out] == [0]


@pytest.mark.slow
def test_no_carton_of_the_floor_stands_on_a_sack_inside_the_deck():
    """Held-out stereo mixed scene 49048 (traced after its run): a sugar sack on the deck and
    two cartons 28-40% in view. The floor, 12 cm under the deck, scored the sack's flat top,
    0.23 m over it, as 0.20 m carton tops; its search held two "cartons" there (confidence
    0.86 and 0.89), the deck's none, so the floor was the support, both were reported, and
    the sack, fitted on the floor, was rejected as sunk. They have the deck beside two of
    their sides: the deck is the support, and the sack is found."""
    scene, res = _located(49048, "mixed", "stereo")
    _one_within(scene, res, scene.bags[0], 0.4, 0.005)
    assert len(res.bags) == 1


@pytest.mark.slow
def test_a_carton_carved_from_a_sacks_crown_beside_the_sack_is_not_reported():
    """Held-out stereo mixed scene 50027 (traced after its run): a rice sack's flat crown,
    0.15 m over the deck, held a 0.30 x 0.20 x 0.15 "carton" (confidence 0.86) reported
    inside the sack's footprint beside the sack itself (0.98), 0.6 m from any such carton.
    Both stand on the deck on one spot: the sack is kept, and the three real cartons."""
    scene, res = _located(50027, "mixed", "stereo")
    for i in (0, 2, 3, 4):  # 78-96% in view
        _one_within(scene, res, scene.bags[i], 0.15, 0.005)
    assert len(res.bags) == 4
    assert "overlap" in [r.check for r in res.rejected]


def test_locate_rejects_a_sack_fitted_through_a_carton_it_located(monkeypatch):
    """The sack of the parametric-model test above, and a carton "located" across its end
    (the carton search replaced by one that returns it): the sack's fit passes through the
    carton and is reported as rejected (``overlap``), the carton as located."""
    from bagreg.app import mixed
    from bagreg.app.boxes import CartonsResult
    from bagreg.app.results import LocatedBag
    from bagreg.app.support import SupportPlane
    from bagreg.data.bags import SackShape, sample_sack_top
    from bagreg.geometry import make_transform

    shape = SackShape(0.7, 0.45, 0.13, 4.0)
    top = sample_sack_top(shape, 6000, np.random.default_rng(1))
    T_camera_bag = make_transform(np.diag([1.0, -1.0, -1.0]), np.array([0.05, -0.02, 1.8]))
    grid = np.linspace(-1, 1, 120)
    plane = np.stack(np.meshgrid(grid, grid), -1).reshape(-1, 2)
    plane = np.concatenate([plane, np.zeros((len(plane), 1))], axis=1)
    plane = plane[(np.abs(plane[:, 0]) > 0.4) | (np.abs(plane[:, 1]) > 0.28)]
    pts = np.concatenate([top, plane]) @ T_camera_bag[:3, :3].T + T_camera_bag[:3, 3]
    T_carton = T_camera_bag.copy()
    T_carton[:3, 3] = T_camera_bag[:3, :3] @ [0.3, 0.0, 0.0] + T_camera_bag[:3, 3]
    carton = LocatedBag(0, T_carton, T_carton[:3, 3], -T_carton[:3, 2], 1.0, 0.001, 900, "")
    support = SupportPlane(np.array([0.0, 0.0, -1.0]), 1.8, 0.5, [])

    def one_carton(pts, cand, boxes, T_fc, cfg):
        found = carton._replace(template=boxes[0].name)
        return CartonsResult([found], [], np.zeros(len(cand), dtype=bool), support, {})

    monkeypatch.setattr(mixed, "_cartons", one_carton)
    res = locate(pts, "sack:0.7x0.45x0.13,box:0.3x0.2x0.15")
    assert [b.template for b in res.bags] == ["box:0.3x0.2x0.15"]
    through = [r for r in res.rejected if r.check == "overlap"]
    assert len(through) == 1 and "pass through the box:0.3x0.2x0.15 carton" in through[0].reason
    assert np.linalg.norm(through[0].T_frame_bag[:3, 3] - T_camera_bag[:3, 3]) < 0.01


@pytest.mark.slow
def test_a_deck_out_of_sight_is_searched_though_the_floor_scores():
    """The deck of a pallet 3.1 m under the camera showed no plane of its own between the
    cartons, and the floor scored a little (the sacks' crowns beside the cartons stood at
    about a carton's height over it): searched on the floor alone, all nine cartons and both
    sacks were missed (structured-light mixed scene 29023). The deck inferred under the
    cartons' tops is searched too, and holds them; since session 35 so is the deck's
    lesser peak of the height bins, which holds them as well and is chosen: the support
    is the deck under the packages (their frames within 2 cm of it: the cartons lean)."""
    scene, res = _located(29023, "mixed")
    assert len(scene.bags) == 11
    T_camera_world = np.linalg.inv(scene.T_base_camera) @ scene.T_base_world
    sp = res.settings["support_plane"]
    for b in scene.bags:
        T = scene.T_base_world @ b.T_world_bag
        assert any(np.linalg.norm(f.T_frame_bag[:3, 3] - T[:3, 3]) < 0.01 for f in res.bags)
        bottom = (T_camera_world @ b.T_world_bag)[:3, 3]
        assert abs(np.dot(sp["normal_camera"], bottom) + sp["offset_camera"]) < 0.02


def test_a_corner_of_a_block_is_kept_by_its_two_outer_sides():
    from bagreg.app.instances_search import CORNER_COVER, corner_holds

    seen, none = (CORNER_COVER + 0.05, 0.0), (0.0, 0.0)
    assert corner_holds([seen, none, none, seen])  # an end and a side: a corner
    assert not corner_holds([seen, seen, none, none])  # both ends: where along them?
    assert not corner_holds([none, none, seen, seen])
    assert not corner_holds([seen, None, (CORNER_COVER - 0.05, 0.0), none])


@pytest.mark.slow
def test_touching_cartons_of_a_block_lost_in_noise_are_found_by_their_corners():
    """A 2 x 2 block of cartons 2.8 m under a stereo camera (16 mm noise over their gaps):
    each shows its outline on its two outer sides only, and all four were missed, with two
    sacks fitted across them (stereo mixed scene 31058). Each is its block's corner."""
    scene, res = _located(31058, "mixed", "stereo")
    assert len(scene.bags) == len(res.bags) == 7
    for b in scene.bags:
        T = scene.T_base_world @ b.T_world_bag
        assert any(np.linalg.norm(f.T_frame_bag[:3, 3] - T[:3, 3]) < 0.015 for f in res.bags)


@pytest.mark.slow
def test_a_lower_carton_between_taller_ones_is_found_beside_them():
    """Cartons 0.15 m high in rows with 0.20 m ones, 2.8 m under a stereo camera (10 mm
    noise over their gaps): a low one between two tall ones shows its outline on its ends
    only and is found by the starts placed beside its found neighbours, which must stand on
    its floor, not at its top's height (stereo carton scene 32036: two of them missed)."""
    scene, res = _located(32036, "cartons", "stereo")
    for i in (6, 8):
        _one_within(scene, res, scene.bags[i], 0.1, 0.015)


@pytest.mark.slow
def test_a_carton_outlined_all_round_is_not_taken_by_a_larger_cut_footprint():
    """A 0.30 x 0.25 carton beside the frame's border, its outline in view all round, and a
    0.40 x 0.30 footprint over it running past one of its sides out of view: the larger one
    scored better on its part in view, won, and was rejected by the free-space check, so
    nothing was reported (structured-light carton scene 32015)."""
    scene, res = _located(32015, "cartons", "structured_light")
    _one_within(scene, res, scene.bags[1], 0.1, 0.01)


@pytest.mark.slow
def test_a_carton_outlined_all_round_keeps_its_size_against_one_whose_end_is_out_of_view():
    """A 0.30 x 0.25 carton by the frame's border: a 0.35 x 0.25 footprint over it, its far
    end's strip out of view, scored better on its three sides in view (0.52 against 0.36 on
    four) and was reported, 23 mm off; the true size's outline runs along all four sides,
    the larger one's along half its far end, 24 mm in (structured-light carton scene 22002)."""
    scene, res = _located(22002, "cartons", "structured_light")
    _one_within(scene, res, scene.bags[7], 0.1, 0.005)


def test_a_cut_cartons_inset_bound_holds_only_beside_a_smaller_size_of_its_height():
    from bagreg.app.footprints import Footprint
    from bagreg.app.instances_search import CUT_MAX_INSET, OUTLINE_MAX_INSET, cut_inset_bound

    big, small = Footprint(0.30, 0.20, 0.15), Footprint(0.25, 0.18, 0.15)
    assert cut_inset_bound(big, [big, small]) == CUT_MAX_INSET
    assert cut_inset_bound(Footprint(0.20, 0.30, 0.15), [small]) == CUT_MAX_INSET  # turned
    assert cut_inset_bound(small, [big, small]) == OUTLINE_MAX_INSET  # none smaller
    assert cut_inset_bound(big, [big, Footprint(0.25, 0.18, 0.25)]) == OUTLINE_MAX_INSET
    assert cut_inset_bound(big, [big, Footprint(0.25, 0.22, 0.15)]) == OUTLINE_MAX_INSET
    assert cut_inset_bound(big, [big]) == OUTLINE_MAX_INSET
    # a smaller size flush with it, or 5 cm shorter, either way round: its outline is told
    # apart by ``holds_beyond`` or lies past OUTLINE_MAX_INSET, and the bound only loses fits
    mid = Footprint(0.30, 0.25, 0.20)
    assert cut_inset_bound(Footprint(0.40, 0.30, 0.20), [mid]) == OUTLINE_MAX_INSET
    assert cut_inset_bound(Footprint(0.35, 0.25, 0.20), [mid]) == OUTLINE_MAX_INSET
    assert cut_inset_bound(Footprint(0.30, 0.40, 0.20), [mid]) == OUTLINE_MAX_INSET  # turned
    assert cut_inset_bound(Footprint(0.40, 0.27, 0.20), [mid]) == CUT_MAX_INSET  # 2 cm
    assert cut_inset_bound(Footprint(0.34, 0.25, 0.20), [mid]) == CUT_MAX_INSET  # 4 cm


@pytest.mark.slow
def test_a_cut_carton_near_a_stereo_camera_is_fitted_on_its_outline_well_inside():
    """A 0.35 x 0.25 carton 71% in view, 1.07 m from a stereo camera, its outline 14 mm in
    (fattened, rounded edges): dropped by the cut carton's 12 mm bound, which tells a
    smaller size's carton from a larger footprint, though no smaller size was searched; a
    0.40 x 0.30 footprint turned a quarter was reported 79 mm off in its place (stereo
    carton scene 40020). Found within a centimetre from session 31 to 34; since session 35
    not reported: a dark label runs along its end in view, so that end's outline is the
    label's hole (the top lies across it), and a cut carton needs every side in view to
    face depth. Nothing is reported in its place."""
    scene, res = _located(40020, "cartons", "stereo")
    T = scene.T_base_world @ scene.bags[4].T_world_bag
    near = [b for b in res.bags if np.linalg.norm(b.T_frame_bag[:2, 3] - T[:2, 3]) < 0.15]
    assert all(np.linalg.norm(b.T_frame_bag[:3, 3] - T[:3, 3]) < 0.01 for b in near)
    for i in (0, 1, 5, 6):  # the cartons in full view are found
        _one_within(scene, res, scene.bags[i], 0.1, 0.01)


@pytest.mark.slow
@pytest.mark.parametrize(
    "seed, truth",
    [
        (40051, 2),  # a 0.35 x 0.25 carton 69% in view, seen on an end and a side
        (39021, 3),  # a whole 0.25 x 0.18 carton, its end by the frame's border
    ],
)
def test_a_larger_size_over_a_carton_must_show_its_top_beyond_the_smaller(seed, truth):
    """Two sizes of one height over one carton: the larger footprint, holding the smaller
    true one, scored better and was reported 15-32 mm off (structured-light carton scenes
    40051: 0.40 x 0.30 over a 0.35 x 0.25; 39021: 0.30 x 0.20 over a 0.25 x 0.18), its part
    beyond the smaller out of view or without depth (the shadow and the hidden deck beyond
    a carton's end by the border). The larger keeps a carton only where it shows its top
    beyond the smaller; where that lies out of view, neither is reported."""
    from bagreg.app.templates import parse_templates

    scene, res = _located(seed, "cartons", "structured_light")
    bag = scene.bags[truth]
    T = scene.T_base_world @ bag.T_world_bag
    near = [b for b in res.bags if np.linalg.norm(b.T_frame_bag[:2, 3] - T[:2, 3]) < 0.1]
    name = parse_templates(bag.template)[0].name
    assert all(b.template == name for b in near)
    assert all(np.linalg.norm(b.T_frame_bag[:3, 3] - T[:3, 3]) < 0.005 for b in near)
    # the scene's other cartons in view are found as before
    others = [
        b for b in scene.bags if b.id != truth and b.visible_points > 0.7 * b.footprint_pixels
    ]
    for b in others:
        _one_within(scene, res, b, 0.1, 0.01)


@pytest.mark.slow
@pytest.mark.parametrize(
    "seed, truths",
    [
        (45019, (7,)),  # a 0.30 x 0.25 carton, 2.55 m away, reported as the 0.35 x 0.25 one
        (45028, (7, 8)),  # two 0.25 x 0.18, 2.8 m away, in a row, reported as 0.30 x 0.20
    ],
)
def test_a_whole_cartons_smaller_size_is_placed_on_it(seed, truths):
    """Held-out stereo carton scenes 45019 and 45028 (traced after their run): a far stereo
    camera fattens a carton's edges by 1-2 cm, and a larger size of its height was kept on
    it (scores 0.21-0.32), confidently wrong; the smaller size's own coarse candidates
    started centimetres off and refined onto a neighbour, or failed. The smaller size is
    also placed on the carton itself (``place_within``) and competes as a rival; the true
    larger cartons beside them keep their size."""
    from bagreg.app.templates import parse_templates

    scene, res = _located(seed, "cartons", "stereo")
    for i in truths:
        _one_within(scene, res, scene.bags[i], 0.1, 0.02)
    for b in scene.bags:  # every carton with the template it is
        T = scene.T_base_world @ b.T_world_bag
        near = [f for f in res.bags if np.linalg.norm(f.T_frame_bag[:2, 3] - T[:2, 3]) < 0.05]
        assert [f.template for f in near] == [parse_templates(b.template)[0].name]


@pytest.mark.slow
def test_a_row_of_two_sizes_joined_end_to_end_is_tiled_the_way_round_that_fits():
    """Held-out structured-light carton scene 52031 (traced after its run): 3.1 m up, a
    0.30 x 0.20 and a 0.25 x 0.18 carton touch end to end, their gap a dip the 8.4 mm cells
    do not show. The 0.30 x 0.20 footprint took the smaller carton first (score 0.42), the
    smaller size then what was left of the larger: both reported 14-17 mm off, each as the
    other's size. The row tiled the other way round (each size placed from the other's
    outer end, ``swap_pairs``) scores more in all, and is kept."""
    from bagreg.app import instances_search

    assert instances_search.SWAP_PAIRS
    scene, res = _located(52031, "cartons", "structured_light")
    for i in (6, 7):
        _one_within(scene, res, scene.bags[i], 0.1, 0.005)
    for b in scene.bags:  # every carton with the template it is
        _one_within(scene, res, b, 0.05, 0.01)


@pytest.mark.slow
def test_a_larger_size_whose_extra_in_view_is_all_its_rim_is_not_judged_by_it():
    """Held-out structured-light carton scene 45010 (traced after its run): a 0.35 x 0.25
    carton cut by the frame's border 0.98 m from the camera, 31 of its 35 cm in view. The
    0.35 x 0.25 footprint fitted it 3 mm off (score 0.63); a 0.30 x 0.25 one over its part
    in view (0.34) took it, since the larger's cells in view beyond the smaller (grown by 1
    cm) were a 6 mm strip of its own rounded rim, none of it top, and the carton was
    reported 9 mm off with the wrong size. Where nothing of that lies off the larger's rim
    (``BEYOND_RIM``) it tells nothing, and neither size is reported."""
    from bagreg.app.templates import parse_templates

    scene, res = _located(45010, "cartons", "structured_light")
    bag = scene.bags[0]
    T = scene.T_base_world @ bag.T_world_bag
    near = [b for b in res.bags if np.linalg.norm(b.T_frame_bag[:2, 3] - T[:2, 3]) < 0.1]
    assert all(b.template == parse_templates(bag.template)[0].name for b in near)
    for i in (1, 2):  # the whole cartons beside it keep their size
        _one_within(scene, res, scene.bags[i], 0.05, 0.005)


@pytest.mark.slow
def test_a_found_cartons_pose_is_its_outline_where_it_faces_depth():
    """Used stereo carton scene 45005: a 0.30 x 0.25 carton 1.54 m from the camera between
    two of its height, a dark label over one end. The label's hole opens onto the gap at
    that end, and its edges, 2-3 cm in along part of the end, pulled the end's outline in;
    the insets stayed within ``OUTLINE_SIZE_TOL`` of each other and the carton was
    reported 8.8 mm off along its length. Each found carton's pose is fitted once more on
    its outline where it faces depth (``search``'s ``refit``)."""
    scene, res = _located(45005, "cartons", "stereo")
    _one_within(scene, res, scene.bags[5], 0.05, 0.005)


@pytest.mark.slow
def test_the_deck_under_the_tops_is_searched_at_each_templates_height():
    """A stereo camera 2.7 m over a mixed pallet whose deck its cartons hide: the floor scores
    for the sack's crown, and the deck is inferred under the 0.15 m cartons' tops; the plane
    0.20 m under them (the other template's height) scored as well, was the only one
    searched, and six of seven cartons were missed (used stereo mixed scene 22039)."""
    scene, res = _located(22039, "mixed", "stereo")
    for bag in scene.bags:
        if bag.kind == "carton":
            _one_within(scene, res, bag, 0.1, 0.015)


@pytest.mark.slow
def test_a_smaller_size_over_a_carton_with_an_open_end_gives_way_to_the_larger():
    """A 0.25 x 0.18 footprint was kept over a 0.30 x 0.20 carton whose end toward its
    neighbour shows no outline (one inset for all: the smaller fits), and no larger template
    was tried across that end: the larger is 1 cm wider each side, and only templates within
    5 mm were (stereo carton scene 34023, 1.15 m from the camera)."""
    scene, res = _located(34023, "cartons", "stereo")
    _one_within(scene, res, scene.bags[1], 0.1, 0.01)


@pytest.mark.slow
def test_a_larger_size_kept_over_a_carton_yields_to_the_rival_centred_on_it():
    """A 0.30 x 0.20 footprint was kept over a 0.25 x 0.18 carton, reaching 2 cm into the gap
    toward the next, which was then missed: the one rival tried was the best 0.25 x 0.18
    candidate overlapping it, centred on the carton beside it. Now the best centred on it is
    tried, and takes it (stereo mixed scene 34002, 2.2 m from the camera)."""
    scene, res = _located(34002, "mixed", "stereo")
    for bag in scene.bags[6:8]:
        _one_within(scene, res, bag, 0.1, 0.01)


@pytest.mark.slow
def test_a_cut_carton_left_ambiguous_stays_so_in_a_later_pass(monkeypatch):
    """A 0.30 x 0.25 carton 60% in view fits the 0.35 x 0.25 size as well (scores 0.87 and
    0.88) and is not reported. The second pass came back to it from a candidate started beside
    a neighbour found, where only the 0.35 size could be placed, and reported that 23 mm off
    (held-out stereo carton scene 56042, bag 1). The tied fits now stay its rivals. (Since
    the holes open to the border are filled, the second pass no longer comes back to it
    that way; with them left empty, as when it was traced, it does.)"""
    from bagreg.app import instances_search

    def near_bag_1():
        scene, res = _located(56042, "cartons", "stereo")
        T = scene.T_base_world @ scene.bags[1].T_world_bag
        near = [f for f in res.bags if np.linalg.norm(f.T_frame_bag[:2, 3] - T[:2, 3]) < 0.1]
        return [f.template for f in near]

    assert near_bag_1() == []
    monkeypatch.setattr(instances_search, "FILL_CUT_HOLES", False)
    assert near_bag_1() == []
    monkeypatch.setattr(instances_search, "TIES_STAY", False)
    assert near_bag_1() == ["box:0.35x0.25x0.2"]


@pytest.mark.slow
def test_a_carton_kept_a_quarter_turn_off_yields_to_its_template_turned():
    """A whole 0.30 x 0.25 carton 2.6 m from a stereo camera was kept a quarter turn off
    (own-top score 0.26, its outline not along all four sides): its own template turned a
    quarter, outlined all round, now takes it (stereo mixed scene 36040, bag 6: was 27.6 mm
    and 89 deg off)."""
    scene, res = _located(36040, "mixed", "stereo")
    bag = scene.bags[6]
    _one_within(scene, res, bag, 0.1, 0.01)
    T = scene.T_base_world @ bag.T_world_bag
    (f,) = [f for f in res.bags if np.linalg.norm(f.T_frame_bag[:2, 3] - T[:2, 3]) < 0.1]
    cos = abs(float(f.T_frame_bag[:3, 0] @ T[:3, 0]))  # x axes along each other, either way
    assert cos > np.cos(np.radians(5.0))


def test_a_cartons_cli_call_does_not_import_torch(tmp_path):
    """``bagreg locate`` of cartons needs no network: its call (a depth PNG, the hand-eye, the
    pallet's ROI) does not import torch, whose import alone (~1.3 s here) took longer than
    the search. The cartons it reports are the in-process call's."""
    from bagreg.app.support import parse_roi
    from bagreg.io.depth import read_depth_image, write_depth_png

    scene = render(14)
    write_depth_png(tmp_path / "f.png", scene.depth)
    k = scene.intrinsics
    intr = {f: getattr(k, f) for f in ("width", "height", "fx", "fy", "cx", "cy", "depth_scale")}
    (tmp_path / "k.json").write_text(json.dumps(intr))
    (tmp_path / "he.json").write_text(json.dumps({"T_base_camera": scene.T_base_camera.tolist()}))
    roi, specs = "-0.02,1.75,-0.02,1.45", "box:0.4x0.3x0.2,box:0.6x0.4x0.25"
    args = [str(tmp_path / "f.png"), "--template", specs, "--intrinsics", str(tmp_path / "k.json")]
    args += ["--hand-eye", str(tmp_path / "he.json"), "--roi", roi, "--json"]
    code = f"""
import runpy, sys
sys.argv = ["bagreg", "locate", *{args!r}]
try:
    runpy.run_module("bagreg.cli", run_name="__main__")
except SystemExit as e:
    assert not e.code, e.code
print("torch imported" if "torch" in sys.modules else "no torch", file=sys.stderr)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip().splitlines()[-1] == "no torch"
    got = json.loads(r.stdout)["bags"]
    pts = read_depth_image(tmp_path / "f.png", k).points
    ref = locate(
        pts, specs, scene.T_base_camera, LocateConfig(roi=tuple(parse_roi(roi).as_list()[:4]))
    )
    assert len(got) == len(ref.bags) >= 10
    key = sorted(tuple(np.round(b.T_frame_bag[:2, 3], 4)) for b in ref.bags)
    assert sorted(tuple(np.round(b["position"][:2], 4)) for b in got) == key


@pytest.mark.slow
def test_a_far_stereo_cartons_tilt_is_fitted_on_most_of_its_top():
    """Used stereo carton scene 43013: 13 cartons (0.30 x 0.20 x 0.15, one 0.35 x 0.25)
    2.6-2.7 m from the camera, each tilted up to 4 deg each way. The camera's noise there
    is ~8 mm a pixel, correlated over 1.5 pixels: fitted on the points 3 cm in from its
    sides within +-8 mm of the top's plane (60% of them), three tops came out 2.1-2.7 deg
    off (rms 1.45); 1.5 cm in, within twice the top's own noise (``boxes.PLANE_MARGIN``,
    ``PLANE_BAND_NOISE``), none is 2 deg off."""
    scene, res = _located(43013, "cartons", "stereo")
    truths = [scene.T_base_world @ b.T_world_bag for b in scene.bags]
    tilts = []
    for b in res.bags:
        T = min(truths, key=lambda t: np.linalg.norm(t[:3, 3] - b.T_frame_bag[:3, 3]))
        tilts.append(np.degrees(np.arccos(min(1.0, abs(T[:3, 2] @ b.T_frame_bag[:3, 2])))))
    assert len(tilts) == 13
    assert max(tilts) < 2.0 and np.sqrt(np.mean(np.square(tilts))) < 1.2


@pytest.mark.slow
def test_a_deck_seen_only_between_the_cartons_is_searched():
    """Held-out stereo mixed scene 46057 (traced after its run): six 0.35 x 0.25 cartons,
    a 0.40 x 0.30 one and two feed sacks 2.5 m from the camera, the deck showing only
    between them: no plane of the height histogram, a lesser peak of its 1 cm bins. The
    sacks' crowns 7 cm over it were the nearest plane that scored and were searched, with
    the floor and a plane inferred under the tops: one sack was reported as a carton, the
    seven cartons and the other sack were lost. The deck is searched too, and holds them."""
    scene, res = _located(46057, "mixed", "stereo")
    for bag in scene.bags:
        _one_within(scene, res, bag, 0.15, 0.02)
    assert len(res.bags) == len(scene.bags)


@pytest.mark.slow
def test_the_deck_out_of_sight_under_the_tall_cartons_is_searched():
    """Held-out stereo carton scene 47021 (traced after its run): four 0.50 x 0.30 x 0.30
    cartons and a 0.60 x 0.40 x 0.25 one 1.35 m from the camera, the deck out of sight. The
    floor scored as a support, and the deck, inferred 0.30 m under the tops, lies 10 cm over
    it: nearer than half a carton's height, it was taken for the floor itself and not
    searched. The plane 0.25 m under the tops was, and two of the four tall cartons were
    missed. The deck is searched too, and holds all five."""
    from bagreg.app.support import choose_support

    scene, res = _located(47021, "cartons", "stereo")
    for i in (0, 2, 3, 4):  # 92-96% in view (1 is 40%)
        _one_within(scene, res, scene.bags[i], 0.15, 0.01)
    # the plane chosen is the floor: the cartons' bottoms (on the deck) stand 0.12 m over it
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    sp = choose_support(pts[np.isfinite(pts).all(axis=1)], [0.30, 0.25], flat_tops=True)
    T = np.linalg.inv(scene.T_base_camera) @ scene.T_base_world @ scene.bags[3].T_world_bag
    assert 0.08 < sp.normal @ T[:3, 3] + sp.offset < 0.16


@pytest.mark.slow
def test_a_peak_of_heights_beside_the_floor_is_no_deck():
    """Held-out structured-light mixed scene 48052 (traced after its run): a camera 1.3 m
    over a sugar sack and three 0.35 x 0.25 x 0.20 cartons cut by the frame's border. A
    lesser peak of the heights 1.8 cm over the floor, the sack's crown a carton's height
    over it, scored best and was searched as a deck: its search held two "cartons" on the
    crown, more than the deck's one, and both were reported (confidence 0.93 and 0.89), the
    sack and the real carton lost. A peak that near a plane in view is that plane: the sack
    and the carton 77% in view are found, nothing else."""
    scene, res = _located(48052, "mixed", "structured_light")
    for i in (0, 3):
        _one_within(scene, res, scene.bags[i], 0.15, 0.01)
    assert len(res.bags) == 2


@pytest.mark.slow
def test_a_cut_carton_is_not_taken_for_a_smaller_size_flush_with_its_part_in_view():
    """Held-out structured-light mixed scene 49002 (traced after its run): a 0.40 x 0.30 x
    0.20 carton 67% in view, 0.9 m from the camera, beside two 0.30 x 0.25 x 0.20 ones. Its
    outline lies 12.01 mm in and the cut carton's 12 mm bound (there to tell a size 2 cm
    narrower) dropped every fit of it; the smaller size, turned a quarter, flush with its end
    and both sides in view, was reported 75 mm off. The smaller size's sides are 5 cm
    shorter or flush, which the bound cannot tell: the carton is found with its size."""
    scene, res = _located(49002, "mixed", "structured_light")
    for i in (0, 1, 2):
        _one_within(scene, res, scene.bags[i], 0.15, 0.005)
    assert len(res.bags) == 3


@pytest.mark.slow
def test_a_cut_cartons_sides_are_edges_facing_depth(monkeypatch):
    """Held-out stereo carton scene 46040 (traced after its run): a 0.30 x 0.25 carton cut
    by the frame's border 1.34 m from the camera, 59% of it in view, a dark label on its
    top. A quarter turn off, the footprint's third side ran along the label's hole (an
    outline facing no depth: across the hole the first depth is the top itself) and the
    carton was reported 40 mm off, confidently wrong. Each of a cut carton's sides in view
    must face depth: with the hole left empty it is not reported, and the cartons beside it
    are. (The hole runs to the border: filled as such, ``FILL_CUT_HOLES``, the carton is
    found where it is.)"""
    from bagreg.app import instances_search

    scene, res = _located(46040, "cartons", "stereo")
    _one_within(scene, res, scene.bags[10], 0.1, 0.005)
    monkeypatch.setattr(instances_search, "FILL_CUT_HOLES", False)
    scene, res = _located(46040, "cartons", "stereo")
    T = scene.T_base_world @ scene.bags[10].T_world_bag
    assert all(np.linalg.norm(b.T_frame_bag[:2, 3] - T[:2, 3]) > 0.15 for b in res.bags)
    for i in (6, 9):
        _one_within(scene, res, scene.bags[i], 0.1, 0.01)


@pytest.mark.slow
def test_a_labels_hole_near_a_side_is_no_edge_facing_depth():
    """Held-out stereo mixed scene 46054 (traced after its run): a 0.30 x 0.20 carton in
    full view 1.26 m from the camera, a dark label's hole reaching within 2.5 cm of one
    side. The hole's part deeper inside is taken as top, and its edge there faced the stray
    depths the camera returned in the hole: the side's outline, even where it faces depth,
    ran along the hole 2.4 cm in, and the carton was lost as another size's. An outline
    faces depth only from the top seen: the carton is found, within a centimetre."""
    scene, res = _located(46054, "mixed", "stereo")
    _one_within(scene, res, scene.bags[2], 0.1, 0.01)


@pytest.mark.slow
def test_a_cut_cartons_side_past_an_occlusion_shadow_faces_depth():
    """Held-out stereo carton scene 46019 (traced after its run): a 0.40 x 0.30 carton cut
    by the frame's border 1.37 m from the camera. One of its three sides in view faces the
    camera's occlusion shadow, a strip without depth a cell or two wide, before the lower
    surface beyond: judged on the cell next to the edge that side faced no depth and the
    carton was lost. Depth further on (``CUT_FACING_REACH``), off the top, counts."""
    scene, res = _located(46019, "cartons", "stereo")
    _one_within(scene, res, scene.bags[0], 0.1, 0.01)


@pytest.mark.slow
def test_the_trace_script_shows_the_search_near_a_package(capsys, monkeypatch):
    """``scripts/trace_search.py`` on stereo carton scene 52031 (traced in session 38): the
    0.30 x 0.20 carton asked for, the starts examined near it with what became of them, the
    decision there, and what ``locate`` reported against the truths."""
    import runpy
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "scripts" / "trace_search.py"
    monkeypatch.setattr(sys, "argv", [str(script), "cartons", "stereo", "52031", "--ids", "1"])
    runpy.run_path(str(script), run_name="__main__")
    out = capsys.readouterr().out
    assert "== 1 box:0.30x0.20x0.15" in out
    near = out.split("== 1 box:0.30x0.20x0.15")[1].split("reported:")[0]
    assert near.count(" start t") >= 5 and "   found    t" in near
    assert out.split("reported:")[1].count(" mm") >= 12
