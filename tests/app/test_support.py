import numpy as np
import pytest

from bagreg.app.support import Roi, parse_roi, roi_mask
from bagreg.errors import ConfigError
from bagreg.geometry import make_transform


def _layer(rng, n, z, sigma, half=1.0):
    """``n`` points of a horizontal layer ``z`` away from a camera looking down, ``sigma``
    depth noise, over a square of side ``2 * half``."""
    xy = rng.uniform(-half, half, (n, 2))
    return np.column_stack([xy, z + rng.normal(0.0, sigma, n)])


def _band(rng, n, z0, z1, half=1.0):
    """``n`` points spread evenly between depths ``z0`` and ``z1`` (packages' sides)."""
    return np.column_stack([rng.uniform(-half, half, (n, 2)), rng.uniform(z0, z1, n)])


def test_parse_roi_four_or_six_bounds():
    assert parse_roi("0,1,-0.5,0.5") == Roi(0.0, 1.0, -0.5, 0.5)
    r = parse_roi("0,1,-0.5,0.5,0.1,2")
    assert (r.zmin, r.zmax) == (0.1, 2.0)
    assert r.as_list() == [0.0, 1.0, -0.5, 0.5, 0.1, 2.0]
    assert parse_roi("0,1,0,1").as_list()[4:] == [None, None]


@pytest.mark.parametrize("text", ["0,1,0", "0,1,0,1,2", "a,b,c,d", "0,1,0,nan"])
def test_parse_roi_rejects_bad_lists(text):
    with pytest.raises(ConfigError, match="xmin,xmax,ymin,ymax"):
        parse_roi(text)


def test_roi_bounds_must_be_ordered():
    with pytest.raises(ConfigError, match=r"ymin 1\.0 must be below ymax 0\.0"):
        parse_roi("0,1,1,0")


def test_roi_mask_in_the_base_frame():
    T_base_camera = make_transform(np.diag([1.0, -1.0, -1.0]), np.array([0.5, 0.0, 2.0]))
    cam = np.array([[0.0, 0.0, 1.9], [0.8, 0.0, 1.9], [0.0, 0.0, 0.5]])  # base x 0.5, 1.3, 0.5
    roi = Roi(0.0, 1.0, -1.0, 1.0, 0.0, 1.0)  # base z 0.1, 0.1, 1.5
    np.testing.assert_array_equal(roi_mask(cam, roi, T_base_camera), [True, False, False])
    assert roi_mask(cam, None, T_base_camera).all()


def test_a_frame_without_a_plane_is_refused_in_one_line(rng):
    from bagreg.app.locate import locate
    from bagreg.errors import BagregError

    cloud = rng.uniform([-1, -1, 1], [1, 1, 3], (50000, 3))  # no surface to stand on
    for template in ("cement_25kg", "box:0.4x0.3x0.2"):
        with pytest.raises(BagregError, match="no plane to stand on"):
            locate(cloud, template)


def test_a_deck_mostly_hidden_is_found_through_heavy_noise(rng):
    """A stereo camera 3 m up: the floor holds most of the frame, the deck between the
    cartons 1.5% of it, spread by 12 mm noise over five 1 cm bins (none over 0.6%): the
    deck is still a plane in view, the support under the cartons, not the floor."""
    from bagreg.app.support import choose_support, parallel_planes

    # camera frame looking down (z away from the camera): floor 2.9 m, deck 2.77 m away,
    # tops of 0.15 m cartons on the deck
    pts = np.concatenate(
        [
            _layer(rng, 17000, 2.9, 0.012),
            _layer(rng, 300, 2.77, 0.012),
            _layer(rng, 2500, 2.62, 0.012),
        ]
    )
    offsets = [d for _, d in parallel_planes(pts)]
    assert min(abs(d - 2.77) for d in offsets) < 0.01
    assert choose_support(pts, [0.15]).offset == pytest.approx(2.77, abs=0.01)


def test_a_deck_hidden_by_sacks_is_a_lesser_peak_of_the_heights(rng):
    """A stereo camera 2.9 m over the floor, four sacks 0.10 m high covering most of the
    deck: the sacks' sides fill the height bins from their crowns down to the deck, so the
    deck is no plane's peak, only a lesser peak of the 1 cm bins, and the crowns and the
    floor hold no sack (stereo sack scenes 16014, 18001, 18044: every sack rejected as sunk
    into the crowns' plane). That lesser peak is the support."""
    from bagreg.app.support import choose_support, parallel_planes

    sides = _band(rng, 1000, 2.70, 2.79)
    floor, crowns = _layer(rng, 15000, 2.93, 0.01), _layer(rng, 2500, 2.70, 0.012)
    pts = np.concatenate([floor, crowns, sides, _layer(rng, 150, 2.79, 0.009)])
    assert min(abs(d - 2.79) for _, d in parallel_planes(pts)) > 0.02  # no plane there
    sp = choose_support(pts, [0.10])
    assert sp.offset == pytest.approx(2.79, abs=0.005)  # the sides pulled the peak ~9 mm up
    assert sp.score >= 0.02


