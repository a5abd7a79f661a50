"""The footprint search on synthetic pallets (``bagreg.data.carton_pallet``).

The score thresholds (``footprints.COARSE_MIN_SCORE``, ``MIN_SCORE``) were frozen on seeds
0-2; seeds 3-12 were looked at while choosing the gradient smoothing of the yaw refinement,
so the pallets here (3-6) are training scenes, kept as regression checks; the held-out
numbers (seeds 13-32) are in docs/cartons.md.
"""

import numpy as np
import pytest

from bagreg.app.boxes import find_cartons
from bagreg.app.footprints import (
    YAW_STEP,
    Candidate,
    Footprint,
    HeightMap,
    coarse_candidates,
    dip_mask,
    height_map,
    top_mask,
)
from bagreg.app.instances_search import overlapping
from bagreg.app.support import Roi, choose_support, roi_mask
from bagreg.app.templates import parse_templates
from bagreg.data.carton_pallet import DECK_HEIGHT, DECK_SIZE, LARGE, SMALL, Carton, render
from bagreg.io import depth_to_points

SPECS = "box:{}x{}x{},box:{}x{}x{}".format(*SMALL, *LARGE)
PALLET = Roi(-0.02, DECK_SIZE[0] + 0.03, -0.02, DECK_SIZE[1] + 0.05)


def _points(scene, roi=PALLET):
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    return pts[roi_mask(pts, roi, scene.T_base_camera)]


def _base_poses(scene, found):
    out = []
    for f in found:
        T = scene.T_base_camera @ f.T_camera_bag
        out.append((f.spec, T[:3, 3], np.arctan2(T[1, 0], T[0, 0]), T))
    return out


@pytest.mark.parametrize(
    ("yaw_deg", "size"),
    [(10.0, (0.6, 0.4)), (100.0, (0.6, 0.4)), (147.0, (0.6, 0.4)), (63.0, (0.4, 0.4))],
)
def test_isolated_rectangle_found_at_its_yaw(yaw_deg, size):
    """Past a quarter turn the maps are not turned: the footprint is scored across them."""
    cell = 0.005
    ys, xs = np.mgrid[0:200, 0:240]
    x, y = (xs + 0.5) * cell, (ys + 0.5) * cell
    a = np.radians(yaw_deg)
    u = (x - 0.6) * np.cos(a) + (y - 0.5) * np.sin(a)
    v = -(x - 0.6) * np.sin(a) + (y - 0.5) * np.cos(a)
    h = np.where((np.abs(u) < size[0] / 2) & (np.abs(v) < size[1] / 2), 0.25, 0.0)
    hm = HeightMap(h, np.zeros(2), cell)
    fp = Footprint(*size, 0.25, 90.0 if size[0] == size[1] else 180.0)
    [co] = coarse_candidates([top_mask(hm, 0.25, 0.02, dip_mask(hm))], np.isfinite(h), hm, [fp])
    assert (co.yaw >= 0).all() and (co.yaw < np.radians(fp.turns)).all()
    best = int(np.argmax(co.score))
    off = (np.degrees(co.yaw[best]) - yaw_deg + fp.turns / 2) % fp.turns - fp.turns / 2
    # the nearest yaw of the search; a square's score barely changes with yaw (the
    # refinement turns it: ``instances_search.fit_yaw``)
    assert abs(off) <= (YAW_STEP if fp.turns == 90.0 else YAW_STEP / 2)
    assert np.hypot(co.x[best] - 0.6, co.y[best] - 0.5) < 0.015


def test_dips_are_valleys_not_steps():
    h = np.full((20, 20), 0.2)
    h[:, 9:11] = 0.185  # a 10 mm wide, 15 mm deep valley
    step = np.full((20, 20), 0.2)
    step[:, 10:] = 0.25
    assert dip_mask(HeightMap(h, np.zeros(2), 0.005))[5, 9:11].all()
    assert dip_mask(HeightMap(h, np.zeros(2), 0.005)).sum() == 40
    assert not dip_mask(HeightMap(step, np.zeros(2), 0.005)).any()


