"""The compiled kernels of the carton search (``bagreg.app.kernels``) against the NumPy
expressions they replaced, written out here as they were: each must give the same numbers
to the bit, so that the search finds the same cartons at the same poses."""

import numpy as np
import pytest
from scipy import ndimage

from bagreg.app import kernels
from bagreg.app.footprints import (
    CORE_MARGIN,
    FILL_WEIGHT,
    MIN_IN_VIEW,
    MIN_VALID,
    SIDE_IN_VIEW,
    STRIP,
    Footprint,
    _pad,
    score_maps,
)

CELL = 0.01  # the coarse search's cell


@pytest.fixture
def rng():
    return np.random.default_rng(11)


def _maps(rng, k: int, shape=(61, 83)) -> np.ndarray:
    """``k`` float32 maps of multiples of 1/8 (as the coarse maps: 2 x 2 means of 0, 1/2, 1),
    with blocks of ones in them, so that footprints score."""
    m = (rng.integers(0, 9, size=(k, *shape)) / 8).astype(np.float32)
    for _ in range(6):
        r, c = rng.integers(0, shape[0] - 20), rng.integers(0, shape[1] - 30)
        m[:, r : r + 30, c : c + 40] = 1.0
    return m


def _turned_ref(maps, rows, cols, c, s, off_i, off_j):
    """The NumPy gather of ``footprints._rotate``."""
    gr = np.arange(rows, dtype=np.float64)
    gc = np.arange(cols, dtype=np.float64)
    i = np.rint(c * gr[:, None] + s * gc[None, :] + off_i).astype(np.int64)
    j = np.rint(-s * gr[:, None] + c * gc[None, :] + off_j).astype(np.int64)
    inside = (i >= 0) & (i < maps.shape[1]) & (j >= 0) & (j < maps.shape[2])
    flat = np.where(inside, i * maps.shape[2] + j, 0)
    return maps.reshape(len(maps), -1)[:, flat] * inside


def _integral_ref(maps, pad):
    """Float64 integral images of ``maps`` padded by ``pad`` zeros (exact on 1/8s)."""
    K, R, C = maps.shape
    ref = np.zeros((K, R + 2 * pad + 1, C + 2 * pad + 1))
    ref[:, pad + 1 : pad + 1 + R, pad + 1 : pad + 1 + C] = maps
    return ref.cumsum(1).cumsum(2)


@pytest.mark.parametrize("deg", [0.0, 5.0, 37.0, 85.0])
def test_turned_integrals_are_those_of_the_nearest_cells(rng, deg):
    """The maps turned (nearest cell, 0 outside), then their padded integral images: for
    each map, the exact sum over every top-left block (a float64 ``cumsum`` of the same
    multiples of 1/8)."""
    maps = _maps(rng, 3)
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    args = (70, 95, c, s, -12.3, 20.6)
    turned = _turned_ref(maps, *args)
    assert (turned == 0).any() and (turned == 1).any()
    got = kernels.turned_integrals(maps, *args, 5)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, _integral_ref(turned, 5))


def _integrals(maps, pad):
    """Integral images by ``kernels.turned_integrals`` unturned."""
    R, C = maps.shape[1:]
    return kernels.turned_integrals(maps, R, C, 1.0, 0.0, 0.0, 0.0, pad)


def _box_ref(integral, pad, shape, rows, cols):
    (r0, r1), (c0, c1), (R, C) = rows, cols, shape
    A = integral[pad + r0 : pad + r0 + R, pad + c0 : pad + c0 + C]
    B = integral[pad + r0 : pad + r0 + R, pad + c1 : pad + c1 + C]
    C_ = integral[pad + r1 : pad + r1 + R, pad + c0 : pad + c0 + C]
    D = integral[pad + r1 : pad + r1 + R, pad + c1 : pad + c1 + C]
    return D - B - C_ + A