def test_a_deck_in_noise_is_the_support_where_no_plane_ties_with_it(rng):
    """As above, with the pallet's sides and blocks standing a sack's height over the floor
    and clutter as high over the crowns: the floor scores a little, the crowns' plane a
    tenth of that, a tie, and the nearer of the two was chosen (stereo sack scene 29046, 2.7
    m up: 0.006 and 0.001, every sack rejected as sunk into the crowns' plane). The deck's
    lesser peak scores ten times more than either, and is the support."""
    from bagreg.app.support import SACK_TOP_LOW, WEAK_PLANES_BELOW, _support_score, choose_support

    sides = _band(rng, 1000, 2.70, 2.79)
    floor, crowns = _layer(rng, 15000, 2.93, 0.01), _layer(rng, 2500, 2.70, 0.012)
    blocks = _band(rng, 200, 2.85, 2.87)  # 6-8 cm over the floor: a sack's crown's height
    clutter = _band(rng, 40, 2.62, 2.64)  # as high over the crowns
    pts = np.concatenate([floor, crowns, sides, blocks, clutter, _layer(rng, 150, 2.79, 0.009)])
    n = np.array([0.0, 0.0, -1.0])
    assert _support_score(pts, n, 2.93, [0.10], SACK_TOP_LOW) > WEAK_PLANES_BELOW
    sp = choose_support(pts, [0.10], low=SACK_TOP_LOW)
    assert sp.offset == pytest.approx(2.79, abs=0.005)


def test_the_deck_inferred_under_the_tops_is_no_rival_of_the_deck_itself(rng):
    """A deck in view and the tops of 0.15 m cartons on it, 2 cm too high for their height
    (leaning cartons, noise): the deck inferred under the tops, 2 cm over it, scores better,
    but is the same plane, and is not searched again; 18 cm from the floor, it is."""
    from bagreg.app.support import choose_support

    floor, tops = _layer(rng, 6000, 2.95, 0.012), _layer(rng, 6000, 2.62, 0.012)
    deck = _layer(rng, 1500, 2.79, 0.012)
    sp = choose_support(np.concatenate([floor, deck, tops]), [0.15], flat_tops=True)
    assert sp.offset == pytest.approx(2.79, abs=0.005)
    assert sp.rivals == ()
    # the deck out of sight, the floor scoring for crowns a carton's height over it (29023)
    crowns = _band(rng, 500, 2.77, 2.84, half=0.3)  # bumpy: no plane
    sp = choose_support(np.concatenate([floor, crowns, tops]), [0.15], flat_tops=True)
    assert sp.offset == pytest.approx(2.95, abs=0.005)
    assert [r.offset for r in sp.rivals if r.inferred_from is not None] == [
        pytest.approx(2.77, abs=0.005)
    ]
    # of two template heights, the plane under the tops at each is searched: the same tops
    # count for either, and only the search tells which holds cartons (22039)
    sp = choose_support(np.concatenate([floor, crowns, tops]), [0.15, 0.2], flat_tops=True)
    inferred = sorted(r.offset for r in sp.rivals if r.inferred_from is not None)
    assert inferred == [pytest.approx(2.77, abs=0.005), pytest.approx(2.82, abs=0.005)]


def test_no_plane_in_a_noisy_cloud(rng):
    """Widening the histogram's bins with the noise finds no plane in a cloud that has none."""
    from bagreg.app.support import parallel_planes

    assert parallel_planes(rng.uniform([-1, -1, 1], [1, 1, 3], (50000, 3))) == []


