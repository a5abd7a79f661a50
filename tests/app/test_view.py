"""Cartons cut by the frame's border (``footprints.View``, ``instances_search.search``), on
frames made here: a pinhole camera 2 m over a deck, looking straight down, a carton with
rounded edges part way out of the image."""

import numpy as np
import pytest

from bagreg.app.boxes import find_cartons
from bagreg.app.footprints import Footprint, View, view_of
from bagreg.app.instances_search import search
from bagreg.app.templates import box_spec

FX, CX, CY, WIDTH, HEIGHT = 600.0, 319.5, 239.5, 640, 480
CAMERA = 2.0  # metres over the deck
#: the support frame (z up, the deck at 0) in the camera frame: looking straight down
T_CS = np.array([[1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, -1.0, CAMERA], [0, 0, 0, 1.0]])
L, W, H = 0.40, 0.30, 0.20
#: the image's right border at the carton's top, support-frame x
BORDER = (WIDTH - 1 - CX) / FX * (CAMERA - H)


def _frame(cartons: list[tuple[float, float, float, float, float]]) -> np.ndarray:
    """The camera-frame points ``(N, 3)`` of the deck and cartons ``(x, y, yaw_deg, length,
    width)`` (``H`` tall, their top edges falling 15 mm over their last 12 mm), one per
    pixel: each ray meets the tops' plane, else a carton's wall on its way down (in 2 mm
    steps), else the deck."""
    u, v = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    ray = np.stack([(u - CX) / FX, (v - CY) / FX, np.ones(u.shape)], axis=-1).reshape(-1, 3)

    def edge(depth: np.ndarray) -> np.ndarray:  # (N,) distance inside the nearest footprint
        xs, ys = ray[:, 0] * depth, -ray[:, 1] * depth  # support frame
        best = np.full(len(ray), -np.inf)
        for x, y, yaw, length, width in cartons:
            c, s = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))
            du, dv = (xs - x) * c + (ys - y) * s, -(xs - x) * s + (ys - y) * c
            best = np.maximum(best, np.minimum(length / 2 - np.abs(du), width / 2 - np.abs(dv)))
        return best

    depth = np.full(len(ray), CAMERA)  # the deck
    e = edge(np.full(len(ray), CAMERA - H))
    top = e >= 0
    depth[top] = CAMERA - H + 0.015 * np.clip(1 - e[top] / 0.012, 0, 1)
    open_ = ~top
    for d in np.arange(CAMERA - H + 0.002, CAMERA, 0.002):  # the walls
        hit = open_ & (edge(np.full(len(ray), d)) >= 0)
        depth[hit] = d
        open_ &= ~hit
    return ray * depth[:, None]


def test_view_of_a_frame_is_its_rays_bounds():
    pts = _frame([])
    view = view_of(pts, T_CS)
    assert view.bounds == pytest.approx(
        (-CX / FX, (WIDTH - 1 - CX) / FX, -CY / FX, (HEIGHT - 1 - CY) / FX)
    )
    # the deck's corner is in view, and a point past the right border is not; nor is one
    # on the deck within the border's margin
    deck = np.array([[0.0, 0.0, 0.0], [BORDER + 0.05, 0.0, H], [CX / FX * CAMERA - 0.005, 0, 0]])
    assert view.sees(deck, 0.01).tolist() == [True, False, False]
    assert isinstance(view, View)


@pytest.mark.parametrize("out", [0.25, 0.4])
def test_a_carton_cut_by_the_border_is_placed_by_its_part_in_view(out):
    """A carton with ``out`` of its length past the right border (its three sides in view)
    is found where it is, beside one wholly in view."""
    x = BORDER + (out - 0.5) * L
    pts = _frame([(x, 0.05, 3.0, L, W), (x - 0.45, 0.0, 0.0, L, W)])
    res = find_cartons(pts, [box_spec("0.4x0.3x0.2")], frame=pts)
    near = [f.candidate for f in res.cartons if abs(f.candidate.x - x) < 0.1]
    assert len(near) == 1
    # (seen this obliquely, a carton's near wall darkens the cells along its near side: the
    # whole carton beside it is placed 4 mm off too)
    assert np.hypot(near[0].x - x, near[0].y - 0.05) < 0.007
    assert abs(np.degrees(near[0].yaw) % 180 - 3.0) < 0.5
    whole = [f.candidate for f in res.cartons if abs(f.candidate.x - (x - 0.45)) < 0.1]
    assert len(whole) == 1 and np.hypot(whole[0].x - (x - 0.45), whole[0].y) < 0.007
    # without the view (an ROI's points, whose rays end at the ROI) its part in view is
    # all there is of it, too little of a footprint's core for the search
    T_sc = np.linalg.inv(T_CS)
    found = search(pts @ T_sc[:3, :3].T + T_sc[:3, 3], [Footprint(L, W, H)], workers=1).found
    assert not [c for c in found if abs(c.x - x) < 0.1]
    assert not [
        f for f in find_cartons(pts, [box_spec("0.4x0.3x0.2")]).cartons if f.candidate.x > x - 0.1
    ]