def _score_ref(It, Iv, Ie, Ii, pad, shape, fp, cell):
    """``footprints.score_maps`` as NumPy computed it over whole maps."""
    L, W = round(fp.length / cell), round(fp.width / cell)
    m, w = round(CORE_MARGIN / cell), max(1, round(STRIP / cell))
    lr, lc = -(W // 2), -(L // 2)
    core = ((lr + m, lr + W - m), (lc + m, lc + L - m))
    core_area = (W - 2 * m) * (L - 2 * m)
    t, v = _box_ref(It, pad, shape, *core), _box_ref(Iv, pad, shape, *core)
    sides = [
        ((lr - w, lr), (lc, lc + L)),
        ((lr + W, lr + W + w), (lc, lc + L)),
        ((lr, lr + W), (lc - w, lc)),
        ((lr, lr + W), (lc + L, lc + L + w)),
    ]
    edges, in_view_sides = [], 0
    for rows, cols in sides:
        area = (rows[1] - rows[0]) * (cols[1] - cols[0])
        e = _box_ref(Ie, pad, shape, rows, cols)
        if Ii is None:
            edges.append(e / area)
            continue
        seen = _box_ref(Ii, pad, shape, rows, cols)
        ok = seen >= SIDE_IN_VIEW / cell * w
        in_view_sides = in_view_sides + ok
        edges.append(np.where(ok, e / np.maximum(seen, 1e-6), 1.0))
    e = np.sort(np.stack(edges), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        score = 0.5 * (e[0] + e[1]) - FILL_WEIGHT * (1.0 - t / v)
    if Ii is None:
        return np.where(v >= MIN_VALID * core_area, score, -np.inf)
    in_view = _box_ref(Ii, pad, shape, *core)
    ok = (v >= MIN_VALID * in_view) & (in_view >= MIN_IN_VIEW * core_area)
    return np.where(ok & (in_view_sides >= 2), score, -np.inf)


@pytest.mark.parametrize("with_view", [False, True])
@pytest.mark.parametrize("fp", [Footprint(0.4, 0.3, 0.2), Footprint(0.25, 0.18, 0.2)])
def test_score_maps_equal_the_whole_map_expressions(rng, with_view, fp):
    # a pallet of footprint-sized tops two cells apart, on a valid map with holes
    L, W = round(fp.length / CELL), round(fp.width / CELL)
    top = np.zeros((3 * W + 20, 3 * L + 20), dtype=np.float32)
    for r in range(3):
        for c in range(3):
            top[5 + r * (W + 2) : 5 + r * (W + 2) + W, 5 + c * (L + 2) : 5 + c * (L + 2) + L] = 1
    top[rng.random(top.shape) < 0.05] = 0.5
    valid = np.where(rng.random(top.shape) < 0.05, 0.5, 1.0).astype(np.float32)
    valid = np.maximum(valid, top)
    edge = valid - top
    view = np.ones_like(top)
    view[:, 2 * L :] = 0.0  # a border through the pallet
    view[:5] = 0.5
    pad = _pad(fp, CELL) + 2
    It, Iv, Ie, Ii = (_integrals(m[None], pad)[0] for m in (top, valid, edge, view))
    Ii = Ii if with_view else None
    ref = _score_ref(It, Iv, Ie, Ii, pad, top.shape, fp, CELL)
    got = score_maps(It, Iv, Ie, Ii, pad, top.shape, fp, CELL)
    assert got.dtype == np.float32 and np.isfinite(ref).sum() > 100
    np.testing.assert_array_equal(got, ref)
    # with a floor, the cells that can reach it keep their scores, the others are -inf
    floor = np.float32(0.1)
    cut = score_maps(It, Iv, Ie, Ii, pad, top.shape, fp, CELL, floor=0.1)
    high = ref >= floor
    assert high.sum() > 10
    np.testing.assert_array_equal(cut[high], ref[high])
    assert np.all(cut[~high] < floor)


@pytest.mark.parametrize("size", [3, 5, 9])
def test_peaks_are_the_maximum_filter_maxima_over_the_floor(rng, size):
    s = rng.normal(size=(57, 71)).astype(np.float32)
    s[rng.random(s.shape) < 0.3] = -np.inf
    s[10:14, 20:24] = 2.5  # a plateau: every cell of it is a maximum
    s = np.round(s, 1)  # ties elsewhere too
    floor = np.float32(0.1)
    peak = (s >= floor) & (s == ndimage.maximum_filter(s, size=size, mode="constant", cval=-np.inf))
    r, c = kernels.peaks(s, size, floor)
    want = np.nonzero(peak)
    assert len(want[0]) > 20
    np.testing.assert_array_equal(r, want[0])
    np.testing.assert_array_equal(c, want[1])


# --- the search's per-candidate kernels, against the NumPy functions they replaced ---------

from bagreg.app.footprints import DIP, Candidate, HeightMap  # noqa: E402
from bagreg.app.instances_search import (  # noqa: E402
    EDGE_BAND,
    OUTLINE_MAX_INSET,
    OUTLINE_REACH,
    OWN_MARGIN,
    REFINE_ROUNDS,
    REFINE_YAW,
    _cell_centres,
    _core_uv,
    _strip_uv,
    gradients,
    outline_points,
    refine,
    score_own,
    window,
)
from bagreg.app.support import MAX_TILT_DEG  # noqa: E402

FINE = 0.005  # the height map's cell


def _read(rc, ok, m):
    """A map's values at sample points (0 off the map; 1 everywhere for ``None``)."""
    if m is None:
        return np.ones(len(ok))
    out = np.zeros(len(ok))
    out[ok] = m[rc[:, 0], rc[:, 1]]
    return out


def _cells_ref(cand, hm, u, v):
    c, s = np.cos(cand.yaw), np.sin(cand.yaw)
    u, v = u.ravel(), v.ravel()
    xy = np.empty((len(u), 2))
    xy[:, 0], xy[:, 1] = u * c - v * s + cand.x, u * s + v * c + cand.y
    rc = hm.cell_of(xy)
    ok = (rc[:, 0] >= 0) & (rc[:, 1] >= 0)
    ok &= (rc[:, 0] < hm.height.shape[0]) & (rc[:, 1] < hm.height.shape[1])
    return rc[ok], ok


def _own_top_ref(cand, fp, hm, dips, band, grow=0.0):
    out = np.zeros(hm.height.shape, dtype=bool)
    w = window(hm, cand.x, cand.y, np.hypot(fp.length, fp.width) / 2 + STRIP + hm.cell + grow)
    if len(w.xy) == 0:
        return out
    with np.errstate(invalid="ignore"):
        near = np.abs(hm.height[w.index].ravel() - cand.top_height(w.xy)) <= band
    out[w.index] = near.reshape(w.shape) & ~dips[w.index]
    return out


def _score_at_ref(cand, fp, hm, top, edge, view=None):
    step = hm.cell
    core = _cells_ref(cand, hm, *_core_uv(fp, step))
    t, val = _read(*core, top), _read(*core, np.isfinite(hm.height))
    seen = _read(*core, view)
    if val.sum() < MIN_VALID * seen.sum() or seen.mean() < MIN_IN_VIEW:
        return -np.inf
    rows = len(np.arange(0.0, STRIP, step))
    sides = []
    for uu, vv in _strip_uv(fp, step):
        strip = _cells_ref(cand, hm, uu, vv)
        in_view = _read(*strip, view)
        if in_view.sum() >= SIDE_IN_VIEW / step * rows:
            sides.append(_read(*strip, edge).sum() / in_view.sum())
    if len(sides) < 2:
        return -np.inf
    return float(np.sort(sides)[:2].mean() - FILL_WEIGHT * (1.0 - t.sum() / val.sum()))


def _faces_ref(cand, hm, dips, band, r, c, di, dj, cells):
    """``kernels._facing`` over the whole map: the first cell with depth within ``cells``
    beyond ``(r, c)`` toward ``(di, dj)`` is off the top; none that far faces for ``cells``
    > 1; the map's border does not."""
    R, C = hm.height.shape
    for k in range(1, cells + 1):
        rr, cc = r + k * di, c + k * dj
        if not (0 <= rr < R and 0 <= cc < C):
            return False
        h = hm.height[rr, cc]
        if np.isfinite(h):
            xy = hm.origin + (np.array([cc, rr]) + 0.5) * hm.cell
            on_top = abs(h - cand.top_height(xy[None])[0]) <= band and not dips[rr, cc]
            return not on_top
    return cells > 1


def _outline_ref(cand, fp, hm, dips, band, view=None, facing_depth=False, facing_cells=1):
    w = window(hm, cand.x, cand.y, np.hypot(fp.length, fp.width) / 2 + 2 * OUTLINE_REACH)
    none = np.zeros((0, 2))
    if min(w.shape) < 3:
        return none
    win = _own_top_ref(cand, fp, hm, dips, band, 2 * OUTLINE_REACH)[w.index]
    seen = None if view is None else view[w.index]
    if seen is not None:
        win = win & seen
    flat = w.xy
    lab, n = ndimage.label(win)
    core = lab.ravel()[cand.contains(flat, fp, -CORE_MARGIN) & (lab.ravel() > 0)]
    if n == 0 or len(core) == 0:
        return none
    depth = np.isfinite(hm.height[w.index])
    hole = ~depth & cand.contains(flat, fp, -OUTLINE_MAX_INSET).reshape(win.shape)
    if seen is not None:
        hole &= seen
    own = lab == np.bincount(core).argmax()
    region = ndimage.binary_fill_holes(own | hole)
    reach = cand.contains(flat, fp, OUTLINE_REACH).reshape(win.shape)
    pts = []
    for axis in (0, 1):
        for step in (-1, 1):
            edge = region & ~np.roll(region, -step, axis=axis) & reach
            if seen is not None:
                edge &= np.roll(seen, -step, axis=axis)
            if facing_depth:  # from the top seen, not a hole taken as top
                edge &= own
                if facing_cells == 1:
                    edge &= np.roll(depth, -step, axis=axis)
                else:  # the first depth within reach beyond is off the top, or none
                    d = (step, 0) if axis == 0 else (0, step)
                    r0, c0 = w.index[0].start, w.index[1].start
                    for i, j in zip(*np.nonzero(edge), strict=True):
                        args = (cand, hm, dips, band, r0 + i, c0 + j, *d, facing_cells)
                        edge[i, j] = _faces_ref(*args)
            border = [slice(None), slice(None)]
            border[axis] = slice(-1, None) if step > 0 else slice(0, 1)
            edge[tuple(border)] = False
            off = np.zeros(2)
            off[1 - axis] = 0.5 * step * hm.cell
            pts.append(flat[np.flatnonzero(edge.ravel())] + off)
    return np.concatenate(pts)


def _pallet(rng):
    """A height map of four 0.4 x 0.3 x 0.2 m cartons, 4 mm apart, turned 3 degrees, their
    edges rounded, with noise, dropouts, a label without depth and the map's border cutting
    the last carton; the cartons' poses; and the cells in view."""
    fp = Footprint(0.4, 0.3, 0.2)
    ys, xs = np.mgrid[0:190, 0:230]
    x, y = (xs + 0.5) * FINE, (ys + 0.5) * FINE
    h = np.zeros(x.shape)
    poses = []
    yaw = np.radians(3.0)
    for i, j in [(0, 0), (0, 1), (1, 0), (1, 1)]:
        cx, cy = 0.25 + j * 0.404 * np.cos(yaw), 0.2 + i * 0.304 + j * 0.404 * np.sin(yaw)
        u = (x - cx) * np.cos(yaw) + (y - cy) * np.sin(yaw)
        v = -(x - cx) * np.sin(yaw) + (y - cy) * np.cos(yaw)
        edge = np.minimum(fp.length / 2 - np.abs(u), fp.width / 2 - np.abs(v))
        h = np.where(edge >= 0, 0.2 - 0.015 * np.clip(1 - edge / 0.012, 0, 1), h)
        poses.append((cx, cy, yaw))
    h += rng.normal(0, 0.002, h.shape)
    h[rng.random(h.shape) < 0.05] = np.nan
    h[40:60, 60:90] = np.nan  # a dark label
    view = np.ones(h.shape, dtype=bool)
    view[:, 200:] = False
    return HeightMap(h, np.zeros(2), FINE), fp, poses, view


def _candidates(rng, poses):
    out = []
    for cx, cy, yaw in poses:
        for _ in range(4):
            dx, dy = rng.normal(0, 0.01, 2)
            out.append(
                Candidate(
                    0,
                    cx + dx,
                    cy + dy,
                    yaw + np.radians(rng.normal(0, 4)),
                    0.2 + rng.normal(0, 0.003),
                    1,
                    0.0,
                    tuple(rng.normal(0, 0.01, 2)),
                )
            )
    return out


@pytest.mark.parametrize("with_view", [False, True])
def test_own_score_is_score_at_on_the_own_top(rng, with_view):
    hm, fp, poses, view = _pallet(rng)
    dips = np.zeros(hm.height.shape, dtype=bool)
    dips[100:110, :] = True  # claimed cells, say
    seen_all = ndimage.binary_dilation(np.isfinite(hm.height), iterations=2)
    half_seen = 0.5 * (seen_all.astype(float) + np.isfinite(hm.height))
    view = view if with_view else None
    scores = []
    for cand in _candidates(rng, poses):
        own = _own_top_ref(cand, fp, hm, dips, 0.015)
        edge = half_seen - own if view is None else (half_seen - own) * view
        want = _score_at_ref(cand, fp, hm, own, edge, view)
        got = score_own(cand, fp, hm, dips, 0.015, half_seen, view)
        assert got == want
        scores.append(got)
    assert np.isfinite(scores).sum() > 8 and max(scores) > 0.2


@pytest.mark.parametrize("with_view", [False, True])
@pytest.mark.parametrize("facing", [None, 0.0, 0.15])
def test_outline_points_are_the_whole_map_expressions(rng, with_view, facing):
    """``facing``: None, every edge; 0, the edges of the top seen whose next cell has depth
    off the top; 0.15 m, whose first depth within that far is off the top (or none is)."""
    hm, fp, poses, view = _pallet(rng)
    dips = np.zeros(hm.height.shape, dtype=bool)
    view = view if with_view else None
    facing_depth = facing is not None
    cells = max(1, round((facing or 0.0) / hm.cell))
    total = 0
    for cand in _candidates(rng, poses):
        want = _outline_ref(cand, fp, hm, dips, 0.015, view, facing_depth, cells)
        got = outline_points(cand, fp, hm, dips, 0.015, view, facing_depth, facing or 0.0)
        np.testing.assert_array_equal(got, want)
        total += len(got)
    assert total > 1000


def _top_plane_ref(cand, xy, z):
    keep = np.ones(len(z), dtype=bool)
    for _ in range(2):
        if keep.sum() < 10:
            break
        a = np.column_stack([xy[keep, 0] - cand.x, xy[keep, 1] - cand.y, np.ones(keep.sum())])
        sx, sy, z0 = np.linalg.lstsq(a, z[keep], rcond=None)[0]
        if np.hypot(sx, sy) > np.tan(np.radians(MAX_TILT_DEG)):
            return cand._replace(z_top=float(np.median(z)), slope=(0.0, 0.0))
        cand = cand._replace(z_top=float(z0), slope=(float(sx), float(sy)))
        keep = np.abs(z - cand.top_height(xy)) <= DIP
    return cand


def _edge_yaw_ref(cand, fp, hm, grad):
    w = window(hm, cand.x, cand.y, np.hypot(fp.length, fp.width) / 2 + EDGE_BAND)
    xy = w.xy
    band = cand.contains(xy, fp, EDGE_BAND) & ~cand.contains(xy, fp, -EDGE_BAND)
    gx, gy = grad.gx[w.index].ravel()[band], grad.gy[w.index].ravel()[band]
    inward = (gx * (cand.x - xy[band, 0]) + gy * (cand.y - xy[band, 1])) > 0
    gx, gy = gx[inward], gy[inward]
    w = gx**2 + gy**2
    if w.sum() <= 0:
        return cand.yaw
    theta = np.arctan2(gy, gx)
    phi = 0.25 * np.arctan2((w * np.sin(4 * theta)).sum(), (w * np.cos(4 * theta)).sum())
    return cand.yaw + float((phi - cand.yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4)


def _refine_ref(cand, fp, hm, grad, xy, z, cut):
    yaw0, lim = cand.yaw, np.radians(REFINE_YAW)
    inside = cand.contains(xy, fp)
    if inside.sum() < 10:
        return cand
    cand = _top_plane_ref(cand._replace(z_top=float(np.median(z[inside]))), xy[inside], z[inside])
    for _ in range(REFINE_ROUNDS):
        before = cand
        inside = cand.contains(xy, fp, margin=OWN_MARGIN)
        inside &= np.abs(z - cand.top_height(xy)) <= DIP
        if inside.sum() < 10:
            return cand
        if not cut:
            cand = cand._replace(x=float(xy[inside, 0].mean()), y=float(xy[inside, 1].mean()))
        cand = _top_plane_ref(cand, xy[inside], z[inside])
        yaw = _edge_yaw_ref(cand, fp, hm, grad)
        cand = cand._replace(yaw=float(np.clip(yaw, yaw0 - lim, yaw0 + lim)))
        if cand == before:
            break
    return cand


@pytest.mark.parametrize("cut", [False, True])
def test_refine_is_the_numpy_refinement(rng, cut):
    """The compiled rounds sum in another order than NumPy: equal to 1e-9 m and radians."""
    hm, fp, poses, _ = _pallet(rng)
    grad = gradients(hm)
    top = np.abs(hm.height - 0.2) <= 0.02
    cells = _cell_centres(hm, top)
    claimed = np.zeros(hm.height.shape, dtype=bool)
    claimed[:, :25] = True  # a carton found beside, say
    moved = 0.0
    for cand in _candidates(rng, poses):
        reach = np.hypot(fp.length, fp.width) / 2 + 0.05
        near = np.hypot(cells.x - cand.x, cells.y - cand.y) <= reach
        near &= ~claimed.ravel()[cells.flat]
        xy = np.column_stack([cells.x, cells.y])
        want = _refine_ref(cand, fp, hm, grad, xy[near], cells.z[near], cut)
        got = refine(cand, fp, hm, grad, cells, cut=cut, claimed=claimed)
        np.testing.assert_allclose(
            [got.x, got.y, got.yaw, got.z_top, *got.slope],
            [want.x, want.y, want.yaw, want.z_top, *want.slope],
            rtol=0,
            atol=1e-9,
        )
        moved = max(moved, np.hypot(got.x - cand.x, got.y - cand.y), abs(got.yaw - cand.yaw))
    assert moved > 0.01  # the rounds did move the candidates


def test_fit_yaw_counts_are_direct_counts(rng):
    xy = rng.uniform(-0.3, 0.3, (500, 2))
    yaws = np.radians(np.arange(-45.0, 45.0, 1.0))
    got = kernels.yaw_counts(
        xy[:, 0].copy(), xy[:, 1].copy(), np.cos(yaws), np.sin(yaws), 0.2, 0.15
    )
    for k, a in enumerate(yaws):
        c, s = np.cos(a), np.sin(a)
        u, v = xy[:, 0] * c + xy[:, 1] * s, xy[:, 1] * c - xy[:, 0] * s
        assert got[k] == ((np.abs(u) <= 0.2) & (np.abs(v) <= 0.15)).sum()


def test_carton_points_are_the_footprint_tests(rng):
    """``kernels.carton_points`` against ``Candidate.contains`` over the points given, in
    their order (a shuffled index: the kernel keeps the order it is given)."""
    pts = rng.uniform(0, 1, (5000, 3))
    pts[:, 2] *= 0.3
    fp = Footprint(0.4, 0.3, 0.2)
    cand = Candidate(0, 0.5, 0.45, np.radians(20.0), 0.2, 1, 0.0)
    idx = rng.permutation(len(pts))[:4000]
    halves = np.array([[0.2 + 0.01, 0.2 - 0.03], [0.15 + 0.01, 0.15 - 0.03]])
    pose = np.array([cand.x, cand.y, np.cos(cand.yaw), np.sin(cand.yaw)])
    claim, near, inside = kernels.carton_points(pts, idx, pose, halves, 0.05)
    sub = pts[idx]
    want_claim = cand.contains(sub[:, :2], fp, 0.01)
    want_near = want_claim & (sub[:, 2] > 0.05)
    want_inside = want_near & cand.contains(sub[:, :2], fp, -0.03)
    np.testing.assert_array_equal(claim, idx[want_claim])
    np.testing.assert_array_equal(near, idx[want_near])
    np.testing.assert_array_equal(inside, idx[want_inside])
    assert 0 < len(inside) < len(near) < len(claim) < len(idx)


@pytest.mark.parametrize("spread", [0.4, 50.0])
def test_nearest_within_is_the_kd_tree_query(rng, spread):
    """``kernels.nearest_within`` against SciPy's k-d tree: the same distances, ``inf`` for
    the queries with no point within ``r``; also where the points spread so far that the grid
    takes wider cells (``spread`` 50 m at ``r`` 1 cm)."""
    from scipy.spatial import cKDTree

    pts = rng.uniform(-spread / 2, spread / 2, (4000, 3))
    pts[:2000] = rng.uniform(-0.2, 0.2, (2000, 3))
    queries = pts[rng.integers(0, 2000, 3000)] + rng.normal(0, 0.015, (3000, 3))
    for r in (0.01, 0.02):
        got = kernels.nearest_within(pts, queries, r)
        want = cKDTree(pts).query(queries, distance_upper_bound=r)[0]
        assert 0.1 < np.isfinite(want).mean() < 0.99
        np.testing.assert_array_equal(got, want)
    assert np.isinf(kernels.nearest_within(pts[:0], queries, 0.01)).all()


@pytest.mark.parametrize("shape", [(37, 52), (36, 51)])
def test_pool_is_the_block_mean(rng, shape):
    m = (rng.integers(0, 3, size=shape) / 2).astype(np.float32)
    p = np.pad(m, ((0, -shape[0] % 2), (0, -shape[1] % 2)))
    want = p.reshape(p.shape[0] // 2, 2, p.shape[1] // 2, 2).mean(axis=(1, 3))
    np.testing.assert_array_equal(kernels.pool(m, 2), want)


def _overlapping_ref(cand, fp, x, y, yaw, half, shrink):
    ha = np.array([fp.length / 2, fp.width / 2]) - shrink
    hb = np.maximum(half - shrink, 0.0)
    ca, sa = np.cos(cand.yaw), np.sin(cand.yaw)
    cb, sb = np.cos(yaw), np.sin(yaw)
    ua, va, ub, vb = (ca, sa), (-sa, ca), (cb, sb), (-sb, cb)
    d = (x - cand.x, y - cand.y)
    sep = np.zeros(len(x), dtype=bool)
    for axis in (ua, va, ub, vb):

        def proj(v, axis=axis):
            return np.abs(v[0] * axis[0] + v[1] * axis[1])

        reach = ha[0] * proj(ua) + ha[1] * proj(va) + hb[:, 0] * proj(ub) + hb[:, 1] * proj(vb)
        sep |= proj(d) > reach
    return ~sep


def test_overlapping_is_the_separating_axis_test(rng):
    from bagreg.app.instances_search import overlapping

    fp = Footprint(0.4, 0.3, 0.2)
    cand = Candidate(0, 0.1, -0.2, np.radians(17.0), 0.2, 1, 0.0)
    x, y = rng.uniform(-0.5, 0.7, 2000), rng.uniform(-0.8, 0.4, 2000)
    yaw = rng.uniform(-np.pi, np.pi, 2000)
    half = rng.uniform(0.05, 0.3, (2000, 2))
    got = overlapping(cand, fp, x, y, yaw, half, 0.025)
    want = _overlapping_ref(cand, fp, x, y, yaw, half, 0.025)
    np.testing.assert_array_equal(got, want)
    assert 0.2 < got.mean() < 0.8


def _outline_fit_ref(q, cand, fp, cell):
    """``_fit_outline``'s rounds as NumPy ran them: ``(x, y, yaw, end inset, side inset)``,
    or ``None`` where fewer than three sides hold enough points."""
    from bagreg.app.instances_search import (
        OUTLINE_APART,
        OUTLINE_CORNER,
        OUTLINE_MIN_POINTS,
        OUTLINE_OUTLIER,
        OUTLINE_ROUNDS,
    )

    p = np.array([cand.x, cand.y, cand.yaw, 0.0, 0.0])
    keep = np.ones(len(q), dtype=bool)
    for it in range(OUTLINE_ROUNDS):
        c, s = np.cos(p[2]), np.sin(p[2])
        d = q - p[:2]
        u, v = d @ [c, s], d @ [-s, c]
        a, b = fp.length / 2 - p[3], fp.width / 2 - p[4]
        ru, rv = np.abs(u) - a, np.abs(v) - b
        on_u = np.abs(ru) < np.abs(rv)
        corner = (np.abs(u) > a - OUTLINE_CORNER) & (np.abs(v) > b - OUTLINE_CORNER)
        r = np.where(on_u, ru, rv)
        if it >= 2:
            keep = np.abs(r) <= OUTLINE_OUTLIER
        use = keep & ~corner
        ends = [(use & on_u & (u > 0)).sum(), (use & on_u & (u < 0)).sum()]
        sides = [(use & ~on_u & (v > 0)).sum(), (use & ~on_u & (v < 0)).sum()]
        if sum(k >= OUTLINE_MIN_POINTS for k in ends + sides) < 3:
            return None
        span = np.array([fp.width, fp.width, fp.length, fp.length]) / cell
        apart = bool((np.array(ends + sides) >= OUTLINE_APART * span).all())
        su, sv = np.sign(u), np.sign(v)
        one, zero = np.ones_like(u), np.zeros_like(u)
        J = np.where(
            on_u[:, None],
            np.stack([-su * c, -su * s, su * v, one, zero], axis=1),
            np.stack([sv * s, -sv * c, -sv * u, zero, one], axis=1),
        )[use]
        if apart:
            step = np.linalg.lstsq(J, -r[use], rcond=None)[0]
        else:
            J = np.column_stack([J[:, :3], J[:, 3] + J[:, 4]])
            p[3] = p[4] = 0.5 * (p[3] + p[4])
            step = np.linalg.lstsq(J, -r[use], rcond=None)[0]
            step = np.append(step, step[3])
        p = p + step
        if it >= 2 and np.abs(step[:3]).max() < 1e-4:
            break
    return p


def test_outline_fit_is_the_numpy_fit(rng):
    """The compiled rounds solve their normal equations where NumPy took ``lstsq``: equal to
    1e-9 m and radians."""
    from bagreg.app.instances_search import (
        OUTLINE_APART,
        OUTLINE_CORNER,
        OUTLINE_MIN_POINTS,
        OUTLINE_OUTLIER,
        OUTLINE_ROUNDS,
    )

    hm, fp, poses, view = _pallet(rng)
    dips = np.zeros(hm.height.shape, dtype=bool)
    fitted = 0
    for cand in _candidates(rng, poses):
        for v in (None, view):
            q = outline_points(cand, fp, hm, dips, 0.015, v)
            want = _outline_fit_ref(q, cand, fp, hm.cell)
            consts = [fp.length / 2, fp.width / 2, OUTLINE_CORNER, OUTLINE_OUTLIER]
            consts += [OUTLINE_MIN_POINTS, OUTLINE_APART * (fp.width / hm.cell)]
            consts += [OUTLINE_APART * (fp.length / hm.cell)]
            start = np.array([cand.x, cand.y, cand.yaw])
            ok, got, _ = kernels.outline_fit(q, start, np.array(consts), OUTLINE_ROUNDS)
            assert ok == (want is not None)
            if ok:
                np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
                fitted += 1
    assert fitted > 10


def _plane_mixture_ref(r, sigma, half, min_share):
    mean, share = 0.0, 0.5
    for _ in range(50):
        g = share * np.exp(-0.5 * ((r - mean) / sigma) ** 2) / (sigma * np.sqrt(2 * np.pi))
        w = g / (g + (1.0 - share) / (2 * half))
        share = float(w.mean())
        if share < min_share:
            return None
        mean = float(w @ r / w.sum())
        sigma = max(float(np.sqrt(w @ (r - mean) ** 2 / w.sum())), 0.00025)
    return sigma, mean


@pytest.mark.parametrize("plane_share", [0.8, 0.3, 0.02])
def test_plane_mixture_is_the_numpy_em(rng, plane_share):
    """A plane's points (sigma 1.5 mm, 0.4 mm off) among uniform ones within 3 cm: the
    compiled rounds sum in another order than NumPy, equal to 1e-12 m."""
    n = 5000
    k = int(plane_share * n)
    r = np.concatenate([rng.normal(0.0004, 0.0015, k), rng.uniform(-0.03, 0.03, n - k)])
    r = r[np.abs(r) <= 0.03]
    want = _plane_mixture_ref(r, 0.004, 0.03, 0.2)
    ok, sigma, mean = kernels.plane_mixture(r, 0.004, 0.03, 0.2, 0.00025, 50)
    assert ok == (want is not None) == (plane_share > 0.1)
    if ok:
        np.testing.assert_allclose([sigma, mean], want, rtol=0, atol=1e-12)
        assert abs(sigma - 0.0015) < 0.0002


def _side_cover_ref(q, cand, fp, hm, view):
    """``side_cover`` as NumPy computed it."""
    from bagreg.app.instances_search import OUTLINE_CORNER, OUTLINE_OUTLIER

    c, s = np.cos(cand.yaw), np.sin(cand.yaw)
    d = q - [cand.x, cand.y]
    u, v = d @ [c, s], d @ [-s, c]
    step, out = hm.cell, []
    hl, hw = fp.length / 2, fp.width / 2
    for across, along, half, off in (
        (u, v, hw, hl),
        (u, v, hw, -hl),
        (v, u, hl, hw),
        (v, u, hl, -hw),
    ):
        t = np.arange(-half + OUTLINE_CORNER, half - OUTLINE_CORNER, step) + step / 2
        seen = np.ones(len(t), dtype=bool)
        if view is not None:
            uv = np.column_stack(
                [np.full_like(t, off), t] if across is u else [t, np.full_like(t, off)]
            )
            rc = hm.cell_of(uv @ np.array([[c, s], [-s, c]]) + [cand.x, cand.y])
            ok = (rc >= 0).all(axis=1) & (rc[:, 0] < view.shape[0]) & (rc[:, 1] < view.shape[1])
            seen[:] = False
            seen[ok] = view[rc[ok, 0], rc[ok, 1]]
        if seen.sum() * step < SIDE_IN_VIEW:
            out.append(None)
            continue
        inside = np.sign(off) * (off - across)
        near = (inside >= -OUTLINE_REACH) & (inside <= OUTLINE_MAX_INSET)
        near &= np.abs(along) < half - OUTLINE_CORNER
        if not near.any():
            out.append((0.0, 0.0))
            continue
        line = float(np.median(inside[near]))
        on = near & (np.abs(inside - line) <= OUTLINE_OUTLIER)
        bins = np.floor((along[on] + half - OUTLINE_CORNER) / step).astype(int)
        bins = np.unique(bins[(bins >= 0) & (bins < len(t))])
        out.append((float(seen[bins].sum() / seen.sum()), line))
    return out


def test_side_cover_is_the_numpy_cover(rng):
    from bagreg.app.instances_search import side_cover

    hm, fp, poses, view = _pallet(rng)
    dips = np.zeros(hm.height.shape, dtype=bool)
    covers = []
    for cand in _candidates(rng, poses):
        for v in (None, view):
            q = outline_points(cand, fp, hm, dips, 0.015, v)
            want = _side_cover_ref(q, cand, fp, hm, v)
            got = side_cover(q, cand, fp, hm, v)
            assert [k is None for k in got] == [k is None for k in want]
            for g, w in zip(got, want, strict=True):
                if w is not None:
                    assert g[0] == w[0] and abs(g[1] - w[1]) < 1e-12
                    covers.append(g[0])
    assert len(covers) > 50 and 0.1 < np.median(covers) and min(covers) < 0.9


def test_warm_up_pallet_locates_all_its_cartons():
    """``warm_up_cartons`` (run by ``scripts/warm_kernels.py`` at install and by the service
    before it is ready) takes every kernel through a whole ``locate`` of 13 touching cartons."""
    from bagreg.app.locate import warm_up_cartons
    from bagreg.data.carton_pallet import render

    assert warm_up_cartons() == len(render(0).cartons) == 13