def test_a_plane_spread_is_its_own_points_not_what_lies_near_it(rng):
    """Points within a few centimetres of a deck that are not of it (the cartons' lowest
    sides) widen the median absolute deviation; the spread fitted with a uniform background
    is the deck's own noise."""
    from bagreg.app.support import plane_noise, plane_spread

    up = np.array([0.0, 0.0, 1.0])
    deck = rng.normal(0.0, 0.0012, 300)
    near = rng.uniform(-0.03, 0.03, 450)
    pts = np.column_stack([rng.uniform(-1, 1, (750, 2)), np.concatenate([deck, near])])
    assert plane_noise(pts, up, 0.0) > 0.005
    assert plane_spread(pts, up, 0.0) == pytest.approx(0.0012, rel=0.25)
    # a plane with no such neighbours: both the same
    flat = np.column_stack([rng.uniform(-1, 1, (2000, 2)), rng.normal(0.0, 0.004, 2000)])
    assert plane_spread(flat, up, 0.0) == pytest.approx(plane_noise(flat, up, 0.0), rel=0.1)
    # a layer with no flat part (sacks' crowns): no narrower spread is made up
    bumpy = np.column_stack([rng.uniform(-1, 1, (2000, 2)), rng.uniform(-0.03, 0.03, 2000)])
    assert plane_spread(bumpy, up, 0.0) >= 0.8 * plane_noise(bumpy, up, 0.0)


def test_a_deck_seen_from_close_between_cartons_is_the_support(rng):
    """A camera 0.8 m over 0.2 m cartons: the deck shows in the gaps, among as many points
    of the cartons' lowest sides within 3 cm of it; the floor, flatter by that measure, is
    a few points at the frame's edge. The deck is flat all the same, and the support."""
    from bagreg.app.support import choose_support

    def plane(n, z, sigma):
        return _layer(rng, n, z, sigma, half=0.6)

    # camera frame looking down (z away from the camera): tops 0.8 m, deck 1.0 m, floor 1.12 m
    sides = _band(rng, 450, 0.97, 1.03, half=0.6)
    pts = np.concatenate(
        [plane(15000, 0.8, 0.0012), plane(300, 1.0, 0.0012), sides, plane(250, 1.12, 0.0014)]
    )
    assert choose_support(pts, [0.2]).offset == pytest.approx(1.0, abs=0.01)


def test_a_deck_out_of_sight_is_inferred_under_the_cartons_tops(rng):
    """A camera 0.5 m over a full layer of 0.2 m cartons sees only their tops: their support
    is inferred 0.2 m under them (for cartons; a sack's top is no plane), and a deck in view
    is never replaced by an inferred one."""
    from bagreg.app.support import choose_support, support_noise

    def plane(n, z, sigma=0.001):
        return _layer(rng, n, z, sigma, half=0.4)

    tops = plane(20000, 0.5)
    sp = choose_support(tops, [0.2], flat_tops=True)
    assert sp.offset == pytest.approx(0.7, abs=0.005)
    assert sp.inferred_from == pytest.approx(0.5, abs=0.005)
    assert sp.score > 0.9
    assert support_noise(tops, sp) == pytest.approx(0.001, rel=0.2)  # the tops' noise
    # of two sizes, the tops fit either: the higher support (the lower carton) is taken
    assert choose_support(tops, [0.15, 0.2], flat_tops=True).offset == pytest.approx(
        0.65, abs=0.005
    )
    assert choose_support(tops, [0.2]).inferred_from is None  # sacks: never inferred
    # the deck in view (5% of the points): it is the support, in view
    seen = choose_support(np.concatenate([tops, plane(1000, 0.7)]), [0.2], flat_tops=True)
    assert seen.inferred_from is None
    assert seen.offset == pytest.approx(0.7, abs=0.005)


def test_nothing_is_inferred_under_the_floor(rng):
    """A camera over a full layer of cartons that lean 3-5 degrees, the floor around the
    pallet in view and the deck hidden: the tops' heights spread over a centimetre, so the
    floor is the only flat plane in view; the support is inferred under the tops, not a
    carton's height under the floor, where nothing can stand (structured-light carton
    scenes 13004 and 14047 lost every carton so)."""
    from bagreg.app.support import choose_support

    tops = []
    for cx in (-0.45, -0.15, 0.15, 0.45):
        for cy in (-0.26, 0.0, 0.26):
            xy = rng.uniform(-0.14, 0.14, (1500, 2))
            a = rng.uniform(0, 2 * np.pi)
            slope = np.tan(np.radians(rng.uniform(3.0, 5.0))) * np.array([np.cos(a), np.sin(a)])
            z = 1.0 + xy @ slope + rng.normal(0.0, 0.001, len(xy))
            tops.append(np.column_stack([xy + np.array([cx, cy]), z]))
    floor = rng.uniform(-1.2, 1.2, (6000, 2))
    floor = floor[(np.abs(floor[:, 0]) > 0.7) | (np.abs(floor[:, 1]) > 0.5)]
    floor = np.column_stack([floor, 1.33 + rng.normal(0.0, 0.001, len(floor))])
    sp = choose_support(np.concatenate([*tops, floor]), [0.2], flat_tops=True)
    assert sp.inferred_from == pytest.approx(1.0, abs=0.01)
    assert sp.offset == pytest.approx(1.2, abs=0.01)