def test_overlap_matches_a_raster():
    rng = np.random.default_rng(0)
    fp = Footprint(0.4, 0.3, 0.2)
    c = Candidate(0, 0.0, 0.0, 0.3, 0.2, 1, 1.0)
    x, y, yaw = rng.uniform(-0.5, 0.5, 300), rng.uniform(-0.5, 0.5, 300), rng.uniform(0, 3, 300)
    half = np.tile([0.2, 0.15], (300, 1))
    got = overlapping(c, fp, x, y, yaw, half, shrink=0.0)
    # rectangles within a millimetre of touching are left out (a raster cannot tell them)
    clear = overlapping(c, fp, x, y, yaw, half, shrink=-0.001) == overlapping(
        c, fp, x, y, yaw, half, shrink=0.001
    )
    assert clear.sum() > 250 and 50 < got.sum() < 250
    g = np.stack(np.meshgrid(np.linspace(-0.8, 0.8, 321), np.linspace(-0.8, 0.8, 321)), -1)
    g = g.reshape(-1, 2)
    mine = c.contains(g, fp)
    for k in range(300):
        other = Candidate(0, x[k], y[k], yaw[k], 0.2, 1, 1.0).contains(g[mine], fp)
        if clear[k]:
            assert got[k] == bool(other.any()), k


@pytest.fixture(scope="module", params=[3, 4])
def pallet(request):
    return render(request.param)


@pytest.mark.slow
def test_thirteen_touching_cartons_found(pallet):
    specs = parse_templates(SPECS)
    res = find_cartons(_points(pallet), specs)
    assert res.support.offset == pytest.approx(
        pallet.T_base_camera[2, 3] - DECK_HEIGHT, abs=0.01
    )  # the deck, not the floor around it
    got = _base_poses(pallet, res.cartons)
    assert len(got) == 13
    matched = set()
    for spec, t, yaw, T in got:
        k = min(range(13), key=lambda k: np.hypot(*(t[:2] - pallet.cartons[k][:2])))
        truth = pallet.cartons[k]
        matched.add(k)
        assert (specs[spec].length, specs[spec].width) == (truth.length, truth.width)
        assert np.hypot(*(t[:2] - truth[:2])) < 0.010
        assert abs(t[2] - truth.z) < 0.01  # the bottom of the carton, on the deck
        assert abs((np.degrees(yaw - truth.yaw) + 90) % 180 - 90) < 2.0
        assert T[2, 2] > np.cos(np.radians(2.0))  # its top faces up
    assert len(matched) == 13


@pytest.mark.slow
def test_without_roi_the_machine_frame_is_no_candidate():
    scene = render(5)
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    res = find_cartons(pts, parse_templates(SPECS))
    got = _base_poses(scene, res.cartons)
    assert len(got) == 13
    for _, t, _, _ in got:  # every carton on the deck; the column stands at (-0.25, -0.2)
        assert 0.0 < t[0] < DECK_SIZE[0] and 0.0 < t[1] < DECK_SIZE[1]


@pytest.mark.parametrize(
    "cartons",
    [[], [Carton(0.86, 0.7, DECK_HEIGHT, 0.0, 1.2, 0.8, 0.2)]],
    ids=["empty pallet", "one large slab"],
)
def test_no_cartons_invented(cartons):
    scene = render(6, cartons=cartons)
    assert find_cartons(_points(scene), parse_templates(SPECS)).cartons == []


