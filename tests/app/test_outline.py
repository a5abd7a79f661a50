"""The outline fit of a carton's top (``instances_search.fit_outline``) on height maps made
here: a carton with rounded edges, a dark label that returns no depth, a wrong start."""

import numpy as np
import pytest

from bagreg.app.footprints import Candidate, Footprint, HeightMap, dip_mask
from bagreg.app.instances_search import (
    fit_outline,
    outline_holds,
    outline_points,
    search,
    side_cover,
)

CELL = 0.005
X, Y, YAW = 0.6, 0.5, np.radians(7.0)
L, W, H = 0.40, 0.30, 0.20


def _carton_map(label: bool = True, to_the_edge: bool = False) -> HeightMap:
    """A 0.4 x 0.3 carton top at 0.2 m on a deck at 0: its edges fall 15 mm over their last
    12 mm; a 10 x 12 cm label 8 cm off centre returns no depth (``to_the_edge``: the label
    runs on over the rounded edge of one end)."""
    ys, xs = np.mgrid[0:200, 0:240]
    x, y = (xs + 0.5) * CELL, (ys + 0.5) * CELL
    u = (x - X) * np.cos(YAW) + (y - Y) * np.sin(YAW)
    v = -(x - X) * np.sin(YAW) + (y - Y) * np.cos(YAW)
    edge = np.minimum(L / 2 - np.abs(u), W / 2 - np.abs(v))
    h = np.where(edge >= 0, H - 0.015 * np.clip(1 - edge / 0.012, 0, 1), 0.0)
    if label:
        h[(np.abs(u - 0.08) < 0.05) & (np.abs(v) < 0.06)] = np.nan
    if to_the_edge:
        h[(u > 0.08) & (u < L / 2 + 0.004) & (np.abs(v) < 0.06)] = np.nan
    return HeightMap(h, np.zeros(2), CELL)


def _start() -> Candidate:
    return Candidate(0, X + 0.008, Y - 0.006, YAW + np.radians(4.0), H, 1, 0.5)


def test_outline_fit_is_blind_to_a_label_hole():
    hm = _carton_map()
    got = fit_outline(_start(), Footprint(L, W, H), hm, dip_mask(hm), 0.015)
    assert got is not None
    assert np.hypot(got.x - X, got.y - Y) < 0.0015
    assert abs(np.degrees(got.yaw - YAW)) < 0.3
    # the top cells' centroid, which the refinement starts from, is pulled off by the hole
    top = np.argwhere(np.abs(hm.height - H) < 0.015)
    cx, cy = (top[:, ::-1] + 0.5).mean(axis=0) * CELL
    assert np.hypot(cx - X, cy - Y) > 0.005


def test_a_label_over_the_edge_is_not_the_outline():
    """A label that runs on over the carton's end leaves a hole open to the deck: its edges
    inside the top are no outline (their points pulled the end 3 cm in, and the fit was
    refused as another size's: traced so on stereo carton scenes 12 and 22)."""
    hm = _carton_map(label=False, to_the_edge=True)
    got = fit_outline(_start(), Footprint(L, W, H), hm, dip_mask(hm), 0.015)
    assert got is not None
    assert np.hypot(got.x - X, got.y - Y) < 0.002
    assert abs(np.degrees(got.yaw - YAW)) < 0.5


@pytest.mark.parametrize("size", [(0.45, 0.30), (0.40, 0.35), (0.45, 0.35)])
def test_outline_of_a_larger_size_is_refused(size):
    """A footprint 5 cm longer, wider, or both than the carton is not its template: its
    ends and sides would need insets 2.5 cm apart, or past a rounded edge's."""
    hm = _carton_map(label=False)
    fp = Footprint(*size, H)
    assert fit_outline(_start(), fp, hm, dip_mask(hm), 0.015) is None