@pytest.mark.parametrize("out", [0.25, 0.4])
def test_a_cut_carton_whose_label_returns_nothing_up_to_the_border_is_found(out, monkeypatch):
    """A dark label 16 cm across runs from a cut carton's top to the frame's border (a stereo
    camera returns nothing from it): the hole is open to the part out of view, and filled
    only as such (``instances_search.FILL_CUT_HOLES``) the carton is found."""
    from bagreg.app import instances_search

    x = BORDER + (out - 0.5) * L
    pts = _frame([(x, 0.05, 3.0, L, W), (x - 0.45, 0.0, 0.0, L, W)])
    top = pts[:, 2] < CAMERA - H + 0.02
    label = top & (pts[:, 0] > BORDER - 0.2) & (np.abs(-pts[:, 1] - 0.05) < 0.08)
    pts = pts[~label]

    def near() -> list:
        found = find_cartons(pts, [box_spec("0.4x0.3x0.2")], frame=pts).cartons
        return [f.candidate for f in found if f.candidate.x > x - 0.2]

    (c,) = near()
    assert np.hypot(c.x - x, c.y - 0.05) < 0.007
    monkeypatch.setattr(instances_search, "FILL_CUT_HOLES", False)
    assert not near()


def test_a_cut_carton_two_sizes_explain_is_not_reported():
    """Cut along its length, a 0.4 x 0.3 carton's part in view fits a 0.45 x 0.3 one just as
    well: neither is reported. With its own size alone it is."""
    x = BORDER - 0.1  # a quarter of its length out of view
    pts = _frame([(x, 0.0, 0.0, L, W)])
    specs = [box_spec("0.4x0.3x0.2"), box_spec("0.45x0.3x0.2")]
    both = find_cartons(pts, specs, frame=pts)
    assert not both.cartons
    one = find_cartons(pts, specs[:1], frame=pts)
    assert len(one.cartons) == 1


def test_a_carton_cut_at_a_corner_is_not_reported():
    """Only two of its sides in view (the frame's corner cuts it), each shorter than its
    width: it could lie either way round."""
    corner_y = -(HEIGHT - 1 - CY) / FX * (CAMERA - H)  # the bottom border, support y
    pts = _frame([(BORDER + 0.06, corner_y + 0.05, 0.0, L, W)])
    assert not find_cartons(pts, [box_spec("0.4x0.3x0.2")], frame=pts).cartons


@pytest.mark.parametrize("sx, sy", [(1, 1), (-1, 1), (1, -1), (-1, -1)])
def test_a_carton_cut_at_a_corner_is_placed_from_it_where_only_its_size_fits(monkeypatch, sx, sy):
    """Two of its sides in view, and the one along its length shows more than its width: the
    corner they meet at places it (``instances_search._fit_corner``), in each of the frame's
    four corners. With a longer size of its height also searched (which could hold the same corner),
    no corner places a carton of that height."""
    from bagreg.app import instances_search

    corner_y = -(HEIGHT - 1 - CY) / FX * (CAMERA - H)  # the bottom border, support y
    # 0.34 of its length, 0.20 of its width in view (the frame is symmetric about its centre)
    x, y = sx * (BORDER - 0.14), sy * (corner_y + 0.05)
    pts = _frame([(x, y, 0.0, L, W)])
    found = find_cartons(pts, [box_spec("0.4x0.3x0.2")], frame=pts).cartons
    assert len(found) == 1
    c = found[0].candidate
    assert np.hypot(c.x - x, c.y - y) < 0.006
    assert abs((np.degrees(c.yaw) + 90) % 180 - 90) < 1.0
    longer = [box_spec("0.4x0.3x0.2"), box_spec("0.45x0.3x0.2")]
    assert not find_cartons(pts, longer, frame=pts).cartons
    monkeypatch.setattr(instances_search, "CORNER_FIT", False)
    assert not find_cartons(pts, [box_spec("0.4x0.3x0.2")], frame=pts).cartons