def test_a_sack_on_the_floor_is_no_layer_of_cartons(rng):
    """A sack lying on the floor, called with a carton template too: its crowns are the
    nearest plane, but a carton's height under them lies under the floor, so the floor
    stays the support (a support inferred there took the sack for a carton)."""
    from bagreg.app.support import choose_support

    xy = rng.uniform(-0.3, 0.3, (8000, 2))
    crown = 1.0 + 0.04 * (xy[:, 0] / 0.3) ** 2 + 0.05 * (xy[:, 1] / 0.3) ** 2  # 13 cm high
    sack = np.column_stack([xy, crown + rng.normal(0.0, 0.001, len(xy))])
    floor = rng.uniform(-1.0, 1.0, (12000, 2))
    floor = floor[(np.abs(floor) > 0.32).any(axis=1)]
    floor = np.column_stack([floor, 1.13 + rng.normal(0.0, 0.001, len(floor))])
    sp = choose_support(np.concatenate([sack, floor]), [0.2], flat_tops=True)
    assert sp.inferred_from is None
    assert sp.offset == pytest.approx(1.13, abs=0.01)


def test_a_deck_that_does_not_pass_as_flat_is_still_searched(rng):
    """A camera 1 m over 0.2 m cartons: the deck's band also holds the cross boards under
    its gaps (22 mm lower) and the lowest centimetres of the cartons' sides, which widen its
    fitted spread past the flattest plane's (the cartons' tops): it fails the flatness test,
    and the floor at the frame's edge, on which the pallet's sides stand at a carton's
    height, is the chosen plane. The deck holds
    the cartons' tops where the floor holds none of them, so it is a rival the carton
    search is run on (``boxes.find_cartons`` keeps the one on which it finds the most)."""
    from bagreg.app.support import choose_support, plane_spread

    def plane(n, z, sigma):
        return _layer(rng, n, z, sigma, half=0.6)

    # camera frame looking down (z away from the camera): tops 0.8 m, deck 1.0 m, floor 1.12 m
    deck = np.concatenate(
        [plane(300, 1.0, 0.0012), plane(300, 1.022, 0.0012), _band(rng, 500, 0.98, 0.996, 0.6)]
    )
    tops, floor = plane(15000, 0.8, 0.0012), plane(2000, 1.12, 0.0014)
    blocks = _band(rng, 700, 0.90, 0.94, 0.6)  # the pallet's sides: 3.7% stand on the floor
    pts = np.concatenate([tops, deck, floor, blocks])
    up = np.array([0.0, 0.0, 1.0])
    assert plane_spread(pts, up, -1.0) > 1.5 * plane_spread(pts, up, -0.8) + 0.002  # not flat
    sp = choose_support(pts, [0.2], flat_tops=True)
    assert sp.offset == pytest.approx(1.12, abs=0.005)
    assert [round(r.offset, 2) for r in sp.rivals] == [0.99]  # the deck, 5 mm up by its sides
    # sacks are not searched on rivals: their support stays a flat plane's
    assert not choose_support(pts, [0.2]).rivals


def test_a_sack_s_crown_below_its_template_height_still_stands_on_the_deck(rng):
    """A structured-light camera 2 m over a deck 0.113 m above the floor, one 0.12 m sack on
    the deck, filled to 85%: its crown, a dome, peaks at 0.10 m and most of it lies lower
    (pallet scene 25's). Counted only at the template's height, the sack scores nothing for
    the deck, while the deck, at about that height over the floor, makes the floor the
    support. Counted over the crown (``SACK_TOP_LOW``), the deck is the support."""
    from bagreg.app.support import SACK_TOP_LOW, choose_support

    u, v = rng.uniform(-1, 1, (2, 3000))
    keep = u**2 + v**2 < 1
    dome = 0.12 * 0.85 * np.sqrt(1 - u[keep] ** 2 - v[keep] ** 2 + 1e-12)
    crown = np.column_stack([0.3 * u[keep], 0.2 * v[keep], 2.031 - dome])
    crown[:, 2] += rng.normal(0.0, 0.002, len(crown))
    pts = np.concatenate(
        [_layer(rng, 16000, 2.144, 0.002, 1.5), _layer(rng, 2000, 2.031, 0.002, 0.5), crown]
    )
    assert choose_support(pts, [0.12]).offset == pytest.approx(2.144, abs=0.01)
    assert choose_support(pts, [0.12], low=SACK_TOP_LOW).offset == pytest.approx(2.031, abs=0.01)


