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


@pytest.mark.parametrize("deg", [0.0, 5.0, 37.0, 85.0])
def test_turned_maps_are_the_nearest_cells(rng, deg):
    maps = _maps(rng, 3)
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    args = (70, 95, c, s, -12.3, 20.6)
    got = kernels.turn_maps(maps, *args)
    np.testing.assert_array_equal(got, _turned_ref(maps, *args))
    assert got.dtype == np.float32 and (got == 0).any() and (got == 1).any()


def test_integral_images_are_the_exact_padded_running_sums(rng):
    """For each map, the sum over every top-left block of the map padded by ``pad`` zeros,
    exact (a float64 ``cumsum`` of the same multiples of 1/8)."""
    maps = _maps(rng, 3, (37, 52))
    pad = 5
    got = kernels.integrals(maps, pad)
    ref = np.zeros((3, 37 + 2 * pad + 1, 52 + 2 * pad + 1))
    ref[:, pad + 1 : pad + 38, pad + 1 : pad + 53] = maps
    ref = ref.cumsum(1).cumsum(2)
    assert got.dtype == np.float32 and got.shape == ref.shape
    np.testing.assert_array_equal(got, ref)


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
    It, Iv, Ie, Ii = (kernels.integrals(m[None], pad)[0] for m in (top, valid, edge, view))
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
