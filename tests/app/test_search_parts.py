"""The search's small parts (``instances_search``) against direct, slow versions of what they
compute: they read windows, boxes and chunks of the maps for speed, and must give the same
answers as over the whole map at once."""

import numpy as np
import pytest

from bagreg.app.footprints import STRIP, Footprint, HeightMap
from bagreg.app.instances_search import (
    _cell_centres,
    _core_uv,
    _free_fills,
    _strip_uv,
    _view_samples,
    fit_yaw,
    regions_of,
    window,
)
from bagreg.app.kernels import fill_holes

CELL = 0.005


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def _blobs(rng, shape=(120, 150)) -> np.ndarray:
    """A mask of a few dozen rectangles scattered over a map."""
    m = np.zeros(shape, dtype=bool)
    for _ in range(40):
        r, c = rng.integers(0, shape[0]), rng.integers(0, shape[1])
        m[r : r + rng.integers(1, 25), c : c + rng.integers(1, 25)] = True
    return m


def test_region_cells_are_its_cells_in_row_major_order(rng):
    reg = regions_of(_blobs(rng))
    assert len(reg.boxes) == len(reg.sizes) - 1 > 3
    for label in range(1, len(reg.sizes)):
        direct = np.argwhere(reg.labels == label)
        np.testing.assert_array_equal(reg.cells(label), direct)
        assert reg.sizes[label] == len(direct)


def test_top_cells_rows_hold_every_cell_within_reach(rng):
    hm = HeightMap(np.zeros((120, 150)), np.array([-0.31, 0.27]), CELL)
    mask = _blobs(rng)
    cells = _cell_centres(hm, mask)
    i, j = np.nonzero(mask)
    np.testing.assert_array_equal(cells.x, hm.origin[0] + (j + 0.5) * CELL)
    np.testing.assert_array_equal(cells.y, hm.origin[1] + (i + 0.5) * CELL)
    for x, y, reach in [(0.0, 0.5, 0.1), (-0.31, 0.27, 0.05), (0.3, 0.9, 0.2), (5.0, 5.0, 0.1)]:
        lo, hi = cells.rows(hm, y, reach)
        near = np.flatnonzero(np.hypot(cells.x - x, cells.y - y) <= reach)
        assert ((near >= lo) & (near < hi)).all()
        assert hi - lo <= len(cells.x)
    lo, hi = cells.rows(hm, 0.5, 0.05)
    assert 0 < hi - lo < len(cells.x) / 2  # a few rows only


def test_window_centres_are_its_cells_centres():
    hm = HeightMap(np.zeros((60, 80)), np.array([0.1, -0.2]), CELL)
    w = window(hm, 0.2, -0.1, 0.04)
    rows, cols = w.index
    i, j = np.mgrid[rows, cols]
    np.testing.assert_array_equal(w.xy[:, 0], 0.1 + (j.ravel() + 0.5) * CELL)
    np.testing.assert_array_equal(w.xy[:, 1], -0.2 + (i.ravel() + 0.5) * CELL)
    assert w.shape == i.shape
    assert window(hm, 9.0, 9.0, 0.04).xy.shape == (0, 2)  # off the map


def test_fit_yaw_is_the_yaw_that_holds_the_most_cells(rng):
    """Counted in chunks of cells; the same yaw as counting all the cells at once."""
    fp = Footprint(0.4, 0.3, 0.2)
    for yaw in np.radians([0.0, 33.0, 71.0, 128.0]):
        c, s = np.cos(yaw), np.sin(yaw)
        uv = rng.uniform(-1, 1, (3000, 2)) * [fp.length / 2, fp.width / 2]
        xy = uv @ np.array([[c, s], [-s, c]])
        got = fit_yaw(xy, fp, yaw + np.radians(8.0), 20.0)
        assert abs(np.degrees(got - yaw)) < 0.5
    # a region larger than the chunk, against a direct count at the coarse steps
    xy = rng.uniform(-0.25, 0.25, (2000, 2))
    ring = xy[np.hypot(xy[:, 0], xy[:, 1]) > fp.width / 2]
    yaws = np.radians(np.arange(-10.0, 10.5, 1.0))
    u = ring[:, :1] * np.cos(yaws) + ring[:, 1:] * np.sin(yaws)
    v = -ring[:, :1] * np.sin(yaws) + ring[:, 1:] * np.cos(yaws)
    count = ((np.abs(u) <= fp.length / 2) & (np.abs(v) <= fp.width / 2)).sum(axis=0)
    best = np.degrees(yaws[np.flatnonzero(count == count.max())])
    got = np.degrees(fit_yaw(xy, fp, 0.0, 10.0))
    assert best.min() - 1.0 <= got <= best.max() + 1.0