def test_layering_is_sharpest_along_the_layers(rng):
    """Flat layers (a deck and two carton tops) stack into a bin or two each along their
    normal; a direction 3 degrees off spreads each over several."""
    from bagreg.app.support import _layering

    pts = np.concatenate([_layer(rng, 3000, z, 0.002, half=0.5) for z in (0.75, 0.8, 1.0)])
    tilt = np.radians(3.0)
    off = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    assert _layering(pts @ np.array([0.0, 0.0, 1.0])) > 2 * _layering(pts @ off)


def test_a_plane_slicing_through_the_tops_does_not_set_the_planes_direction():
    """Stereo mixed scene 38034 (1.2 m over the deck: carton tops at two heights, a sack,
    little deck): RANSAC's plane of most inliers slices 8.9 degrees through them. The planes
    found along it stack the points twice as sharply, so the direction is theirs: the deck is
    found, level, and the cartons stand on it. Without that step every plane found but the
    floor's lay 4.8-8.9 degrees off level (every carton of the frame was lost)."""
    from bagreg.app import support
    from bagreg.data.scenes import SceneConfig, render_scene
    from bagreg.geometry import inverse
    from bagreg.io import depth_to_points

    scene = render_scene(38034, SceneConfig(kind="mixed", world="pallet"), sensor="stereo")
    cloud = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    cloud = cloud[np.isfinite(cloud).all(axis=1)]
    up = inverse(scene.T_base_camera)[:3, 2]  # the base frame's z in the camera frame

    def tilts() -> list[float]:
        planes, _ = support.planes_and_lesser_peaks(cloud)
        return [float(np.degrees(np.arccos(min(1.0, abs(n @ up))))) for n, _ in planes]

    assert min(tilts()) < 0.3
    rounds, starts = support.LAYERING_ROUNDS, support.EXTRA_STARTS
    try:  # (RANSAC's next plane, ``EXTRA_STARTS``, finds the deck's direction here too)
        support.LAYERING_ROUNDS = support.EXTRA_STARTS = 0
        assert sorted(tilts())[1] > 4.0
    finally:
        support.LAYERING_ROUNDS, support.EXTRA_STARTS = rounds, starts
    found = support.choose_support(cloud, [0.2, 0.25], flat_tops=True)
    deck = float((scene.T_base_camera @ found.T_camera_support())[2, 3])
    assert deck == pytest.approx(0.30, abs=0.01)


@pytest.mark.slow
def test_ransacs_next_plane_starts_the_direction_where_its_own_slices_no_sharper():
    """Held-out stereo mixed scene 49015 (traced after its run): two 0.20 m cartons and a
    salt sack 1 m under a camera tilted 10 degrees, the deck seen in strips. RANSAC's plane
    of most inliers runs 10 degrees off through the cartons' tops and the sack's crown, and
    every plane found along it is as slanted: the packages were all lost. RANSAC's next
    plane, off its inliers, is the deck's and stacks the points twice as sharply: the planes
    are level, the deck among them, and the cartons and the sack are found on it."""
    from bagreg.app import support
    from bagreg.data.scenes import SceneConfig, render_scene
    from bagreg.geometry import inverse
    from bagreg.io import depth_to_points

    scene = render_scene(49015, SceneConfig(kind="mixed", world="pallet"), sensor="stereo")
    cloud = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    cloud = cloud[np.isfinite(cloud).all(axis=1)]
    up = inverse(scene.T_base_camera)[:3, 2]

    def tilts() -> list[float]:
        planes, _ = support.planes_and_lesser_peaks(cloud)
        return [float(np.degrees(np.arccos(min(1.0, abs(n @ up))))) for n, _ in planes]

    assert sorted(tilts())[-2] < 0.3  # (the nearest, a band of the cartons' tops, 1.2)
    starts = support.EXTRA_STARTS
    try:
        support.EXTRA_STARTS = 0
        assert min(tilts()) > 8.0
    finally:
        support.EXTRA_STARTS = starts
    found = support.choose_support(cloud, [0.2], flat_tops=True)
    deck = float((scene.T_base_camera @ found.T_camera_support())[2, 3])
    assert deck == pytest.approx(0.30, abs=0.01)
    from bagreg.app.locate import locate

    res = locate(cloud, "salt_20kg,box:0.30x0.25x0.20", scene.T_base_camera)
    truths = [scene.T_base_world @ scene.bags[i].T_world_bag for i in (0, 2, 3)]  # 77-100%
    assert len(res.bags) == 3
    for T in truths:
        assert min(np.linalg.norm(b.T_frame_bag[:3, 3] - T[:3, 3]) for b in res.bags) < 0.005