def test_cartons_filling_the_view_stand_on_a_deck_inferred_under_them():
    """A camera 0.86 m over a full layer of touching cartons sees only their tops (no deck,
    no floor): their support is inferred a carton's height under the tops, the cartons are
    found at the deck's height, and the result says the support was inferred."""
    from bagreg.app.locate import locate

    L, W, H = SMALL
    cx, cy = DECK_SIZE[0] / 2, DECK_SIZE[1] / 2
    grid = [(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)]
    cartons = [
        Carton(cx + i * (L + 0.004), cy + j * (W + 0.004), DECK_HEIGHT, 0.0, L, W, H)
        for i, j in grid
    ]
    scene = render(0, cartons, machine_frame=False, tilt_deg=0.0, camera_height=1.2)
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    res = locate(
        pts[np.isfinite(pts).all(axis=1)], "box:{}x{}x{}".format(*SMALL), scene.T_base_camera
    )
    assert len(res.bags) >= 3
    for b in res.bags:
        d = min(np.hypot(b.T_frame_bag[0, 3] - c.x, b.T_frame_bag[1, 3] - c.y) for c in cartons)
        assert d < 0.005
        assert b.T_frame_bag[2, 3] == pytest.approx(DECK_HEIGHT, abs=0.005)
    assert res.settings["support_plane"]["inferred_from_tops_offset_camera"] is not None
    assert any("deck is out of sight" in w for w in res.warnings)


