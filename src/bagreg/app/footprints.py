"""Touching cartons told apart by their footprints on a height map of the support plane.

Touching cartons from above are one surface: no cluster, no plane, no seam separates them;
what does is the shallow dip where two cartons' rounded edges meet, and the carton's known
size. So, in the support plane's frame (``support.SupportPlane``):

1. ``height_map``: the points' mean height per ``CELL`` (NaN where none fell), over the
   surface most of the cell's points lie on (a camera's flying pixels are no surface).
2. ``dip_mask``: valleys, cells more than ``DIP`` below the highest cell within
   ``DIP_RADIUS`` on both sides; ``top_mask``: per template and layer, the cells at that
   layer's top height (within ``support.top_band``) not in a valley: a carton's top face,
   less its rounded edges and the gaps.
3. ``coarse_candidates``: the top, valid and edge maps pooled to ``COARSE`` cells and turned
   to each yaw (``YAW_STEP`` apart over the footprint's symmetry); for every position at once
   (integral images, ``score_maps``) the score ``edge - FILL_WEIGHT * deficit``: ``edge`` the
   mean of the two lowest of the four strips just outside the sides (``STRIP`` wide),
   ``deficit`` the fraction of the core's (the footprint less ``CORE_MARGIN``) valid cells
   not on top. A carton scores ~0.2-0.6 (its sides lie on dips or drops); a rectangle astride
   two cartons, a quarter turn off, or on a flat slab has two sides on a flat top and scores
   ~0. Local maxima over ``COARSE_MIN_SCORE`` are the candidates (``instances_search`` refines,
   re-scores with ``score_at`` and keeps them greedily).

Nothing is tuned per scene: the cell, strip and dip sizes are physical (millimetres of a
carton's edge and a RealSense-class camera's noise at 1-3 m) and the two thresholds were
frozen on the synthetic pallets of seeds 0-2 (``bagreg.data.cartons``, docs/cartons.md).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bagreg.app import kernels

#: height-map cell (metres); the coarse search runs on cells ``COARSE`` times as wide
CELL, COARSE = 0.005, 2
#: a cell more than this below the highest cell within ``DIP_RADIUS`` is in a dip (a gap or
#: rounded edge between cartons), metres: three to four times the per-cell noise at 2 m
DIP, DIP_RADIUS = 0.008, 0.025
#: a dip is a valley between packages only where it runs at least this far (metres)
DIP_MIN_LENGTH = 0.04
#: the core of a footprint (what must be top) is the footprint shrunk by this, metres
CORE_MARGIN = 0.01
#: two footprints overlap when they do shrunk by this each (metres): found cartons a degree
#: or two off their true yaw, touching, overlap at a corner by a centimetre or so
OVERLAP_SHRINK = 0.025
#: each side's strip reaches this far outside the side, metres
STRIP = 0.01
#: each percent of the core's valid cells that are not top costs this many percent of score
FILL_WEIGHT = 3.0
#: yaw step of the coarse search, degrees; the refinement goes to 0.25 degrees
YAW_STEP = 5.0
#: a coarse candidate must score at least this, and a refined one (``score_at``) at least
#: the second; frozen on seeds 0-2 of the synthetic pallets: there the lowest coarse score of
#: a true carton was 0.22 and the highest on a flat slab 0.10; refined, 0.18 and 0.03
COARSE_MIN_SCORE, MIN_SCORE = 0.1, 0.1
#: ... and have at least this fraction of its core's cells valid
MIN_VALID = 0.7
#: an invalid cell within this many cells of a valid one was in sight (a dropout or a
#: shadow at a gap: half the evidence of an edge); beyond it, unseen (no evidence)
SEEN_RADIUS = 2
#: a footprint cut by the frame's border is scored on its part in view (``View``) when at
#: least this fraction of its core is in view (a package counts as visible in the reports
#: from half its top in view, and the core is the footprint less ``CORE_MARGIN``) ...
MIN_IN_VIEW = 0.4
#: the view is taken as ending this far (metres) inside the frame's border: a cell astride
#: it is partly unseen, and a stereo camera's outermost columns are smeared (the valley
#: between two cartons fades there: seed 17 of the stereo carton scenes)
VIEW_BORDER = 0.015
#: ... on the sides with at least this much of their length in view (metres; a side mostly
#: beyond the border still says where the footprint is wrong), at least two of them
SIDE_IN_VIEW = 0.04


class HeightMap(NamedTuple):
    """Mean height per cell over the support plane.

    Attributes:
        height: ``(R, C)`` metres, NaN in cells no point fell in; row ``i`` is y, column ``j``
            is x: cell ``(i, j)`` spans ``origin + cell * ([j, j+1], [i, i+1])``.
        origin: ``(2,)`` support-frame ``(x, y)`` of the grid's corner.
        cell: cell size, metres.
    """

    height: np.ndarray
    origin: np.ndarray
    cell: float

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """``(N, 2)`` integer ``(row, col)`` of support-frame points ``(N, 2)``."""
        # column by column: NumPy's loops over a length-2 last axis are ~10x slower here
        out = np.empty((len(xy), 2), dtype=np.int64)
        out[:, 0] = np.floor((xy[:, 1] - self.origin[1]) / self.cell)
        out[:, 1] = np.floor((xy[:, 0] - self.origin[0]) / self.cell)
        return out


class Footprint(NamedTuple):
    """A package type's footprint for the search: a ``length x width`` rectangle (x along the
    length) whose top stands ``height`` above its bottom; ``turns`` is how far it must be
    turned to look like itself again (180 degrees, or 90 when square)."""

    length: float
    width: float
    height: float
    turns: float = 180.0


class Candidate(NamedTuple):
    """A footprint found on the height map (support frame).

    Attributes:
        template: index of its ``Footprint`` in the list searched.
        x, y: its centre, metres; yaw: its x axis's angle from the support frame's x, radians.
        z_top: its top's height over its centre, metres.
        layer: 1 on the support plane, 2 on one carton of its kind, ...
        score: its score (``score_maps``; ``score_at`` once refined).
        slope: ``(dz/dx, dz/dy)`` of its top's plane (a carton that leans; 0 until refined).
    """

    template: int
    x: float
    y: float
    yaw: float
    z_top: float
    layer: int
    score: float
    slope: tuple[float, float] = (0.0, 0.0)

    def top_height(self, xy: np.ndarray) -> np.ndarray:
        """``(N,)`` the height of its top's plane over support-frame points ``(N, 2)``."""
        sx, sy = self.slope
        return self.z_top + ((xy[:, 0] - self.x) * sx + (xy[:, 1] - self.y) * sy)

    def resting_top(self, fp: Footprint) -> float:
        """The height its top's centre has when, leaning at its ``slope``, it rests on its
        lowest edge or corner on its layer's floor (``layer - 1`` cartons of ``fp`` high):
        ``H n_z + L/2 |u_z| + W/2 |v_z|`` over that floor (``n``: the top's normal, ``u``,
        ``v``: its length and width axes)."""
        sx, sy = self.slope
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        gu, gv = sx * c + sy * s, -sx * s + sy * c  # the top's rise along its length, width
        n_z = 1.0 / np.sqrt(1.0 + sx * sx + sy * sy)
        u_z, v_z = gu / np.sqrt(1.0 + gu * gu), gv / np.sqrt(1.0 + gv * gv)
        lean = fp.height * n_z + 0.5 * (fp.length * abs(u_z) + fp.width * abs(v_z))
        return float((self.layer - 1) * fp.height + lean)

    def contains(self, xy: np.ndarray, fp: Footprint, margin: float = 0.0) -> np.ndarray:
        """``(N,)`` bool: which support-frame points ``(N, 2)`` lie in its footprint grown by
        ``margin``."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        dx, dy = xy[:, 0] - self.x, xy[:, 1] - self.y  # by column, as ``HeightMap.cell_of``
        u, v = dx * c + dy * s, dy * c - dx * s
        return (np.abs(u) <= fp.length / 2 + margin) & (np.abs(v) <= fp.width / 2 + margin)


class View(NamedTuple):
    """What the camera saw: the bounds of its rays' ``x/z`` and ``y/z`` (camera frame) over
    the frame's points (a pinhole frame's rays fill a rectangle of them), and the support
    frame's pose in the camera frame. A package cut by the frame's border is scored on its
    part in view: its top beyond the border, and the strips there, say nothing."""

    bounds: tuple[float, float, float, float]  # x/z min, max, y/z min, max
    T_camera_support: np.ndarray

    def sees(self, xyz: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """``(N,)`` bool: which support-frame points ``(N, 3)`` lie in view, at least
        ``margin`` metres (at their depth) inside its border."""
        T = self.T_camera_support
        pc = xyz @ T[:3, :3].T + T[:3, 3]
        z = pc[:, 2]
        ok = z > 1e-6
        zs = np.where(ok, z, 1.0)
        u, v, m = pc[:, 0] / zs, pc[:, 1] / zs, margin / zs
        u0, u1, v0, v1 = self.bounds
        return ok & (u >= u0 + m) & (u <= u1 - m) & (v >= v0 + m) & (v <= v1 - m)

    def map(self, hm: HeightMap, height: float) -> np.ndarray:
        """``(R, C)`` bool: the cells of ``hm`` whose centres, ``height`` over the support
        plane, lie in view ``VIEW_BORDER`` inside its border."""
        r, c = hm.height.shape
        j, i = np.meshgrid(np.arange(c), np.arange(r))
        xy = hm.origin + (np.stack([j.ravel(), i.ravel()], axis=1) + 0.5) * hm.cell
        xyz = np.column_stack([xy, np.full(len(xy), height)])
        return self.sees(xyz, VIEW_BORDER).reshape(r, c)


def view_of(points: np.ndarray, T_camera_support: np.ndarray) -> View | None:
    """The ``View`` of a frame's camera-frame points ``(N, 3)`` (``None`` when none lies in
    front of the camera)."""
    z = points[:, 2]
    front = z > 1e-6
    if not front.any():
        return None
    u, v = points[front, 0] / z[front], points[front, 1] / z[front]
    bounds = (float(u.min()), float(u.max()), float(v.min()), float(v.max()))
    return View(bounds, np.asarray(T_camera_support, np.float64))


def height_map(points: np.ndarray, cell: float = CELL, tol: float | None = None) -> HeightMap:
    """The ``HeightMap`` of support-frame points ``(N, 3)`` (z = height over the plane).

    ``tol``: each cell's height is that of the surface most of its points lie on: its points
    in height order are split where two are more than ``tol`` apart, and a group that holds
    more than half of them gives the mean (else all do). A depth camera's flying pixels
    on a carton's edge lie along their rays between the top and what is behind it, so seen
    from above they fall inside the top's outline, spread in height: under a mean they pull
    the top's last 1-2 cm down into what looks like a dip. ``None``: the mean of all."""
    # by column: NumPy's reductions over a length-2 last axis are ~10x slower here
    x, y = points[:, 0], points[:, 1]
    lo = np.array([x.min(), y.min()])
    span = np.array([y.max() - lo[1], x.max() - lo[0]])  # rows, cols
    shape = (np.floor(span / cell).astype(np.int64) + 1).tolist()
    hm = HeightMap(np.empty(shape), lo, cell)
    rc = hm.cell_of(points[:, :2])
    flat = rc[:, 0] * shape[1] + rc[:, 1]
    size = shape[0] * shape[1]
    z = points[:, 2]
    if tol is not None and len(z) > 1:
        # in cell order, and in height order within a cell (one float key sorts both)
        zmin, span = z.min(), np.ptp(z) * (1.0 + 1e-9) + 1e-12
        order = np.argsort(flat + (z - zmin) / span)
        flat, z = flat[order], z[order]
        new = np.ones(len(z), dtype=bool)  # a group starts at a new cell or after a gap
        new[1:] = (flat[1:] != flat[:-1]) | (np.diff(z) > tol)
        first = np.flatnonzero(new)
        count = np.diff(np.append(first, len(z)))
        gsum = np.add.reduceat(z, first)
        gcell = flat[first]  # non-decreasing
        starts = np.flatnonzero(np.append(True, gcell[1:] != gcell[:-1]))
        ends = np.append(starts, len(gcell))
        n_cell = np.add.reduceat(count, starts)
        h = np.full(size, np.nan)
        h[gcell[starts]] = np.add.reduceat(gsum, starts) / n_cell  # the mean of all ...
        # ... or of the group that holds most of the cell's points
        most = np.repeat(n_cell, np.diff(ends))
        major = count > 0.5 * most
        h[gcell[major]] = gsum[major] / count[major]
        return hm._replace(height=h.reshape(shape))
    n = np.bincount(flat, minlength=size)
    s = np.bincount(flat, z, minlength=size)
    with np.errstate(invalid="ignore", divide="ignore"):
        h = np.where(n > 0, s / np.maximum(n, 1), np.nan)
    return hm._replace(height=h.reshape(shape))