def test_a_cut_carton_goes_to_the_size_its_part_in_view_fits():
    """A 0.25 x 0.18 carton cut along its length: a 0.30 x 0.20 footprint also reaches past
    the border, but its sides stand 1 cm off the carton's, and the carton's own size scores
    clearly better (their parts in view being the same, the larger area is no evidence)."""
    x = BORDER - 0.0625  # a quarter of its 0.25 m out of view
    pts = _frame([(x, 0.0, 0.0, 0.25, 0.18)])
    specs = [box_spec("0.3x0.2x0.2"), box_spec("0.25x0.18x0.2")]
    found = find_cartons(pts, specs, frame=pts).cartons
    assert [f.spec for f in found] == [1]
    assert abs(found[0].candidate.y) < 0.003


@pytest.mark.parametrize("su, sv", [(1, 1), (-1, 1), (1, -1), (-1, -1)])
@pytest.mark.parametrize("turn", [0.0, np.pi])
def test_the_corner_fit_measures_what_a_corner_shows_from_that_corner(su, sv, turn, monkeypatch):
    """``_fit_corner`` on the outline of a 0.4 x 0.3 footprint's corner at ``(su, sv)`` in its
    own frame, 0.34 m of its side and 0.2 m of its end in view: placed from it, whichever
    corner it is and whichever way round the start's yaw points; not where the footprint
    turned a quarter would hold what the corner shows as well (0.2 m along its side), nor
    where the end's line runs on 3 cm past the footprint's side (``CORNER_OWN_TOL``), seen
    through a view that holds only the two lines."""
    from bagreg.app import instances_search
    from bagreg.app.footprints import Candidate, HeightMap
    from bagreg.app.instances_search import CORNER_INSET, _fit_corner

    cell = 0.005
    hm = HeightMap(np.full((200, 200), 0.2), np.array([-0.5, -0.5]), cell)
    centres = hm.origin + (np.stack(np.meshgrid(np.arange(200), np.arange(200)), -1) + 0.5) * cell

    def fit(length: float, width: float, along: float, across: float, lines: bool = False):
        a, b = length / 2 - CORNER_INSET, width / 2 - CORNER_INSET
        # the outline: the end at u = su * a over ``across`` of it, the side at v = sv * b over
        # ``along``, from the corner; the rest of the footprint is out of view
        t = np.arange(0.0, 1.0, 0.01)
        end = np.column_stack([np.full(t.size, su * a), sv * (b - t * (across - CORNER_INSET))])
        side = np.column_stack([su * (a - t * (along - CORNER_INSET)), np.full(t.size, sv * b)])
        q = np.concatenate([end, side])
        u, v = centres[..., 0], centres[..., 1]
        view = (su * u > length / 2 - along) & (sv * v > width / 2 - across)
        if lines:  # only a band along each line
            view &= (np.abs(v - sv * width / 2) < 0.03) | (np.abs(u - su * length / 2) < 0.03)
        c, s = np.cos(turn), np.sin(turn)
        q = q @ np.array([[c, s], [-s, c]])  # the same outline seen from a start turned round
        back = (centres.reshape(-1, 2) @ np.array([[c, -s], [s, c]])).reshape(centres.shape)
        idx = np.clip(np.floor((back - hm.origin) / cell).astype(int), 0, 199)
        view_turned = view[idx[..., 1], idx[..., 0]]
        start = Candidate(0, 0.003, -0.002, turn + 0.01, 0.2, 1, 0.9)
        return _fit_corner(q, start, Footprint(length, width, 0.2), hm, view_turned)

    got = fit(0.4, 0.3, 0.34, 0.2)
    assert got is not None
    assert np.hypot(got.x, got.y) < 0.002 and abs(got.yaw - turn) < np.radians(0.5)
    assert fit(0.4, 0.3, 0.2, 0.2) is None  # turned a quarter, it holds 0.2 m along its side
    assert fit(0.4, 0.3, 0.34, 0.2, lines=True) is not None
    assert fit(0.4, 0.3, 0.34, 0.33, lines=True) is None
    monkeypatch.setattr(instances_search, "CORNER_OWN_TOL", 0.05)
    assert fit(0.4, 0.3, 0.34, 0.33, lines=True) is not None