def test_support_prefers_the_deck_over_the_floor():
    scene = render(3)
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    sup = choose_support(pts, [SMALL[2], LARGE[2]])
    floor = scene.T_base_camera[2, 3]
    assert sup.offset == pytest.approx(floor - DECK_HEIGHT, abs=0.01)
    assert any(abs(d - floor) < 0.01 for d, _ in sup.candidates)  # the floor was considered
    up = scene.T_base_camera[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    assert sup.normal @ up > np.cos(np.radians(1.0))


@pytest.mark.parametrize("pitch, roll", [(5.0, 3.0), (3.0, 5.0)])
def test_a_carton_resting_on_an_edge_is_found(rng, pitch, roll):
    """A carton that leans rests on its lowest edge: its top rises from the layer's height
    to 5 cm above it at the far corner, and all of it is its top."""
    from bagreg.app.instances_search import search
    from bagreg.geometry import euler_to_matrix

    L, W, H = SMALL
    R = euler_to_matrix(np.array([20.0, pitch, roll]), "ZYX")
    lift = 0.5 * (L * np.sin(np.radians(pitch)) + W * np.sin(np.radians(roll)))
    centre = np.array([0.1, -0.05, H / 2 + lift])
    uv = rng.uniform([-L / 2, -W / 2], [L / 2, W / 2], (6000, 2))
    top = np.column_stack([uv, np.full(len(uv), H / 2)]) @ R.T + centre
    deck = rng.uniform(-0.6, 0.6, (30000, 2))
    d = (deck - centre[:2]) @ R[:2, :2]  # in the carton's axes (nearly: it leans 5 degrees)
    deck = deck[(np.abs(d[:, 0]) > L / 2 + 0.01) | (np.abs(d[:, 1]) > W / 2 + 0.01)]
    pts = np.concatenate([top, np.column_stack([deck, np.zeros(len(deck))])])
    pts[:, 2] += rng.normal(0.0, 0.002, len(pts))
    assert top[:, 2].max() > H + 0.045
    found = search(pts, [Footprint(L, W, H)]).found
    assert len(found) == 1
    top_centre = centre + R @ [0.0, 0.0, H / 2]
    assert np.hypot(found[0].x - top_centre[0], found[0].y - top_centre[1]) < 0.005


def test_a_leaning_carton_is_told_from_a_taller_one_by_its_resting_height(rng):
    """Two templates of one footprint, 0.20 and 0.25 m high: a 0.20 m carton leaning 5.7
    degrees on its lowest edge raises its top's centre 3.3 cm, nearer the taller one's flat
    height than its own; at the height each would have leaning as fitted
    (``Candidate.resting_top``) it is the lower one."""
    from bagreg.app.instances_search import search
    from bagreg.geometry import euler_to_matrix

    L, W, H = 0.6, 0.4, 0.2
    pitch, roll = 3.5, 4.5
    R = euler_to_matrix(np.array([10.0, pitch, roll]), "ZYX")
    lift = 0.5 * (L * np.sin(np.radians(pitch)) + W * np.sin(np.radians(roll)))
    centre = np.array([0.0, 0.0, H / 2 * np.cos(np.radians(pitch)) * np.cos(np.radians(roll))])
    centre[2] += lift
    uv = rng.uniform([-L / 2, -W / 2], [L / 2, W / 2], (8000, 2))
    top = np.column_stack([uv, np.full(len(uv), H / 2)]) @ R.T + centre
    deck = rng.uniform(-0.7, 0.7, (30000, 2))
    d = (deck - centre[:2]) @ R[:2, :2]
    deck = deck[(np.abs(d[:, 0]) > L / 2 + 0.01) | (np.abs(d[:, 1]) > W / 2 + 0.01)]
    pts = np.concatenate([top, np.column_stack([deck, np.zeros(len(deck))])])
    pts[:, 2] += rng.normal(0.0, 0.002, len(pts))
    top_centre = centre + R @ [0.0, 0.0, H / 2]
    assert abs(top_centre[2] - 0.25) < abs(top_centre[2] - H)  # flat, the taller one is nearer
    found = search(pts, [Footprint(L, W, H), Footprint(L, W, 0.25)]).found
    assert [f.template for f in found] == [0]
    assert found[0].resting_top(Footprint(L, W, H)) == pytest.approx(top_centre[2], abs=0.004)
    # a flat candidate rests at its layer's height
    flat = Candidate(0, 0.0, 0.0, 0.3, 0.4, 2, 1.0)
    assert flat.resting_top(Footprint(L, W, H)) == pytest.approx(2 * H)


def test_flying_pixels_under_a_top_edge_leave_the_top_whole(rng):
    """A depth camera's flying pixels on a carton's edge report depths between its top and
    what lies behind; along their oblique rays they land inside the top's outline, spread
    in height (a third of the points of a structured-light frame's last 2 cm there). The
    height map takes the surface most of a cell's points lie on, so the top keeps its last
    centimetres and the carton its centre."""
    from bagreg.app.instances_search import search

    L, W, H = SMALL
    uv = rng.uniform([-L / 2, -W / 2], [L / 2, W / 2], (40000, 2))
    top = np.column_stack([uv, np.full(len(uv), H)])
    deck = rng.uniform(-0.6, 0.6, (150000, 2))
    deck = deck[(np.abs(deck[:, 0]) > L / 2 + 0.01) | (np.abs(deck[:, 1]) > W / 2 + 0.01)]
    # along the +y side, within 2 cm inside it, half as many flying points as top points
    near = uv[uv[:, 1] > W / 2 - 0.02]
    flying = np.column_stack([near[::2], rng.uniform(0.0, H - 0.03, len(near[::2]))])
    pts = np.concatenate([top, np.column_stack([deck, np.zeros(len(deck))]), flying])
    pts[:, 2] += rng.normal(0.0, 0.001, len(pts))

    rc = height_map(pts, 0.005).cell_of(near)
    strip = height_map(pts, 0.005, tol=0.008).height[rc[:, 0], rc[:, 1]]
    assert np.mean(np.abs(strip - H) < 0.004) > 0.95
    mean = height_map(pts, 0.005).height[rc[:, 0], rc[:, 1]]
    assert np.median(H - mean) > 0.02  # a mean over all of a cell's points falls

    found = search(pts, [Footprint(L, W, H)], noise=0.001).found
    assert len(found) == 1
    assert np.hypot(found[0].x, found[0].y) < 0.003


def test_enclosed_holes_in_a_top_are_filled_and_no_others():
    """``fill_holes``: a hole inside one top takes the top's height; a hole where a top meets
    the deck, one in the valley between two tops, one open to the map's border and one larger
    than allowed stay empty."""
    from bagreg.app.footprints import fill_holes

    h = np.zeros((60, 80))
    h[10:50, 5:35] = 0.2  # a top
    h[10:50, 37:75] = 0.2  # its neighbour, beyond a 10 mm valley
    h[10:50, 35:37] = 0.18
    h[20:30, 12:24] = np.nan  # a label's hole inside the first top
    h[40:45, 2:8] = np.nan  # astride the first top's side and the deck
    h[25:28, 34:38] = np.nan  # in the valley, between the two tops
    h[0:5, 50:55] = np.nan  # open to the map's border
    h[15:45, 45:70] = np.nan  # most of the second top
    hm = HeightMap(h, np.zeros(2), 0.005)
    out = fill_holes(hm, band=0.015, max_area=0.01)
    assert np.allclose(out.height[20:30, 12:24], 0.2)
    for hole in (np.s_[40:45, 2:8], np.s_[25:28, 34:38], np.s_[0:5, 50:55], np.s_[15:45, 45:70]):
        assert np.isnan(out.height[hole]).all()
    assert np.isnan(hm.height[20:30, 12:24]).all()  # the input is left as it was


def test_holes_open_to_the_part_out_of_view_are_filled_where_one_top_rings_them():
    """``fill_holes`` given the cells out of view: a label's hole in a top cut by the view's
    border, open to the part out of view, takes the top's height; one where the top meets
    the deck at the border, one open to the map's border and an enclosed one (the first
    call's) stay empty. Without ``outside`` the first is open to the map's border too."""
    from bagreg.app.footprints import fill_holes

    h = np.full((60, 80), np.nan)
    h[:, :60] = 0.0  # the deck, in view
    h[10:40, 30:60] = 0.2  # a top cut by the view's border at column 60
    outside = np.zeros(h.shape, dtype=bool)
    outside[:, 60:] = True  # out of view at the top's height
    h[20:30, 50:60] = np.nan  # a label's hole in the top, open to the part out of view
    h[38:44, 52:60] = np.nan  # astride the top's side and the deck, at the border
    h[0:4, 40:45] = np.nan  # open to the map's border
    h[14:18, 36:40] = np.nan  # enclosed in the top
    hm = HeightMap(h, np.zeros(2), 0.005)
    out = fill_holes(hm, band=0.015, max_area=0.01, outside=outside)
    assert np.allclose(out.height[20:30, 50:60], 0.2)
    for hole in (np.s_[38:44, 52:60], np.s_[0:4, 40:45], np.s_[14:18, 36:40]):
        assert np.isnan(out.height[hole]).all()
    assert np.isnan(fill_holes(hm, band=0.015, max_area=0.01).height[20:30, 50:60]).all()


def test_a_carton_whose_dark_label_returns_nothing_is_found(rng, monkeypatch):
    """A stereo camera returns nothing from a dark label: a carton with 45% of its core in one
    hole is no candidate (``MIN_VALID``) until the hole is filled with its top's height."""
    from bagreg.app import instances_search
    from bagreg.app.instances_search import search

    L, W, H = SMALL
    uv = rng.uniform([-L / 2, -W / 2], [L / 2, W / 2], (40000, 2))
    uv = uv[(np.abs(uv[:, 0] - 0.02) > 0.13) | (np.abs(uv[:, 1]) > 0.09)]  # the label, 26 x 18 cm
    deck = rng.uniform(-0.6, 0.6, (150000, 2))
    deck = deck[(np.abs(deck[:, 0]) > L / 2 + 0.01) | (np.abs(deck[:, 1]) > W / 2 + 0.01)]
    pts = np.concatenate(
        [np.column_stack([uv, np.full(len(uv), H)]), np.column_stack([deck, np.zeros(len(deck))])]
    )
    pts[:, 2] += rng.normal(0.0, 0.001, len(pts))

    found = search(pts, [Footprint(L, W, H)], noise=0.001).found
    assert len(found) == 1
    assert np.hypot(found[0].x, found[0].y) < 0.003
    monkeypatch.setattr(instances_search, "FILL_HOLES", False)
    assert search(pts, [Footprint(L, W, H)], noise=0.001).found == []