def test_free_fills_are_the_fraction_of_free_core_cells(rng):
    hm = HeightMap(np.zeros((150, 180)), np.array([0.0, 0.0]), CELL)
    free = _blobs(rng, (150, 180))
    fp = Footprint(0.3, 0.2, 0.2)
    x, y, yaw = np.array([0.4, 0.05, 0.8]), np.array([0.35, 0.02, 0.7]), np.radians([0, 30, 95])
    got = _free_fills(x, y, yaw, fp, hm, free)
    u, v = (a.ravel() for a in _core_uv(fp, CELL))
    for k in range(3):
        c, s = np.cos(yaw[k]), np.sin(yaw[k])
        col = np.floor((u * c - v * s + x[k]) / CELL).astype(int)
        row = np.floor((u * s + v * c + y[k]) / CELL).astype(int)
        on = (row >= 0) & (col >= 0) & (row < 150) & (col < 180)
        direct = np.zeros(len(u))
        direct[on] = free[row[on], col[on]]
        assert got[k] == direct.mean()
    assert 0.0 < got[1] < 1.0  # the second pose runs off the map's corner


def test_core_grid_is_shared_and_read_only():
    u, v = _core_uv(Footprint(0.4, 0.3, 0.2), CELL)
    assert _core_uv(Footprint(0.4, 0.3, 0.2), CELL)[0] is u
    with pytest.raises(ValueError):
        u[0, 0] = 1.0
    assert u.shape == v.shape == (56, 76)


def test_fill_holes_fills_as_scipy_does(rng):
    from scipy import ndimage

    for _ in range(200):
        shape = tuple(rng.integers(1, 40, 2))
        m = rng.random(shape) < rng.uniform(0.2, 0.9)
        np.testing.assert_array_equal(fill_holes(m), ndimage.binary_fill_holes(m))
    ring = np.zeros((7, 7), dtype=bool)
    ring[1:6, 1:6] = True
    ring[2:5, 2:5] = False
    assert fill_holes(ring)[1:6, 1:6].all() and fill_holes(ring).sum() == 25
    assert not fill_holes(np.zeros((3, 4), dtype=bool)).any()
    assert fill_holes(np.ones((3, 4), dtype=bool)).all()


def test_strips_lie_just_outside_each_side():
    fp = Footprint(0.4, 0.3, 0.2)
    (u0, v0), (u1, v1), (u2, v2), (u3, v3) = _strip_uv(fp, CELL)
    assert np.ptp(u2) > 0.39 and np.ptp(v3) > 0.29
    assert (v0 < -0.15).all() and (v0 > -0.15 - STRIP).all() and np.ptp(u0) > 0.39
    assert (u1 < -0.2).all() and (u1 > -0.2 - STRIP).all() and np.ptp(v1) > 0.29
    assert (v2 > 0.15).all() and (v2 < 0.15 + STRIP).all()
    assert (u3 > 0.2).all() and (u3 < 0.2 + STRIP).all()
    assert _strip_uv(fp, CELL) is _strip_uv(fp, CELL)
    with pytest.raises(ValueError):
        u0[0, 0] = 0.0
    u, v = _view_samples(0.4, 0.3)
    assert len(u) == 81 and u.min() == -0.2 and v.max() == 0.15


def test_free_fills_under_a_floor_are_under_it(rng):
    """With a floor, the poses that reach it keep their fractions, the others fall under it."""
    hm = HeightMap(np.zeros((150, 180)), np.array([0.0, 0.0]), CELL)
    free = _blobs(rng, (150, 180))
    fp = Footprint(0.3, 0.2, 0.2)
    x, y = rng.uniform(0, 0.9, 300), rng.uniform(0, 0.75, 300)
    yaw = rng.uniform(0, np.pi, 300)
    full = _free_fills(x, y, yaw, fp, hm, free)
    floor = np.quantile(full, 0.7)
    cut = _free_fills(x, y, yaw, fp, hm, free, floor)
    high = full >= floor
    assert 10 < high.sum() < 290 and (cut != full).any()
    np.testing.assert_array_equal(cut[high], full[high])
    assert (cut[~high] < floor).all()