def _shift(a: np.ndarray, k: int, axis: int, fill: float = -1.0) -> np.ndarray:
    """``a`` moved by ``k`` cells along ``axis`` (``out[i] = a[i - k]``), ``fill`` where new."""
    out = np.full_like(a, fill)
    src = [slice(None)] * a.ndim
    dst = [slice(None)] * a.ndim
    if k >= 0:
        src[axis], dst[axis] = slice(0, a.shape[axis] - k), slice(k, None)
    else:
        src[axis], dst[axis] = slice(-k, None), slice(0, a.shape[axis] + k)
    out[tuple(dst)] = a[tuple(src)]
    return out


def dip_mask(hm: HeightMap) -> np.ndarray:
    """``(R, C)`` bool: valid cells in a valley: more than ``DIP`` below the highest cell
    within ``DIP_RADIUS`` on both sides, along the rows or along the columns (the sides'
    heights a 3-cell mean along that line, so noisy cells do not raise them, nor a step
    beside the line). A step down to a lower carton is no valley: the lower carton's top
    stays whole up to the step."""
    from scipy import ndimage

    valid = np.isfinite(hm.height)
    h0 = np.where(valid, hm.height, 0.0)
    r = max(1, round(DIP_RADIUS / hm.cell))
    dip = np.zeros(hm.height.shape, dtype=bool)
    for axis in (0, 1):
        n = ndimage.uniform_filter1d(valid.astype(float), 3, axis=axis, mode="constant")
        sm = ndimage.uniform_filter1d(h0, 3, axis=axis, mode="constant")
        smooth = np.where(n > 0, sm / np.maximum(n, 1e-9), -1.0)
        # the highest within r cells before and after each cell: a centred running maximum
        # (over [i - r//2, i + (r-1)//2]) shifted so its window ends before / starts after i
        m = ndimage.maximum_filter1d(smooth, r, axis=axis, mode="constant", cval=-1.0)
        before = _shift(m, 1 + (r - 1) // 2, axis)
        after = _shift(m, -(1 + r // 2), axis)
        dip |= np.minimum(before, after) - h0 > DIP
    return _long_only(valid & dip, max(2, round(DIP_MIN_LENGTH / hm.cell)))


def _long_only(dip: np.ndarray, cells: int) -> np.ndarray:
    """``dip`` without its pieces whose bounding box is under ``cells`` long both ways: the
    valley between two cartons runs along their sides, while a stereo camera's spatially
    correlated noise dents a flat top in blobs a centimetre or two across."""
    from scipy import ndimage

    lab, n = ndimage.label(dip, structure=np.ones((3, 3), dtype=bool))
    if n == 0:
        return dip
    boxes = ndimage.find_objects(lab)
    keep = np.zeros(n + 1, dtype=bool)
    for k, (rs, cs) in enumerate(boxes, start=1):
        keep[k] = max(rs.stop - rs.start, cs.stop - cs.start) >= cells
    return keep[lab]


def fill_holes(
    hm: HeightMap,
    band: float,
    max_area: float,
    min_area: float = 0.0,
    outside: np.ndarray | None = None,
) -> HeightMap:
    """``hm`` with its enclosed holes filled: each connected group of empty cells that does not
    reach the map's border, covers ``min_area`` to ``max_area`` square metres and whose ring of
    bordering cells is one surface (no cell of it in a dip, every one within ``band`` of the
    ring's median height) gets that median height. A depth camera returns nothing from a dark
    label on a carton's top (a stereo camera's projector pattern is absorbed): a hole in the
    top that no footprint's core is valid enough over. A hole where the top meets a drop or a
    dip has a ring of two heights and stays empty, as does one open to the map's border.
    ``min_area`` leaves the scattered empty cells of a sparse or noisy frame as they are: they
    cost a core little of its valid cells, and filled they move the top cells' centroid the
    refinement starts from.

    ``outside``: ``(R, C)`` bool, the cells out of the camera's view (at some top's height).
    Then only the holes that run into them are filled, enclosed by the valid cells and the
    view's border: a label on a carton cut by the frame's border, its hole open to the part
    out of view (its ring is the valid cells beside it)."""
    from scipy import ndimage

    empty = ~np.isfinite(hm.height)
    if outside is not None:
        empty &= ~outside
    if not empty.any():
        return hm
    lab, n = ndimage.label(empty)
    area = np.bincount(lab.ravel(), minlength=n + 1) * hm.cell**2
    edge = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
    keep = (area >= min_area) & (area <= max_area)
    if outside is not None:  # those open to the part out of view, only
        keep &= np.isin(np.arange(n + 1), lab[ndimage.binary_dilation(outside) & empty])
    keep[0] = False
    keep[edge] = False
    if not keep.any():
        return hm
    valid = ~np.isnan(hm.height)
    flat = []  # (window, hole, ring, height) of the holes whose ring is within the band
    for k, (rs, cs) in enumerate(ndimage.find_objects(lab), start=1):
        if not keep[k]:
            continue
        # the window one cell wider all round holds the hole's ring (it reaches no border)
        rs, cs = slice(rs.start - 1, rs.stop + 1), slice(cs.start - 1, cs.stop + 1)
        hole = lab[rs, cs] == k
        ring = ndimage.binary_dilation(hole) & ~hole & valid[rs, cs]
        if not ring.any():
            continue
        h = hm.height[rs, cs][ring]
        mid = float(np.median(h))
        if np.abs(h - mid).max() <= band:
            flat.append(((rs, cs), hole, ring, mid))
    if not flat:
        return hm
    dips = dip_mask(hm)  # only now: the valleys cost more than the rest (7 of 11 ms)
    height = hm.height.copy()
    for w, hole, ring, mid in flat:
        if not dips[w][ring].any():
            height[w][hole] = mid
    return hm._replace(height=height)


def top_mask(hm: HeightMap, top: float, band: float, dips: np.ndarray) -> np.ndarray:
    """``(R, C)`` bool: cells within ``band`` of height ``top`` and not in a dip."""
    with np.errstate(invalid="ignore"):
        return (np.abs(hm.height - top) <= band) & ~dips


def _turned(
    maps: np.ndarray, yaw: float, size: int, pad: int
) -> tuple[int, int, float, float, float, float, np.ndarray]:
    """The grid ``maps`` ``(K, R, C)`` are turned onto (``kernels.turned_integrals``, nearest
    cell): its columns run along ``yaw`` and its rows along ``yaw + 90``; it is the part,
    ``pad`` cells wider all round, of a ``size x size`` grid centred on the maps' centre that
    holds the turned maps. Returns its ``rows, cols``, the cosine and sine of ``yaw``, the
    offsets of the map cell its cell ``(0, 0)`` samples, and the ``(2, 3)`` affine taking
    ``(row, col, 1)`` of it to ``(row, col)`` of ``maps``. (Nearest, not bilinear: the maps
    are already 2x2 averages.)"""
    c, s = np.cos(yaw), np.sin(yaw)
    M = np.array([[c, s], [-s, c]])  # (r, c') -> (i, j): i = c r + s c', j = -s r + c c'
    centre_in = (np.array(maps.shape[1:]) - 1) / 2
    offset = centre_in - M @ (np.full(2, (size - 1) / 2))
    # the maps' corners on the grid (M is a rotation: its inverse is its transpose)
    corners = np.array(
        [[i, j] for i in (-0.5, maps.shape[1] - 0.5) for j in (-0.5, maps.shape[2] - 0.5)]
    )
    on_grid = (corners - offset) @ M
    lo = np.clip(np.floor(on_grid.min(axis=0)).astype(int) - pad, 0, size)
    hi = np.clip(np.ceil(on_grid.max(axis=0)).astype(int) + 1 + pad, 0, size)
    offset = offset + M @ lo
    rows, cols = (int(n) for n in hi - lo)
    A = np.concatenate([M, offset[:, None]], axis=1)
    return rows, cols, float(c), float(s), float(offset[0]), float(offset[1]), A


def _pad(fp: Footprint, cell: float) -> int:
    """The cells a map is padded by for ``score_maps``' box sums of footprint ``fp``."""
    return round(fp.length / cell) // 2 + max(1, round(STRIP / cell)) + 1


def score_maps(
    It: np.ndarray,
    Iv: np.ndarray,
    Ie: np.ndarray,
    Ii: np.ndarray | None,
    pad: int,
    shape: tuple[int, int],
    fp: Footprint,
    cell: float,
    floor: float = -np.inf,
) -> np.ndarray:
    """``shape`` float32: the score ``edge - FILL_WEIGHT * deficit`` of the axis-aligned
    footprint (length along columns) indexed by each cell ``(r, c)`` (``coarse_candidates``
    says where its centre lies), from the integral images (``kernels.turned_integrals``,
    padded by at least ``_pad(fp, cell)``: more adds only zeros) of float ``top``, ``valid``
    and ``edge`` maps of that ``shape`` (fractions of a cell: ``edge`` is 1 on a valid cell
    not on top, 1/2 on an invalid one within sight of valid ones, 0 on top or unseen).
    ``edge``: the mean of the two lowest of the four strips' just outside the sides;
    ``deficit``: the fraction of the core's valid cells not on top. ``-inf`` where too little
    of the core is valid.

    ``Ii``: the integral image of the fraction of each cell in the camera's view (``View.map``;
    ``edge`` must be 0 outside it), or ``None``. A footprint cut by the border is then scored on
    its part in view: valid over ``MIN_VALID`` of its core in view (and ``MIN_IN_VIEW`` of its
    core in view), each strip's edge over its cells in view, the strips with less than
    ``SIDE_IN_VIEW`` of their length in view left out (at least two must be left).

    ``floor``: a cell that cannot score that much (its core's top too small a fraction of its
    valid cells) is left at ``-inf`` unscored."""
    core, sides, areas, consts = _score_geometry(fp, cell, Ii is not None, floor)
    return kernels.score_map(
        It,
        Iv,
        Ie,
        It if Ii is None else Ii,
        Ii is not None,
        pad,
        *shape,
        core,
        sides,
        areas,
        consts,
    )


def _score_geometry(
    fp: Footprint, cell: float, with_view: bool, floor: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``kernels.score_map``'s ``core``, ``sides``, ``areas`` and ``consts`` for footprint
    ``fp`` on cells of ``cell`` (``score_maps``)."""
    L, W = round(fp.length / cell), round(fp.width / cell)
    m, w = round(CORE_MARGIN / cell), max(1, round(STRIP / cell))
    lr, lc = -(W // 2), -(L // 2)  # the footprint spans rows [r + lr, r + lr + W), cols ...
    core = np.array([lr + m, lr + W - m, lc + m, lc + L - m])
    core_area = (W - 2 * m) * (L - 2 * m)
    sides = np.array(  # strips just outside each side: rows, then columns
        [
            [lr - w, lr, lc, lc + L],
            [lr + W, lr + W + w, lc, lc + L],
            [lr, lr + W, lc - w, lc],
            [lr, lr + W, lc + L, lc + L + w],
        ]
    )
    areas = ((sides[:, 1] - sides[:, 0]) * (sides[:, 3] - sides[:, 2])).astype(np.float32)
    # the thresholds rounded to float32, as NumPy compares a Python float with a float32 map
    f32 = np.float32
    if not with_view:
        consts = [f32(MIN_VALID * core_area), f32(0.0), f32(0.0), f32(FILL_WEIGHT)]
    else:
        consts = [f32(MIN_VALID), f32(MIN_IN_VIEW * core_area), f32(SIDE_IN_VIEW / cell * w)]
        consts.append(f32(FILL_WEIGHT))
    consts.append(f32(floor))
    return core, sides, areas, np.array(consts, dtype=np.float32)


def _across(fp: Footprint) -> Footprint:
    """``fp`` turned a quarter: its width along the map's columns, its length along the rows."""
    return fp._replace(length=fp.width, width=fp.length)


def _pool(m: np.ndarray, k: int) -> np.ndarray:
    """``m`` ``(R, C)`` averaged over ``k x k`` blocks (padded with zeros to whole blocks)."""
    return kernels.pool(np.ascontiguousarray(m, dtype=np.float32), k)


class _Coarse(NamedTuple):
    """Local maxima of the coarse scores, as flat arrays (support frame)."""

    score: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray


def coarse_candidates(
    tops: list[np.ndarray],
    valid: np.ndarray,
    hm: HeightMap,
    fps: list[Footprint],
    workers: int = 1,
    views: list[np.ndarray] | None = None,
) -> list[_Coarse]:
    """For each top mask and its footprint, the local maxima over ``MIN_SCORE`` of the coarse
    score over positions and yaws (``YAW_STEP`` apart over the footprint's turn). The maps
    are turned together, once per yaw over a quarter turn (a footprint a quarter turn further
    is its width x length footprint on the same maps, scored as well where the footprint must
    turn a half); the yaws run on ``workers`` threads. ``views``: for
    each top mask, the cells in the camera's view at its height (``View.map``), or ``None``
    (everything in view)."""
    from scipy import ndimage

    seen = ndimage.binary_dilation(valid, iterations=SEEN_RADIUS)
    half_seen = 0.5 * (seen.astype(np.float32) + valid)
    maps = [_pool(valid, COARSE)]
    per = 2 if views is None else 3  # maps per top: top, edge (see ``score_maps``), view
    for k, top in enumerate(tops):
        if views is None:
            maps += [_pool(top, COARSE), _pool(half_seen - top, COARSE)]
        else:
            maps += [
                _pool(top, COARSE),
                _pool((half_seen - top) * views[k], COARSE),
                _pool(views[k], COARSE),
            ]
    maps = np.stack(maps).astype(np.float32)
    cell = COARSE * hm.cell
    # only where top cells are, and a footprint around them, can a footprint score
    rows, cols = np.nonzero(maps[1::per].max(axis=0) > 0)
    empty = _Coarse(*(np.zeros(0) for _ in range(4)))
    if len(rows) == 0:
        return [empty for _ in tops]
    grow = int(np.ceil(max(np.hypot(f.length, f.width) for f in fps) / 2 / cell)) + 2
    r0, c0 = max(rows.min() - grow, 0), max(cols.min() - grow, 0)
    maps = maps[:, r0 : rows.max() + grow + 1, c0 : cols.max() + grow + 1]
    size = int(np.ceil(np.hypot(*maps.shape[1:]))) + 2

    # a footprint turned a quarter is its width x length footprint unturned: the maps are
    # turned over a quarter turn only, and a footprint that must turn a half is scored both
    # ways round on each
    pad = max(_pad(f, cell) for fp in fps for f in (fp, _across(fp)))

    # what each footprint, and each way round, is scored with: the same at every yaw
    specs = []  # (template, turn, footprint scored)
    for k, fp in enumerate(fps):
        for turn in (0, 1) if fp.turns > 90.0 else (0,):
            specs.append((k, turn, _across(fp) if turn else fp))
    geometry = [_score_geometry(f, cell, views is not None, COARSE_MIN_SCORE) for _, _, f in specs]
    cores, sides, areas, consts = (np.stack(g) for g in zip(*geometry, strict=True))
    ats = np.array([per * k + 1 for k, _, _ in specs])  # each one's top map
    nms = np.array([max(3, round(0.25 * fps[k].width / cell) | 1) for k, _, _ in specs])
    # each footprint's centre relative to the cell it is indexed by (``score_maps``)
    L = np.array([round(f.length / cell) for _, _, f in specs])
    W = np.array([round(f.width / cell) for _, _, f in specs])
    dr, dc = (-(W // 2) + W / 2 - 0.5).tolist(), (-(L // 2) + L / 2 - 0.5).tolist()

    def one_yaw(deg: float) -> list[tuple]:
        *grid, A = _turned(maps, np.radians(deg), size, pad)
        # every map's integral image once for all the footprints, each footprint's score
        # and its maxima, in one compiled call
        score, r, c, which = kernels.coarse_maxima(
            maps, *grid, pad, ats, views is not None, cores, sides, areas, consts, nms
        )
        got: list[list] = [[] for _ in fps]
        for j, (k, turn, _) in enumerate(specs):
            at = which == j
            rj, cj = r[at], c[at]
            ij = A @ np.stack([rj + dr[j], cj + dc[j], np.ones(len(rj))])  # coarse (row, col)
            x = hm.origin[0] + (ij[1] + c0 + 0.5) * cell
            y = hm.origin[1] + (ij[0] + r0 + 0.5) * cell
            got[k].append((score[at], x, y, np.full(len(rj), np.radians(deg + 90.0 * turn))))
        return [tuple(np.concatenate(a) for a in zip(*g, strict=True)) for g in got]

    yaws = np.arange(0.0, 90.0, YAW_STEP)  # degrees
    if workers > 1:  # NumPy's and SciPy's array work runs outside the GIL
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(workers, thread_name_prefix="bagreg-footprints") as pool:
            per_yaw = list(pool.map(one_yaw, yaws))
    else:
        per_yaw = [one_yaw(y) for y in yaws]
    out: list[list] = [[g[k] for g in per_yaw] for k in range(len(tops))]
    return [
        _Coarse(*(np.concatenate(a) for a in zip(*o, strict=True))) if o else empty for o in out
    ]