def test_a_shorter_template_does_not_take_the_carton():
    """A footprint 5 cm shorter sees its carton's top run on past an end, as a carton's does
    into a touching neighbour with no dip between them, so its outline cannot refuse it;
    ``search`` still reports the carton once, with its own template, whichever order the
    templates are given in. (Where the shorter one comes first, the templates' competition
    in ``search`` gives the carton to the one explaining most of its top: seed 18 of the
    stereo carton scenes; here the right template's candidates come first.)"""
    ys, xs = np.mgrid[0:480, 0:560]
    x, y = (xs + 0.5) * CELL / 2, (ys + 0.5) * CELL / 2  # 4 points a cell
    u = (x - X) * np.cos(YAW) + (y - Y) * np.sin(YAW)
    v = -(x - X) * np.sin(YAW) + (y - Y) * np.cos(YAW)
    edge = np.minimum(L / 2 - np.abs(u), W / 2 - np.abs(v))
    z = np.where(edge >= 0, H - 0.015 * np.clip(1 - edge / 0.012, 0, 1), 0.0)
    pts = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    right, short = Footprint(L, W, H), Footprint(0.35, W, H)
    for fps, want in (([short, right], 1), ([right, short], 0)):
        found = search(pts, fps, workers=1).found
        assert len(found) == 1 and found[0].template == want
        assert np.hypot(found[0].x - X, found[0].y - Y) < 0.002


def test_outline_of_its_own_size_is_kept():
    hm = _carton_map(label=False)
    got = fit_outline(_start(), Footprint(L, W, H), hm, dip_mask(hm), 0.015)
    assert got is not None and np.hypot(got.x - X, got.y - Y) < 0.0015


def test_a_sparse_frame_widens_the_cells():
    """A camera 3 m up samples about one point per 5 mm cell (a grid 4.6 mm apart, turned to
    the cells: a moire of empty ones): the cells are widened, and the carton is found on
    them where it is. (Noise-free, it is found at 5 mm too; with a stereo camera's noise and
    dropouts 3 m up it was not: docs/cartons.md.)"""
    a = np.radians(20.0)  # the camera's pixel grid is not the height map's
    g = np.arange(-0.6, 0.6, 0.0046)
    gx, gy = np.meshgrid(g, g)
    x, y = X + gx * np.cos(a) - gy * np.sin(a), Y + gx * np.sin(a) + gy * np.cos(a)
    u = (x - X) * np.cos(YAW) + (y - Y) * np.sin(YAW)
    v = -(x - X) * np.sin(YAW) + (y - Y) * np.cos(YAW)
    edge = np.minimum(L / 2 - np.abs(u), W / 2 - np.abs(v))
    z = np.where(edge >= 0, H - 0.015 * np.clip(1 - edge / 0.012, 0, 1), 0.0)
    pts = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    res = search(pts, [Footprint(L, W, H)], workers=1)
    assert res.height_map.cell > CELL
    assert len(res.found) == 1 and np.hypot(res.found[0].x - X, res.found[0].y - Y) < 0.003


def _row(gap: float) -> np.ndarray:
    """Support-frame points (4 a cell) of two 0.4 x 0.3 cartons end to end ``gap`` apart on
    a deck, their edges rounded as ``_carton_map``'s: each has one end on the deck, one
    beside the other."""
    ys, xs = np.mgrid[0:400, 0:800]
    x, y = (xs + 0.5) * CELL / 2, (ys + 0.5) * CELL / 2
    z = np.zeros(x.shape)
    for cx in (0.6, 0.6 + L + gap):
        edge = np.minimum(L / 2 - np.abs(x - cx), W / 2 - np.abs(y - 0.5))
        z = np.where(edge >= 0, H - 0.015 * np.clip(1 - edge / 0.012, 0, 1), z)
    return np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)


@pytest.mark.parametrize("gap", [0.0, 0.004])
def test_outline_is_the_same_inset_on_the_deck_side_and_the_neighbour_side(gap):
    """A rounded end facing the deck and one facing a neighbour across a dip end the top at
    the same inset: the outline is taken DIP below the top's plane, where a dip ends the
    top too. (Taken 15 mm below, the deck side's outline lay ~5 mm further out than the
    neighbour side's, and the two cartons came out 6 mm too far apart.)"""
    found = search(_row(gap), [Footprint(L, W, H)], workers=1).found
    assert len(found) == 2
    a, b = sorted(found, key=lambda c: c.x)
    assert abs((b.x - a.x) - (L + gap)) < 0.0015
    assert abs(a.y - b.y) < 0.001


def test_an_outline_crossed_by_a_turned_pose_does_not_hold():
    """``side_cover``: the carton's own pose has its outline along all four sides; turned
    15 degrees, the footprint's sides cross it, and fewer than three sides hold."""
    hm = _carton_map(label=False)
    fp, dips = Footprint(L, W, H), dip_mask(hm)
    right = Candidate(0, X, Y, YAW, H, 1, 0.5)
    covers = side_cover(outline_points(right, fp, hm, dips, 0.008), right, fp, hm, None)
    assert all(k is not None and k[0] > 0.9 for k in covers)
    assert outline_holds(covers, 3)
    turned = right._replace(yaw=YAW + np.radians(15.0))
    q = outline_points(turned, fp, hm, dips, 0.008)
    assert not outline_holds(side_cover(q, turned, fp, hm, None), 3)


def _strip(n: int) -> np.ndarray:
    """Support-frame points (4 a cell) of ``n`` 0.4 x 0.3 cartons end to end with no gap and
    no dip between them (one flat top, rounded only round its outside), as a far stereo
    camera sees a row: nothing in the top shows where one carton ends."""
    ys, xs = np.mgrid[0:400, 0:1200]
    x, y = (xs + 0.5) * CELL / 2, (ys + 0.5) * CELL / 2
    x0 = 0.45
    edge = np.minimum(np.minimum(x - x0, x0 + n * L - x), W / 2 - np.abs(y - 0.5))
    z = np.where(edge >= 0, H - 0.015 * np.clip(1 - edge / 0.012, 0, 1), 0.0)
    return np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)


def test_a_carton_between_two_found_ones_is_found_by_their_sides():
    """The middle one of three cartons in a row with no visible gaps shows its outline on two
    sides only; once the cartons at the row's ends are found, their tops are claimed, and
    their sides are its ends' outline: it is found, once, in its place."""
    found = search(_strip(3), [Footprint(L, W, H)], workers=1).found
    assert len(found) == 3
    xs = sorted(c.x for c in found)
    assert np.allclose(xs, [0.45 + L / 2 + i * L for i in range(3)], atol=0.004)
    assert all(abs(c.y - 0.5) < 0.002 for c in found)


def test_the_outline_facing_depth_leaves_out_the_edges_beside_dropouts():
    """``outline_points(facing_depth=True)`` keeps the outline where the cell beyond has a
    height (a dip, a drop) and leaves it out where the camera returned nothing there: the
    end beside a strip without depth has no points, the other three sides keep theirs."""
    hm = _carton_map(label=False)
    ys, xs = np.mgrid[0:200, 0:240]
    x, y = (xs + 0.5) * CELL, (ys + 0.5) * CELL
    u = (x - X) * np.cos(YAW) + (y - Y) * np.sin(YAW)
    height = hm.height.copy()
    height[(u > L / 2) & (u < L / 2 + 0.03)] = np.nan  # beyond the +x end: no depth
    hm = HeightMap(height, np.zeros(2), CELL)
    fp, start = Footprint(L, W, H), _start()

    def by_side(q):
        d = q - [X, Y]
        uq = d @ [np.cos(YAW), np.sin(YAW)]
        vq = d @ [-np.sin(YAW), np.cos(YAW)]
        ends = np.abs(uq) - L / 2 > np.abs(vq) - W / 2
        return [
            int((ends & (uq > 0)).sum()),
            int((ends & (uq < 0)).sum()),
            int((~ends & (vq > 0)).sum()),
            int((~ends & (vq < 0)).sum()),
        ]

    every = by_side(outline_points(start, fp, hm, dip_mask(hm), 0.015))
    facing = by_side(outline_points(start, fp, hm, dip_mask(hm), 0.015, facing_depth=True))
    assert every[0] > 20 and facing[0] == 0
    assert facing[1:] == every[1:] and min(facing[1:]) > 20


def test_the_search_traces_what_it_did_with_its_candidates_and_nothing_else(monkeypatch):
    """With ``TRACE`` a list, a search records its footprints, each start it rejected (and
    why) or placed, its decisions and its result; its cartons are the same as untraced."""
    from bagreg.app import instances_search

    hm, fps = _strip(3), [Footprint(L, W, H)]
    plain = search(hm, fps, workers=1).found
    events: list = []
    monkeypatch.setattr(instances_search, "TRACE", events)
    traced = search(hm, fps, workers=1).found
    assert traced == plain
    assert events[0][0] == "search" and events[0][1] == fps
    assert events[-1][0] == "result" and events[-1][1].found == plain
    kinds = [e[0] for e in events]
    assert kinds.count("found") == 3 and "placed" in kinds
    assert set(kinds) <= {
        "search",
        "outline",
        "score",
        "sides",
        "placed",
        "found",
        "ambiguous",
        "result",
    }
    for e in events:
        if e[0] == "score":
            assert e[2].score < instances_search.MIN_OWN_SCORE
        if e[0] == "placed":
            assert e[2].score >= instances_search.MIN_OWN_SCORE
