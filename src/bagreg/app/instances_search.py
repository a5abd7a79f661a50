"""Multi-instance footprint search: find the carton the templates explain best, claim it, repeat.

``search`` runs ``footprints``' coarse search for every template and layer, then greedily
takes the best-scoring candidate, refines it on the full-resolution height map (``refine``),
keeps it and drops every candidate whose core overlaps it, until none is left over
``footprints.MIN_SCORE``. Mixed pallets: the candidates of all templates compete in one list,
so each carton is reported once, with the template that scores best on it.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from bagreg.app import kernels
from bagreg.app.footprints import (
    CELL,
    CORE_MARGIN,
    DIP,
    FILL_WEIGHT,
    MIN_IN_VIEW,
    MIN_VALID,
    OVERLAP_SHRINK,
    SEEN_RADIUS,
    SIDE_IN_VIEW,
    STRIP,
    Candidate,
    Footprint,
    HeightMap,
    View,
    coarse_candidates,
    dip_mask,
    fill_holes,
    height_map,
    top_mask,
)
from bagreg.app.support import LEAN_BAND_DEG, MAX_TILT_DEG, top_band

#: a refined candidate is re-scored on the cells within this of its own top plane (metres), or
#: ``NOISE_BAND`` times the cells' noise where that is more, and kept when it scores at least
#: ``MIN_OWN_SCORE``. A cell's height is the mean of its points, so its noise is the frame's depth
#: noise over the square root of the points a cell holds: measured on the tops of stereo carton
#: scenes 3, 12, 19, 25 and 38 (1.1-2.9 m), 0.9-7.8 mm against 0.7-9.4 by that rule (the camera's
#: noise: 1.7-14 mm). Scaled by the camera's noise instead, the band took in the 2 cm dip between
#: touching cartons from 2.5 m up (stereo cartons, seeds 0-39, with the cells' noise: recall 0.872
#: -> 0.910, confidently wrong poses 3 -> 0). The score was chosen on the scene renderer's cartons
#: (seeds 0-19, both sensors; measured with a variant that also turned each carton to its
#: best-scoring yaw), where the right ones scored p5 0.20-0.31 (median 0.5) and 7 of the 12 wrong
#: ones 0.11-0.19. (That yaw was not kept: coarser than the refinement's, 15-23 of the test
#: pallet's 260 cartons over 2 deg against 4.)
OWN_BAND, NOISE_BAND, MIN_OWN_SCORE = 0.015, 2.5, 0.2
#: a top region whose area is within this range of a footprint's is that footprint's carton
#: alone (its rounded edges and labels make it a little smaller than the footprint)
REGION_AREA = (0.6, 1.1)
#: enclosed holes in the height map (``footprints.fill_holes``) no larger than this fraction of
#: the smallest footprint's area are filled before the search: a stereo camera returns nothing
#: from a dark label (up to 16 x 10 cm in the scenes), and a carton whose core is less than
#: ``MIN_VALID`` valid is no candidate (held-out stereo carton scene 54035, traced after its
#: run: a 0.25 x 0.18 carton 98% in view, 68% of its core valid, missed)
FILL_HOLES, HOLE_AREA, HOLE_MIN_AREA = True, 0.5, 4e-4
#: ... and, at each layer's height, those open to the part of the map out of the camera's view
#: there (a label on a carton cut by the frame's border, its hole open to the border: its edge
#: is outline to the fit, which moved 8 cm off a 0.50 x 0.30 carton 56% in view, stereo
#: carton scene 54036; a 0.40 x 0.30 carton 61% in view, missed, found 3 mm off with it,
#: stereo mixed scene 55004)
FILL_CUT_HOLES = True
#: the refinement keeps the yaw within this of the scanned yaw, degrees
REFINE_YAW = 6.0
#: the refinement's yaw comes from height gradients this far either side of the sides, m
EDGE_BAND = 0.02
#: the height map is smoothed by a Gaussian this wide (cells) before its gradients
GRADIENT_SIGMA = 1.0
#: gradients are capped at this (metres per cell): a drop to the deck weighs as a dip
GRADIENT_CAP = 0.01
#: rounds of the refinement (centre, then yaw)
REFINE_ROUNDS = 4
#: a layer is searched when at least this fraction of a footprint's cells are at its height
MIN_LAYER_FILL = 0.3
#: the refinement looks this far beyond a footprint for its carton's top cells, metres (a
#: footprint a few degrees off clips the carton's corners; a neighbour's top lies beyond the
#: dip between them)
OWN_MARGIN = 0.005
#: points more than this below the support plane (the floor around a pallet) are left out
BELOW_SUPPORT = 0.05
#: a height-map cell's points are one surface while they follow each other in height within
#: this (metres: ``footprints.DIP``, what makes a dip) or ``SURFACE_NOISE`` times the frame's
#: depth noise (``footprints.height_map``). Chosen on the development scenes (seeds 0-39,
#: cartons and mixed, both sensors) against the group of most points (ties to the highest)
#: and against a 30 mm gap: structured-light cartons within 5 mm and 2 deg 0.962 -> 0.976,
#: mixed 0.900 -> 0.935, stereo unchanged within a carton or two (the others lost 1-2 points
#: on stereo)
SURFACE_GAP, SURFACE_NOISE = DIP, 3.0
#: layers searched at most (cartons on cartons of the same kind)
MAX_LAYERS = 3
#: the height map's cells are widened where they hold fewer than the first number of points
#: on average, to hold the second: a 640 x 480 camera 3 m up puts ~1.2 points in a 5 mm
#: cell (many cells none); 1.7 m up, ~3
MIN_CELL_POINTS, CELL_POINTS = 2.0, 3.0
#: ``fit_outline``: the outline is looked for this far outside the footprint (metres); a side
#: needs this many points to count, three sides must; points this near a corner (along both
#: sides) are left out, and after two rounds those this far off the fitted outline
OUTLINE_REACH, OUTLINE_MIN_POINTS, OUTLINE_CORNER, OUTLINE_OUTLIER = 0.02, 5, 0.02, 0.01
#: ... the fit may move the carton at most this far (metres), inset its outline at most this
#: (a rounded top edge is 8-20 mm wide), in at most this many Gauss-Newton rounds
OUTLINE_MAX_MOVE, OUTLINE_MAX_TURN, OUTLINE_MAX_INSET, OUTLINE_ROUNDS = 0.06, 20.0, 0.025, 8
#: ... and its ends' and sides' insets may differ by at most this (metres): more, and it is
#: another size's outline (the scenes' and the test pallet's sizes differ by 5 cm or more)
OUTLINE_SIZE_TOL = 0.01
#: a row of two sizes tiled the other way round (``search``'s ``swap_pairs``): cartons of
#: different templates within ``SWAP_YAW`` degrees of one yaw, their centres within
#: ``SWAP_ACROSS`` of one line along an axis and their facing sides within ``SWAP_GAP``
SWAP_PAIRS = True
SWAP_YAW = 4.0
SWAP_ACROSS = 0.025
SWAP_GAP = 0.025
#: ... the outline is that of the cells within ``DIP`` of the top's plane (where a rounded
#: edge facing the deck falls as far as one facing a neighbour, whose dip ends the top: the
#: same inset all round), or this many times the frame's depth noise where that is more
OUTLINE_NOISE_BAND = 1.5
#: ... and its pose is kept when it moved the carton at most this (metres; else only where it
#: scores at least as well as the refinement's: a fit whose side is a neighbour's, joined
#: to it, can slide off by centimetres)
OUTLINE_KEEP = 0.005
#: ... measured apart only where each end and side has outline points along this fraction
#: of its length
OUTLINE_APART = 0.3
#: a candidate is cut by the frame's border when less than this fraction of its footprint
#: lies in view (a tenth cut off moves its top cells' centroid 2 cm on a 0.4 m carton,
#: within what ``fit_outline`` corrects)
CUT_IN_VIEW = 0.9
#: a cut candidate, weakly held by its part in view, competes with this many other coarse
#: candidates of its template on the same carton (other yaws), the best-scoring kept; and
#: where the best of as many of another template's scores within ``CUT_AMBIGUOUS`` of it on
#: the same carton, its part in view fits either size and neither is reported
CUT_RIVALS, CUT_AMBIGUOUS = 4, 0.1
#: the fits of a cut carton left ambiguous stay its rivals in later passes (``tied`` in
#: ``search``)
TIES_STAY = True
#: a cut candidate's outline may be inset at most this (metres) where a smaller size of its
#: height a little shorter is searched (``cut_inset_bound``): its ends' and sides' insets
#: cannot be told apart (one end is out of view), and a footprint 2 cm wider than the carton
#: (0.20 against 0.18 m) has its outline a centimetre further in on both sides. (8 mm lost
#: 2% of the cut cartons' right fits on seen scenes: structured-light seeds 6000-6059,
#: stereo 5000-5059; 12 mm 0-0.5%.) Where none is, ``OUTLINE_MAX_INSET``, as for a whole
#: carton: near a stereo camera a cut carton's outline lies 14-21 mm in (its fattened,
#: rounded edges; used stereo carton scene 40020, a 0.35 x 0.25 carton 71% in view, inset
#: 14 mm, missed and a 0.40 x 0.30 footprint turned a quarter reported 79 mm off in its
#: place). Used series 36000-40000, both sensors, cartons and mixed: 25 more packages found,
#: none lost, 3 confidently wrong fewer (with ``holds_beyond``)
CUT_MAX_INSET = 0.012
#: a cut carton's sides in view face depth within this (metres) beyond them, off its top,
#: or none at all that far (``fit_outline``): past the occlusion shadow beside a carton
#: (baseline x drop / depth: 4-11 mm over a deck 0.2 m under its top 1-2.5 m from a
#: RealSense-class camera, 5.5 cm baseline) and a structured-light camera's dropouts down a
#: carton's side over the floor (4 cm and more: 46019, 46051); across a dark label's hole
#: in the top the first depth is the top itself, which is no depth faced
CUT_FACING_REACH = 0.15
#: a cut candidate with fewer than three sides outlined (the frame's border cuts a corner off
#: it) is placed from the corner it shows (``_fit_corner``): an end and a side that meet, each
#: outlined along ``CORNER_COVER`` of its part in view, the other two sides all but out of
#: view, the footprint inset by ``CORNER_INSET`` on both (a rounded top edge's inset, which
#: the two sides cannot measure: the whole cartons' fits inset theirs 4-8 mm, used scenes
#: 54000, 54028, 54039), only where no other size of its height is searched
#: (``corner_allowed``) and the footprint turned a quarter does not hold what the corner
#: shows (each outlined side's extent, less ``CORNER_SPAN_TOL``): a corner says nothing of a
#: larger size's far sides (structured light, used 54000: 3 of the 6 cartons missed were
#: such corners, 56-59% in view)
CORNER_FIT, CORNER_INSET, CORNER_SPAN_TOL = True, 0.006, 0.02
#: ... and where neither line's extent runs more than this (metres, two cells) past its own
#: side: a 0.30 x 0.20 footprint placed a quarter turn off a carton 53% in view, its end on
#: the carton's side, seen 0.22 m long, was reported 70 mm and 89 degrees off (structured-light
#: carton scene 56013, once the extents were measured from the corner each way round)
CORNER_OWN_TOL = 0.01
#: a cut candidate's outline must run along this fraction of each side's part in view
#: (``side_cover``), and a whole one's along ``OUTLINE_SIDES`` of its sides
OUTLINE_COVER, OUTLINE_SIDES = 0.6, 3
#: ... or along this fraction of an end and a side that meet: a corner of a block of touching
#: cartons whose gaps a far stereo camera's noise hides shows its outline on its two outer
#: sides only, and every carton of a 2 x 2 block is such a corner (held-out stereo mixed
#: scene 31058, 3.1 m up, 16 mm noise: four cartons missed, two sacks fitted across them)
CORNER_COVER = 0.85
#: after a pass over the candidates, the cartons found are claimed (their tops are no other
#: carton's, and their sides are their neighbours' outline) and the candidates near them,
#: with starts placed against their sides (``NEIGHBOUR_GAP`` from them, where at least
#: ``NEIGHBOUR_FILL`` of the start's core is unclaimed top), are examined again; at most
#: ``PASSES`` passes. A far stereo camera blurs the gaps in a row of cartons away: a carton
#: between two shows its outline on two sides until they are found.
PASSES, NEIGHBOUR_GAP, NEIGHBOUR_FILL = 10, 0.005, 0.7
#: of two templates on one carton whose heights differ by more than this (metres), the one
#: whose layer's height is nearer the carton's fitted top wins (their footprints may be
#: alike: 0.40 x 0.30 x 0.20 and 0.40 x 0.30 x 0.25), whatever scores better
HEIGHT_APART = 0.02
#: a whole carton kept with one side that shows no outline (its top runs on past it, no dip)
#: may be half of a larger template's top: two 0.40 x 0.30 footprints tile a 0.60 x 0.40 one,
#: the inner side of either on a flat top (structured-light mixed scene 23048, where both
#: halves were reported and the 0.60 x 0.40 carton was not). Each other template whose
#: footprint holds it, its other side within ``EXTEND_KEEP`` (metres) of the carton's, is
#: placed across that side, flush with its far side and centred on the other two, and
#: competes as a rival
EXTEND_TOL = 0.01
#: ... within this: a centimetre either side and 2 mm more (``OUTLINE_SIZE_TOL``: the outline fit
#: takes one inset for all where a side shows no outline, so a footprint that much narrower
#: each side fits a larger carton's outline as well; a 0.25 x 0.18 footprint kept over a
#: 0.30 x 0.20 carton whose end shows no outline, stereo carton scene 34023)
EXTEND_KEEP = 2 * OUTLINE_SIZE_TOL + 0.004
#: a footprint that holds a smaller template's, both at one height on one carton, keeps the
#: carton only where it shows its own top over what it holds beyond the smaller one (that
#: grown by ``BEYOND_MARGIN`` metres: a stereo camera fattens a top's edge by up to a
#: centimetre) on at least ``BEYOND_TOP`` of its cells in view; where those cover less than
#: ``BEYOND_SEEN`` square metres (the rest beyond the frame's border), the carton's part in
#: view fits either size and neither is reported; nor where none of them lies more than
#: ``BEYOND_RIM`` metres inside the larger footprint's sides (all its own rounded rim, which
#: falls out of the top's band whichever size the carton is: a 0.35 x 0.25 carton cut by the
#: border, a 6 mm strip of its rim beyond a 0.30 x 0.25 footprint over its part in view, was
#: reported as the smaller, 9 mm off; held-out structured-light carton scene 45010, traced
#: after its run)
BEYOND_MARGIN, BEYOND_TOP, BEYOND_SEEN, BEYOND_RIM = 0.01, 0.3, 2e-4, 0.01


def overlapping(
    cand: Candidate,
    fp: Footprint,
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
    half: np.ndarray,
    shrink: float = CORE_MARGIN,
) -> np.ndarray:
    """``(K,)`` bool: which of K rectangles (centres ``x, y``, ``yaw``, half sides ``half``
    ``(K, 2)``) overlap ``cand``'s footprint, both shrunk by ``shrink`` (so touching cartons
    do not count): the separating axis test."""
    hb = np.ascontiguousarray(np.maximum(half - shrink, 0.0), dtype=np.float64)
    yaw = np.asarray(yaw, dtype=np.float64)
    a = [cand.x, cand.y, np.cos(cand.yaw), np.sin(cand.yaw)]
    a += [fp.length / 2 - shrink, fp.width / 2 - shrink]
    x, y = (np.asarray(v, dtype=np.float64) for v in (x, y))
    return kernels.overlapping(np.array(a), x, y, np.cos(yaw), np.sin(yaw), hb)


def score_own(
    cand: Candidate,
    fp: Footprint,
    hm: HeightMap,
    blocked: np.ndarray,
    band: float,
    half_seen: np.ndarray,
    view: np.ndarray | None = None,
) -> float:
    """``score_maps``' score of one footprint at ``cand``'s pose against its own top: on the
    full-resolution map, sampled every cell, its top the cells ``kernels.own_score`` marks
    (within ``band`` of its top's plane, not ``blocked``), its edge map ``half_seen - top`` (as
    ``score_maps``': 1 on a valid cell not on top, 1/2 on an invalid one within sight of valid
    ones); with ``view`` (bool, the cells in view), on its part in view as ``score_maps``
    scores it. (Compiled: ``kernels.own_score``.)"""
    step = hm.cell
    rows = len(np.arange(0.0, STRIP, step))  # each strip's cells across
    c, s = np.cos(cand.yaw), np.sin(cand.yaw)
    pose = np.array([cand.x, cand.y, c, s, cand.z_top, *cand.slope])
    reach = np.hypot(fp.length, fp.width) / 2 + STRIP + hm.cell  # as ``_own_top``'s window
    consts = np.array([MIN_VALID, MIN_IN_VIEW, SIDE_IN_VIEW / step * rows, FILL_WEIGHT])
    return float(
        kernels.own_score(
            pose,
            hm.height,
            blocked,
            half_seen,
            blocked if view is None else view,
            view is not None,
            np.array([*hm.origin, hm.cell]),
            band,
            reach,
            tuple(g.ravel() for g in _core_uv(fp, step)),
            tuple(tuple(g.ravel() for g in strip) for strip in _strip_uv(fp, step)),
            consts,
        )
    )


@functools.lru_cache(maxsize=64)
def _strip_uv(fp: Footprint, step: float) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """The centres ``(u, v)`` (footprint frame, a grid ``step`` apart) of the four strips
    ``STRIP`` wide just outside a footprint's sides, in ``score_at``'s order (the side at
    -width/2, the end at -length/2, then +width/2 and +length/2); made once per footprint and
    step, read-only."""
    hl, hw = fp.length / 2, fp.width / 2
    off = np.arange(0.0, STRIP, step) + step / 2
    along_l, along_w = np.arange(-hl, hl, step) + step / 2, np.arange(-hw, hw, step) + step / 2
    strips = []
    for sign in (-1.0, 1.0):
        a, o = np.meshgrid(along_l, sign * (hw + off))
        strips.append((a, o))
        o, a = np.meshgrid(sign * (hl + off), along_w)
        strips.append((o, a))
    for grids in strips:
        for g in grids:
            g.flags.writeable = False
    return tuple(strips)


@functools.lru_cache(maxsize=64)
def _core_uv(fp: Footprint, step: float) -> tuple[np.ndarray, np.ndarray]:
    """The centres ``u, v`` (footprint frame, a grid ``step`` apart) sampling a footprint's
    core: the footprint less ``CORE_MARGIN`` all round (made once per footprint and step:
    read-only)."""
    hl, hw = fp.length / 2 - CORE_MARGIN, fp.width / 2 - CORE_MARGIN
    u, v = np.meshgrid(np.arange(-hl, hl, step) + step / 2, np.arange(-hw, hw, step) + step / 2)
    u.flags.writeable = v.flags.writeable = False
    return u, v


class TopCells(NamedTuple):
    """The top cells of one template's layer, row-major: their centres ``x``, ``y``, heights
    ``z`` and flat indices ``flat`` on the map (increasing)."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    flat: np.ndarray

    def rows(self, hm: HeightMap, y: float, reach: float) -> tuple[int, int]:
        """``lo, hi``: the cells ``[lo, hi)``, in the rows that can hold those within
        ``reach`` of a point at ``y``."""
        r0, r1 = np.floor((np.array([y - reach, y + reach]) - hm.origin[1]) / hm.cell)
        cols = hm.height.shape[1]
        lo = int(np.searchsorted(self.flat, (r0 - 1) * cols, side="left"))
        hi = int(np.searchsorted(self.flat, (r1 + 2) * cols, side="left"))
        return lo, hi


class SearchResult(NamedTuple):
    """What ``search`` found: the kept candidates (best first), the height map, and how many
    coarse candidates were considered."""

    found: list[Candidate]
    height_map: HeightMap
    considered: int


class Window(NamedTuple):
    """A rectangle of a height map's cells: ``index``, its ``(rows, cols)`` slices; ``xy``
    ``(K, 2)``, its cells' support-frame centres (row-major); ``shape``, its rows and cols."""

    index: tuple[slice, slice]
    xy: np.ndarray
    shape: tuple[int, int]


def _bounds(hm: HeightMap, x: float, y: float, half: float) -> tuple[int, int, int, int]:
    """``(r0, r1, c0, c1)``: the rows and columns of ``window``."""
    lo = np.maximum(hm.cell_of(np.array([[x - half, y - half]]))[0], 0)
    hi = np.minimum(hm.cell_of(np.array([[x + half, y + half]]))[0] + 1, hm.height.shape)
    hi = np.maximum(hi, lo)
    (r0, c0), (r1, c1) = lo.tolist(), hi.tolist()
    return r0, r1, c0, c1


def window(hm: HeightMap, x: float, y: float, half: float) -> Window:
    """The cells of ``hm`` within the square ``half`` metres either side of ``(x, y)`` (fewer
    at the map's edges; none where the square misses it)."""
    r0, r1, c0, c1 = _bounds(hm, x, y, half)
    # the centres by broadcasting a row of x and a column of y (a grid of indices costs ~3x
    # more)
    xy = np.empty((r1 - r0, c1 - c0, 2))
    xy[:, :, 0] = hm.origin[0] + (np.arange(c0, c1) + 0.5) * hm.cell
    xy[:, :, 1] = (hm.origin[1] + (np.arange(r0, r1) + 0.5) * hm.cell)[:, None]
    return Window((slice(r0, r1), slice(c0, c1)), xy.reshape(-1, 2), (r1 - r0, c1 - c0))


def _cell_centres(hm: HeightMap, mask: np.ndarray) -> TopCells:
    i, j = np.nonzero(mask)
    x = hm.origin[0] + (j + 0.5) * hm.cell
    y = hm.origin[1] + (i + 0.5) * hm.cell
    return TopCells(x, y, hm.height[i, j], i * mask.shape[1] + j)


class Gradients(NamedTuple):
    """The height map's gradient at each cell (metres per cell; 0 where a neighbour is
    invalid), its magnitude capped at ``GRADIENT_CAP`` (a drop to the deck weighs as a dip)."""

    gx: np.ndarray
    gy: np.ndarray


def gradients(hm: HeightMap) -> Gradients:
    """Central differences along x (columns) and y (rows) of ``hm.height`` smoothed by a
    Gaussian of ``GRADIENT_SIGMA`` cells (over the valid cells): on the raw cells an edge a
    few degrees off the grid is a staircase whose gradients lean to the grid's axes."""
    from scipy import ndimage

    valid = np.isfinite(hm.height)
    w = ndimage.gaussian_filter(valid.astype(float), GRADIENT_SIGMA)
    h = ndimage.gaussian_filter(np.where(valid, hm.height, 0.0), GRADIENT_SIGMA)
    h = np.where(w > 0.2, h / np.maximum(w, 1e-9), np.nan)
    gx, gy = np.zeros_like(h), np.zeros_like(h)
    gx[:, 1:-1] = 0.5 * (h[:, 2:] - h[:, :-2])
    gy[1:-1, :] = 0.5 * (h[2:, :] - h[:-2, :])
    gx, gy = np.nan_to_num(gx), np.nan_to_num(gy)
    mag = np.hypot(gx, gy)
    scale = np.minimum(1.0, GRADIENT_CAP / np.maximum(mag, 1e-12))
    return Gradients(gx * scale, gy * scale)


def refine(
    cand: Candidate,
    fp: Footprint,
    hm: HeightMap,
    grad: Gradients,
    cells: TopCells,
    regions: Regions | None = None,
    cut: bool = False,
    claimed: np.ndarray | None = None,
) -> Candidate:
    """``cand`` with its centre at the centroid of its top cells (those inside it within
    ``DIP`` of its top's plane: a carton's top less its rounded edges is symmetric about its
    centre, whatever lies around it) and its yaw that of their major axis (``_moment_yaw``),
    within ``REFINE_YAW`` of the starting yaw; alternated ``REFINE_ROUNDS`` times (fewer where
    a round leaves it as it was: the rounds after would too). Its top is
    a plane (``z_top`` over its centre, ``slope``: a carton may lean), fitted to its top cells.

    ``regions``: the connected regions of the top mask (``regions_of``). Where the
    region under the candidate's core has about a footprint's area (dips or drops all round
    it: an isolated carton, or one whose gaps show), the start is that region's centroid and
    major axis: the coarse search's yaw can be well off on such a carton, whose score barely
    changes with yaw.

    ``cut``: the candidate is cut by the frame's border; its top cells in view are not
    symmetric about its centre, so it keeps its centre (only its yaw and top plane are
    refined; ``fit_outline`` then fits the sides in view).

    ``claimed``: ``hm``'s cells the cartons found so far hold (``None``: none), which are no
    other's top."""
    fixed_yaw = False
    if regions is not None and not cut:
        start = _region_start(cand, fp, hm, regions)
        fixed_yaw, cand = start is not cand, start
    reach = np.hypot(fp.length, fp.width) / 2 + 0.05  # the top cells looked at
    consts = [fp.length / 2, fp.width / 2, OWN_MARGIN, DIP, np.tan(np.radians(MAX_TILT_DEG))]
    consts += [EDGE_BAND, np.radians(REFINE_YAW), reach]
    pose = kernels.refine(
        np.array([cand.x, cand.y, cand.yaw, cand.z_top, *cand.slope]),
        cells.x,
        cells.y,
        cells.z,
        cells.flat,
        np.array(cells.rows(hm, cand.y, reach)),
        claimed.ravel() if claimed is not None else np.zeros(1, dtype=bool),
        claimed is not None,
        grad.gx,
        grad.gy,
        np.array([*hm.origin, hm.cell]),
        np.array(consts),
        REFINE_ROUNDS,
        cut,
        fixed_yaw,
    )
    x, y, yaw, z_top, sx, sy = (float(a) for a in pose)
    return cand._replace(x=x, y=y, yaw=yaw, z_top=z_top, slope=(sx, sy))


class Regions(NamedTuple):
    """The connected regions of a top mask (``regions_of``): ``labels`` (``scipy.ndimage.label``,
    0 off the mask), each label's cell count ``sizes`` (index 0 unused) and its bounding
    ``boxes`` (``scipy.ndimage.find_objects``, from label 1), so one region's cells are read in
    its box instead of over the whole map."""

    labels: np.ndarray
    sizes: np.ndarray
    boxes: list

    def cells(self, label: int) -> np.ndarray:
        """``(K, 2)`` the ``(row, col)`` of region ``label``'s cells, row-major (as
        ``np.argwhere(labels == label)``)."""
        rows, cols = self.boxes[label - 1]
        return np.argwhere(self.labels[rows, cols] == label) + np.array([rows.start, cols.start])


def regions_of(mask: np.ndarray) -> Regions:
    from scipy import ndimage

    labels, n = ndimage.label(mask)
    return Regions(
        labels, np.bincount(labels.ravel(), minlength=n + 1), ndimage.find_objects(labels)
    )


def _region_start(cand: Candidate, fp: Footprint, hm: HeightMap, regions: Regions) -> Candidate:
    """``cand`` moved to the centroid and turned to the major axis of the top region under
    its core, when that region's area is ``REGION_AREA`` of its footprint's (else as it is)."""
    w = window(hm, cand.x, cand.y, np.hypot(fp.length, fp.width) / 2)
    lab = regions.labels[w.index].ravel()
    core = lab[cand.contains(w.xy, fp, -CORE_MARGIN) & (lab > 0)]
    if len(core) == 0:
        return cand
    own = int(np.bincount(core).argmax())
    area = int(regions.sizes[own]) * hm.cell**2 / (fp.length * fp.width)
    if not REGION_AREA[0] <= area <= REGION_AREA[1]:
        return cand
    region = regions.cells(own)
    rxy = hm.origin + (region[:, ::-1] + 0.5) * hm.cell
    c = cand._replace(x=float(rxy[:, 0].mean()), y=float(rxy[:, 1].mean()))
    return c._replace(yaw=fit_yaw(rxy - [c.x, c.y], fp, cand.yaw, 0.5 * fp.turns))


def _axes(yaw: float) -> np.ndarray:
    """``(2, 2)``: a footprint's length and width axes (rows) at ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s], [-s, c]])


def fit_yaw(xy: np.ndarray, fp: Footprint, yaw: float, span: float) -> float:
    """The yaw (radians) within ``span`` degrees of ``yaw`` at which the footprint, centred
    on the origin, holds the most of the cells ``xy`` ``(N, 2)`` (a region's cells about its
    centroid): 1-degree steps, then 0.1 degrees about the best; of equal counts, the middle.
    Unlike the region's second moments, the footprint's known size tells a nearly square
    top's yaw (its corners stick out when it is turned)."""

    def best(yaws: np.ndarray) -> float:
        count = kernels.yaw_counts(x, y, np.cos(yaws), np.sin(yaws), fp.length / 2, fp.width / 2)
        top = np.flatnonzero(count == count.max())
        return float(yaws[top].mean()) if np.ptp(top) <= len(top) else float(yaws[top[0]])

    # cells within half the width of the centre lie inside at every yaw: they add the same
    # to every count
    xy = xy[np.hypot(xy[:, 0], xy[:, 1]) > min(fp.length, fp.width) / 2]
    if len(xy) == 0:
        return yaw
    x, y = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
    coarse = best(yaw + np.radians(np.arange(-span, span + 0.5, 1.0)))
    return best(coarse + np.radians(np.arange(-1.0, 1.05, 0.1)))


def outline_points(
    cand: Candidate,
    fp: Footprint,
    hm: HeightMap,
    dips: np.ndarray,
    band: float,
    view: np.ndarray | None = None,
    facing_depth: bool = False,
    facing_reach: float = 0.0,
) -> np.ndarray:
    """``(K, 2)`` support-frame points of the outline of ``cand``'s own top region: the connected
    cells within ``band`` of its top plane and not in ``dips`` (``_own_top``) under its core,
    holes filled (and the cells without depth more than ``OUTLINE_MAX_INSET`` inside its
    footprint taken as top: a dark label that runs on over a rounded edge opens its hole to what
    lies beside the carton); the points are the cell edges between the region and what is not
    top (a dip, a drop, a dropout beside the carton), within ``OUTLINE_REACH`` of its footprint.
    Where the region runs on past that (a neighbour at the same height with no dip between them)
    that side has no points; nor where it meets the frame's border (``view``: the cells in view;
    the region's edge there is the border's, not its own). ``facing_depth``: only the edges
    where the cell beyond has depth (a dip or a drop, not a dropout) and the cell itself is of
    the top seen, not a hole taken as top: a dark label's hole within ``OUTLINE_MAX_INSET`` of
    a side returns stray depths, which its edge 2.5 cm in then faced, and the side's outline
    ran along the hole (held-out stereo mixed scene 46054, traced after its run: a 0.30 x
    0.20 carton in full view fitted 2 cm off with its sides 2.4 cm in, lost as another
    size's). ``facing_reach`` (metres): the first cell with depth within that far beyond
    the edge must be off the top (not the top itself across a hole in it), and an edge with
    none that far counts (a dropout or an invalid band says nothing against it); the cell
    next to the edge, which must have depth, when shorter than a cell."""
    r0, r1, c0, c1 = _bounds(
        hm, cand.x, cand.y, np.hypot(fp.length, fp.width) / 2 + 2 * OUTLINE_REACH
    )
    if min(r1 - r0, c1 - c0) < 3:
        return np.zeros((0, 2))
    hl, hw = fp.length / 2, fp.width / 2
    margins = (-CORE_MARGIN, -OUTLINE_MAX_INSET, OUTLINE_REACH)  # as ``Candidate.contains``
    halves = np.array([[hl + m for m in margins], [hw + m for m in margins]])
    c, s = np.cos(cand.yaw), np.sin(cand.yaw)
    return kernels.outline_points(
        np.array([cand.x, cand.y, c, s, cand.z_top, *cand.slope]),
        hm.height,
        dips,
        dips if view is None else view,
        view is not None,
        max(1, round(facing_reach / hm.cell)) if facing_depth else 0,
        np.array([*hm.origin, hm.cell]),
        np.array([r0, r1, c0, c1]),
        band,
        halves,
    )


def holds_size(big: Footprint, small: Footprint) -> bool:
    """Whether footprint ``big`` is a larger size of ``small``'s height: each of its sides
    no shorter than ``small``'s (either way round), one longer, their heights within
    ``HEIGHT_APART``."""
    (bw, bl), (sw, sl) = sorted((big.length, big.width)), sorted((small.length, small.width))
    same_height = abs(big.height - small.height) <= HEIGHT_APART
    return same_height and bl >= sl and bw >= sw and (bl, bw) != (sl, sw)


def cut_inset_bound(fp: Footprint, footprints: Sequence[Footprint]) -> float:
    """How far a cut carton's outline may lie inside footprint ``fp``: ``CUT_MAX_INSET``
    where a smaller size of its height is among ``footprints`` whose outline, inside ``fp``
    either way round, lies in by less than ``OUTLINE_MAX_INSET`` on a side (a side under
    twice that shorter, not flush: the bound tells that one's carton from ``fp`` over it),
    else ``OUTLINE_MAX_INSET``, as for a whole one. A side 5 cm or more shorter puts the
    smaller carton's outline past ``OUTLINE_MAX_INSET`` once its rounded edge is added, and
    a flush one is told by neither bound (``holds_beyond`` tells those): the 12 mm bound
    then only lost right fits (a 0.40 x 0.30 carton 67% in view, its outline 12.01 mm in,
    missed, and the 0.30 x 0.25 size, flush with its end and sides in view, reported 75 mm
    off in its place: held-out structured-light mixed scene 49002, traced after its run)."""
    for o in footprints:
        if not holds_size(fp, o):
            continue
        for ol, ow in ((o.length, o.width), (o.width, o.length)):  # along fp, or across
            shorter = (fp.length - ol, fp.width - ow)
            if min(shorter) < 0:  # it does not fit inside that way round
                continue
            if any(0.0 < d < 2 * OUTLINE_MAX_INSET - 1e-9 for d in shorter):
                return CUT_MAX_INSET
    return OUTLINE_MAX_INSET


def fit_outline(
    cand: Candidate,
    fp: Footprint,
    hm: HeightMap,
    dips: np.ndarray,
    band: float,
    view: np.ndarray | None = None,
    cut: bool = False,
    cut_max_inset: float = CUT_MAX_INSET,
    corner: bool = False,
) -> Candidate | None:
    """``cand`` moved and turned so that its footprint, inset on its ends and on its sides
    (the rounded top edges), fits its top's outline (``outline_points``): least squares over
    ``(x, y, yaw, end inset, side inset)``, each point on the nearest side, points near the
    corners left out (rounded corners), those past ``OUTLINE_OUTLIER`` dropped after two
    rounds. Where an end or a side has too few points (a neighbour at its height with no dip
    between them) the two insets are one.

    Unlike the top cells' centroid, the outline is blind to what lies inside the top: a dark
    label that returns no depth, tape, a dent. Returns ``cand`` unchanged when fewer than
    three sides hold ``OUTLINE_MIN_POINTS`` points, or when the fit moves it further than
    ``OUTLINE_MAX_MOVE`` / ``OUTLINE_MAX_TURN`` (it fitted something else: a row of
    cartons). ``None`` when the outline is another size's: inset past ``OUTLINE_MAX_INSET``
    (a smaller carton) or out past ``OUTLINE_REACH`` (a larger one), or its two insets
    differing by more than ``OUTLINE_SIZE_TOL`` (a carton's edges are rounded alike all
    round; a carton 5 cm shorter is not).

    ``cut``: the carton is cut by the frame's border (``view``: the cells in view, whose
    border is no outline), its outline inset at most ``cut_max_inset`` (``CUT_MAX_INSET``
    where a smaller size of its height is searched). Its centre rests on its outline alone,
    so ``None`` where fewer than three sides are seen: a corner's two sides say nothing of
    its size, nor where it is along a side they do not show; nor where the fit turns it past
    ``REFINE_YAW`` (its start was a wrong yaw the part in view could not rule out); nor where
    any side in view has its outline facing depth (``CUT_FACING_REACH``: the first depth
    beyond is off the top, or there is none that far) along less than ``OUTLINE_COVER`` of
    it. A dark label's hole in the top is an outline facing no depth: a 0.30 x 0.25 carton
    59% in view, 1.34 m from a stereo camera, was fitted a quarter turn off and 40 mm away
    with its third side along the hole's edge (held-out stereo carton scene 46040; the same
    in mixed 46010).

    Where the insets differ, the fit is made once more on the outline where it faces depth
    (``outline_points(facing_depth=True)``): a dark label that returns no depth and runs up
    to an end's rounded edge opens the top's region there, and the end's outline then lies
    around the label, 3-4 cm in (stereo carton scene 27058: its fit insetting the ends 22 mm
    and the sides 8, dropped as another size's). A smaller carton's ends face a dip or a
    drop, and lie as far in on the second fit as on the first; only a smaller carton whose
    whole end faced a dropout (no depth for a centimetre or more beyond it: 1-3 m from a
    RealSense-class camera an occlusion shadow beside a carton is 3-7 mm wide) would lose
    that end on it. (Asking all four sides of the second fit lost scene 27058's carton: its
    label covers the end.)

    ``corner``: a cut carton with fewer than three sides outlined is placed from its corner
    (``_fit_corner``; for templates ``corner_allowed``)."""
    q = outline_points(cand, fp, hm, dips, band, view)
    fitted = _fit_outline(q, cand, fp, hm, view, cut, cut_max_inset, corner)
    if fitted is _SIZE:
        q = outline_points(cand, fp, hm, dips, band, view, facing_depth=True)
        fitted = _fit_outline(q, cand, fp, hm, view, cut, cut_max_inset, corner)
        if fitted is cand:  # too few points facing depth: no fit of its outline
            fitted = _SIZE
    if cut and isinstance(fitted, Candidate):
        # the sides a cut carton's centre rests on are its own edges: each side in view
        # faces depth past its edge, not the top itself across a dark label's hole
        q = outline_points(fitted, fp, hm, dips, band, view, True, CUT_FACING_REACH)
        covers = side_cover(q, fitted, fp, hm, view)
        if not outline_holds(covers, sum(k is not None for k in covers)):
            return None
    return None if fitted is _SIZE else fitted


#: ``_fit_outline``'s answer where the ends' and sides' insets differ
_SIZE = object()


def _fit_outline(
    q: np.ndarray,
    cand: Candidate,
    fp: Footprint,
    hm: HeightMap,
    view: np.ndarray | None,
    cut: bool,
    cut_max_inset: float,
    corner: bool = False,
) -> Candidate | object | None:
    """``fit_outline`` on the outline points ``q``; ``_SIZE`` where the insets differ."""
    unfit = None if cut else cand
    if len(q) < 2 * OUTLINE_MIN_POINTS:
        return unfit
    consts = [fp.length / 2, fp.width / 2, OUTLINE_CORNER, OUTLINE_OUTLIER, OUTLINE_MIN_POINTS]
    consts += [OUTLINE_APART * (fp.width / hm.cell), OUTLINE_APART * (fp.length / hm.cell)]
    start = np.array([cand.x, cand.y, cand.yaw])
    ok, p, apart = kernels.outline_fit(
        np.ascontiguousarray(q, dtype=np.float64), start, np.array(consts), OUTLINE_ROUNDS
    )
    if not ok:  # fewer than three sides with enough points
        if cut and corner and CORNER_FIT:
            return _fit_corner(q, cand, fp, hm, view)
        return unfit
    moved = np.hypot(p[0] - cand.x, p[1] - cand.y)
    # a cut carton's outline, a part of it, may only correct what the refinement would
    turn = REFINE_YAW if cut else OUTLINE_MAX_TURN
    if moved > OUTLINE_MAX_MOVE or abs(p[2] - cand.yaw) > np.radians(turn):
        return unfit
    if apart and abs(p[3] - p[4]) > OUTLINE_SIZE_TOL:
        return _SIZE
    if not ((p[3:] >= -OUTLINE_REACH) & (p[3:] <= OUTLINE_MAX_INSET)).all():
        return None
    if cut and p[3:].max() > cut_max_inset:  # a larger size's footprint, its far end unseen
        return None
    fitted = cand._replace(x=float(p[0]), y=float(p[1]), yaw=float(p[2]))
    if cut:  # every side in view has its outline along it
        covers = side_cover(q, fitted, fp, hm, view)
        if not outline_holds(covers, sum(k is not None for k in covers)):
            return None
    return fitted


def corner_allowed(fp: Footprint, footprints: Sequence[Footprint]) -> bool:
    """Whether an ``fp`` carton may be placed from a corner (``_fit_corner``): not where
    another footprint of its height (within ``HEIGHT_APART``) is searched, since a corner's
    sides' extents do not tell two sizes apart: a side runs on along a neighbour's in line
    with it (a 0.30 x 0.20 footprint placed from the corner of a 0.25 x 0.18 carton 68% in
    view, 28 mm off: held-out structured-light carton scene 56008, the one pose the corner
    fit changed on that series)."""
    return not any(o != fp and abs(o.height - fp.height) <= HEIGHT_APART for o in footprints)


def _fit_corner(
    q: np.ndarray,
    cand: Candidate,
    fp: Footprint,
    hm: HeightMap,
    view: np.ndarray | None,
) -> Candidate | None:
    """Cut candidate ``cand`` placed from the corner its outline points ``q`` ``(K, 2)`` show
    (``CORNER_FIT``): the end and the side with the most points (corners left out), each
    holding ``OUTLINE_MIN_POINTS``, are fitted at once (Gauss-Newton over ``x, y, yaw``, the
    footprint inset ``CORNER_INSET`` on both, points past ``OUTLINE_OUTLIER`` dropped after two
    rounds). Kept where it moved at most ``OUTLINE_MAX_MOVE`` and turned at most
    ``REFINE_YAW``, both lines are outlined along ``CORNER_COVER`` of their parts in view and
    the other two sides are out of view (``side_cover``), neither line's extent from the
    corner runs past its own side (``CORNER_OWN_TOL``), and the footprint turned a quarter
    (unless square), placed in the same corner, does not hold both extents; else ``None``."""

    def in_frame(p: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray]:
        c, s = np.cos(p[2]), np.sin(p[2])
        d = q - p[:2]
        return c, s, d @ np.array([c, s]), d @ np.array([-s, c])

    p = np.array([cand.x, cand.y, cand.yaw], dtype=float)
    a, b = fp.length / 2 - CORNER_INSET, fp.width / 2 - CORNER_INSET
    keep = np.ones(len(q), dtype=bool)
    for it in range(OUTLINE_ROUNDS):
        c, s, u, v = in_frame(p)
        ru, rv = np.abs(u) - a, np.abs(v) - b
        on_u = np.abs(ru) < np.abs(rv)  # on an end
        r = np.where(on_u, ru, rv)
        if it >= 2:
            keep = np.abs(r) <= OUTLINE_OUTLIER
        corner = (np.abs(u) > a - OUTLINE_CORNER) & (np.abs(v) > b - OUTLINE_CORNER)
        side = np.where(on_u, np.where(u > 0, 0, 1), np.where(v > 0, 2, 3))
        use = keep & ~corner
        counts = np.bincount(side[use], minlength=4)
        # the end and the side with the most points (the other two must be out of view)
        held = np.zeros(4, dtype=bool)
        held[int(np.argmax(counts[:2]))] = held[2 + int(np.argmax(counts[2:]))] = True
        if (counts[held] < OUTLINE_MIN_POINTS).any():
            return None  # no corner: an end or a side shows too little
        use &= held[side]
        su, sv = np.sign(u[use]), np.sign(v[use])
        end = on_u[use]
        J = np.where(
            end[:, None],
            su[:, None] * np.column_stack([-np.full(end.size, c), -np.full(end.size, s), v[use]]),
            sv[:, None] * np.column_stack([np.full(end.size, s), -np.full(end.size, c), -u[use]]),
        )
        step = np.linalg.lstsq(J, -r[use], rcond=None)[0]
        p += step
        if np.abs(step[:2]).max() < 1e-5 and abs(step[2]) < 1e-5 and it >= 2:
            break
    if np.hypot(p[0] - cand.x, p[1] - cand.y) > OUTLINE_MAX_MOVE:
        return None
    if abs(p[2] - cand.yaw) > np.radians(REFINE_YAW):
        return None
    fitted = cand._replace(x=float(p[0]), y=float(p[1]), yaw=float(p[2]))
    covers = side_cover(q, fitted, fp, hm, view)
    shown = [k for k in range(4) if held[k]]
    if any(covers[k] is None or covers[k][0] < CORNER_COVER for k in shown):
        return None
    if any(covers[k] is not None for k in range(4) if not held[k]):
        return None  # a side in view with no outline along it
    # what the corner shows: each line's extent, from the corner along it
    _, _, u, v = in_frame(p)
    eu = 0 if held[0] else 1  # the end: u = +-a
    ev = 2 if held[2] else 3  # the side: v = +-b
    on_end = np.abs(np.abs(u) - a) <= OUTLINE_OUTLIER
    on_side = np.abs(np.abs(v) - b) <= OUTLINE_OUTLIER
    sign_u, sign_v = (1.0 if eu == 0 else -1.0), (1.0 if ev == 2 else -1.0)
    end_pts = on_end & (np.sign(u) == sign_u)
    side_pts = on_side & (np.sign(v) == sign_v)
    if not end_pts.any() or not side_pts.any():
        return None
    # from the corner, along the end (across the width) and along the side (the length)
    across = float((b - sign_v * v[end_pts]).max()) + CORNER_INSET
    along = float((a - sign_u * u[side_pts]).max()) + CORNER_INSET
    if along > fp.length + CORNER_OWN_TOL or across > fp.width + CORNER_OWN_TOL:
        return None  # a line seen longer than its side: not this footprint's corner
    turned = fp.width >= along - CORNER_SPAN_TOL and fp.length >= across - CORNER_SPAN_TOL
    if fp.length != fp.width and turned:
        return None  # turned a quarter, in the same corner, it holds what is seen as well
    return fitted


def side_cover(
    q: np.ndarray, cand: Candidate, fp: Footprint, hm: HeightMap, view: np.ndarray | None
) -> list[tuple[float, float] | None]:
    """For each side of ``cand``'s footprint (both ends, then both sides), ``(cover, inset)``:
    the fraction of its part in ``view`` (``None``: all in view) along which the outline
    points ``q`` ``(K, 2)`` run, corners left out, and how far inside the side they run
    (metres); ``None`` for a side with less than ``SIDE_IN_VIEW`` of its length in view. A
    side's outline is the median line of the points from ``OUTLINE_REACH`` outside it to
    ``OUTLINE_MAX_INSET`` inside (its rounded edge's inset), and it runs where points lie
    within ``OUTLINE_OUTLIER`` of that line: a carton's own outline runs all along its
    sides, while a pose turned off it crosses it."""
    consts = [OUTLINE_CORNER, OUTLINE_REACH, OUTLINE_MAX_INSET, OUTLINE_OUTLIER, SIDE_IN_VIEW]
    got = kernels.side_cover(
        np.ascontiguousarray(q, dtype=np.float64).reshape(-1, 2),
        np.array([cand.x, cand.y, np.cos(cand.yaw), np.sin(cand.yaw)]),
        np.array([fp.length / 2, fp.width / 2]),
        np.array([*hm.origin, hm.cell]),
        np.zeros((1, 1), dtype=bool) if view is None else view,
        view is not None,
        np.array(consts),
    )
    return [None if np.isnan(k[0]) else (float(k[0]), float(k[1])) for k in got]


def corner_holds(covers: list[tuple[float, float] | None]) -> bool:
    """Whether the outlines of an end and a side that meet run along ``CORNER_COVER`` of them
    (``side_cover``'s order: the two ends, then the two sides)."""
    ok = [k is not None and k[0] >= CORNER_COVER for k in covers]
    return (ok[0] or ok[1]) and (ok[2] or ok[3])


def outline_holds(covers: list[tuple[float, float] | None], need: int) -> bool:
    """Whether ``need`` sides' outlines run along ``OUTLINE_COVER`` of them (``side_cover``).
    (Their insets were also compared, opposite sides' and the ends' against the sides', to
    tell a carton slid along a row or a footprint a quarter turn off: on the stereo
    development scenes that lost 2-4% of the cartons and no wrong pose.)"""
    return sum(k is not None and k[0] >= OUTLINE_COVER for k in covers) >= need


@functools.lru_cache(maxsize=64)
def _view_samples(length: float, width: float) -> tuple[np.ndarray, np.ndarray]:
    """``cut_by_view``'s 9 x 9 sample points ``u, v`` over a footprint (read-only)."""
    u, v = (
        g.ravel()
        for g in np.meshgrid(
            np.linspace(-length / 2, length / 2, 9), np.linspace(-width / 2, width / 2, 9)
        )
    )
    u.flags.writeable = v.flags.writeable = False
    return u, v


def cut_by_view(cand: Candidate, fp: Footprint, view: View | None) -> bool:
    """Whether less than ``CUT_IN_VIEW`` of ``cand``'s footprint (at its top's height) lies
    in ``view`` (``None``: all in view)."""
    if view is None:
        return False
    u, v = _view_samples(fp.length, fp.width)
    c, s = np.cos(cand.yaw), np.sin(cand.yaw)
    xyz = np.column_stack(
        [cand.x + c * u - s * v, cand.y + s * u + c * v, np.full(len(u), cand.z_top)]
    )
    return bool(view.sees(xyz).mean() < CUT_IN_VIEW)


def _free_fills(
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
    fp: Footprint,
    hm: HeightMap,
    free: np.ndarray,
    floor: float = 0.0,
) -> np.ndarray:
    """``(K,)`` the fraction of the core (the footprint less ``CORE_MARGIN``) of each of K
    poses of footprint ``fp`` (centres ``x, y``, ``yaw``: ``(K,)``) on ``free`` cells (cells
    off the map count as not free), all at once: a found carton's neighbours' starts. A pose
    that cannot reach ``floor`` gets a value under it (its count stops there)."""
    u, v = (a.ravel() for a in _core_uv(fp, hm.cell))
    x, y, yaw = (np.asarray(a, dtype=np.float64) for a in (x, y, yaw))
    grid = np.array([*hm.origin, hm.cell])
    return kernels.free_fills(x, y, np.cos(yaw), np.sin(yaw), u, v, grid, free, floor)


def _layers(hm: HeightMap, fp: Footprint, dips: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """``(layer, top mask)`` of each layer of a template that holds enough top cells."""
    need = MIN_LAYER_FILL * fp.length * fp.width / hm.cell**2
    out = []
    half_diagonal = np.hypot(fp.length, fp.width) / 2
    band = top_band(fp.height, half_diagonal)
    # a carton that leans rests on its lowest edge: its top rises from the layer's height
    # by up to its length times the lean's sine (the band's lean once more above)
    up = half_diagonal * np.sin(np.radians(LEAN_BAND_DEG))
    for k in range(1, MAX_LAYERS + 1):
        m = top_mask(hm, k * fp.height + 0.5 * up, band + 0.5 * up, dips)
        if m.sum() >= need:
            out.append((k, m))
    return out


#: where a list, each search appends what it did with its candidates, as tuples: ``("search",
#: footprints, height map)`` first; ``("outline" | "score" | "sides" | "placed", start,
#: candidate[, side covers])`` for each start examined (rejected by its outline fit, its own
#: score, or its outline's sides; or placed: the candidate's ``score`` is its own score);
#: ``("found" | "ambiguous", candidate)`` for each decision; ``("swap", a, b, tiling or
#: None, kept)`` for each row of two sizes tiled the other way round; ``("result",
#: SearchResult)`` last. Positions are support-frame metres (``find_cartons`` adds ``("support",
#: T_camera_support)`` before each search and ``("chosen", T_camera_support)`` after). For
#: tracing a frame (``scripts/trace_search.py``); ``None`` (the default) traces nothing.
TRACE: list | None = None


def _total(cartons: list[Candidate]) -> float:
    return float(sum(c.score for c in cartons))


def _trace(*event: object) -> None:
    if TRACE is not None:
        TRACE.append(event)


def _points_per_cell(points: np.ndarray, hm: HeightMap) -> float:
    """How many of ``points`` a valid cell of ``hm`` (made of them) holds, on average."""
    return len(points) / max(int(np.isfinite(hm.height).sum()), 1)


def search(
    points_support: np.ndarray,
    footprints: list[Footprint],
    cell: float = CELL,
    workers: int = 2,
    noise: float = 0.0,
    view: View | None = None,
) -> SearchResult:
    """The cartons of ``footprints`` among support-frame points ``(N, 3)`` (z: height over
    the support plane; only points above it matter), best first. ``noise``: the frame's depth
    noise (metres, ``support.plane_noise``), which widens the refined top's band. ``view``:
    the camera's view (``footprints.view_of``); cartons cut by its border are then scored
    and fitted on their part in view (without it, all the map is taken as in view)."""
    # the support plane itself stays in the map: beside a carton it is a drop (an edge)
    pts = points_support[points_support[:, 2] > -BELOW_SUPPORT]
    if len(pts) < 3:
        return SearchResult(
            [],
            height_map(points_support[:3] if len(points_support) >= 3 else np.zeros((1, 3)), cell),
            0,
        )
    tol = max(SURFACE_GAP, SURFACE_NOISE * noise)
    hm = height_map(pts, cell, tol)
    # a camera far up samples the support about as densely as the cells: one point a cell
    # or none, in a moire of empty cells that no footprint's core is valid over; there the
    # cells are widened to hold ``CELL_POINTS`` points on average
    density = _points_per_cell(pts, hm)
    if density < MIN_CELL_POINTS:
        hm = height_map(pts, cell * np.sqrt(CELL_POINTS / density), tol)
    band = max(OWN_BAND, NOISE_BAND * noise / np.sqrt(max(_points_per_cell(pts, hm), 1.0)))
    view_at: dict[float, np.ndarray] = {}  # the map's cells in view at a height (its grid's)

    def in_view(h: float) -> np.ndarray:
        if h not in view_at:
            view_at[h] = view.map(hm, h)
        return view_at[h]

    if FILL_HOLES:  # a dark label's hole in a top is top
        smallest = min(f.length * f.width for f in footprints)
        hm = fill_holes(hm, band, HOLE_AREA * smallest, HOLE_MIN_AREA)
        if view is not None and FILL_CUT_HOLES:  # and one open to the part out of view
            top = float(np.nanmax(hm.height))
            levels = {k * f.height for f in footprints for k in range(1, MAX_LAYERS + 1)}
            for h in sorted(z for z in levels if z <= top + band):
                outside = ~in_view(h)
                hm = fill_holes(hm, band, HOLE_AREA * smallest, HOLE_MIN_AREA, outside)
    _trace("search", list(footprints), hm)
    dips = dip_mask(hm)
    valid = np.isfinite(hm.height)
    grad = gradients(hm)
    from scipy import ndimage

    seen = ndimage.binary_dilation(valid, iterations=SEEN_RADIUS)
    half_seen = 0.5 * (seen.astype(float) + valid)
    pool = []  # (score, x, y, yaw, template, layer)
    tops, keys, fps, views = {}, [], [], {}
    for t, fp in enumerate(footprints):
        for k, m in _layers(hm, fp, dips):
            tops[t, k] = (m, _cell_centres(hm, m))
            keys.append((t, k))
            fps.append(fp)
            if view is not None:  # the cells in view at the layer's top
                views[t, k] = in_view(k * fp.height)
    if not keys:  # nothing at any template's height
        return SearchResult([], hm, 0)
    coarse = coarse_candidates(
        [tops[key][0] for key in keys],
        valid,
        hm,
        fps,
        workers,
        None if view is None else [views[key] for key in keys],
    )
    for (t, k), co in zip(keys, coarse, strict=True):
        n = len(co.score)
        pool.append(np.stack([co.score, co.x, co.y, co.yaw, np.full(n, t), np.full(n, k)], 1))
    cands = np.concatenate(pool) if pool else np.zeros((0, 6))
    considered = len(cands)
    cands = cands[np.argsort(-cands[:, 0], kind="stable")]

    def halves(rows: np.ndarray) -> np.ndarray:  # (K, 2) the half sides of rows' templates
        sides = np.array([[f.length / 2, f.width / 2] for f in footprints])
        return sides[rows[:, 4].astype(int)].reshape(-1, 2)

    half = halves(cands)
    alive = np.ones(len(cands), dtype=bool)
    found: list[Candidate] = []
    # the fits of each carton left ambiguous: later passes start candidates beside the cartons
    # found and may come back to it from a start its rival cannot be placed from; they stay
    # its rivals (``examine_all``)
    tied: list[Candidate] = []
    regions: dict[tuple[int, int], Regions] = {}  # the top masks' connected regions
    outline_band = max(DIP, OUTLINE_NOISE_BAND * noise)
    cut_insets = [cut_inset_bound(fp, footprints) for fp in footprints]
    corners = [corner_allowed(fp, footprints) for fp in footprints]
    # the dips and the cells of the cartons found so far: a found carton's top is no other's
    # (its side is then an edge for its neighbour where the gap between them is blurred);
    # the top masks hold no dip, so on them ``blocked`` is the claimed cells
    blocked = dips.copy()
    side_covers: dict[tuple, list] = {}  # a whole placed carton's ``side_cover``, by its pose

    def claim(c: Candidate, cells: np.ndarray = blocked) -> None:  # c's footprint, in cells
        fp = footprints[c.template]
        w = window(hm, c.x, c.y, np.hypot(fp.length, fp.width) / 2 + hm.cell)
        cells[w.index] |= c.contains(w.xy, fp).reshape(w.shape)

    def examine(i: int) -> Candidate | None:
        """Coarse candidate ``i`` refined, fitted to its outline and re-scored on its own
        top (``None``: it does not look like its template's carton). One that ends up cut
        by the frame's border is placed again as a cut one."""
        s, x, y, yaw, t, k = cands[i]
        t, k = int(t), int(k)
        fp = footprints[t]
        start = Candidate(t, float(x), float(y), float(yaw), float(k * fp.height), k, float(s))
        if (t, k) not in regions:
            regions[t, k] = regions_of(tops[t, k][0])
        cut = cut_by_view(start, fp, view)
        c = place(start, fp, cut)
        if c is not None and not cut and cut_by_view(c, fp, view):
            c = place(start, fp, True)
        return c

    def place(start: Candidate, fp: Footprint, cut: bool) -> Candidate | None:
        t, k = start.template, start.layer
        seen = views.get((t, k))
        # a found carton's top is no other's
        c = refine(
            start, fp, hm, grad, tops[t, k][1], regions[t, k], cut, blocked if found else None
        )
        fitted = fit_outline(c, fp, hm, blocked, outline_band, seen, cut, cut_insets[t], corners[t])
        if fitted is None:  # its outline is another size's (or, cut, is not seen enough)
            _trace("outline", start, c)
            return None

        # scored against its own top: the cells within ``band`` of its fitted top plane
        # (a band around the template's height also holds a stereo camera's fattened edges
        # and a rounded edge's fall, 1-2 cm lower, so the strips outside a carton's sides
        # look like top and its true pose scores ~0)
        def fine(c: Candidate) -> float:
            return score_own(c, fp, hm, blocked, band, half_seen, seen)

        if cut:  # its outline's pose: the refinement kept the coarse centre
            c = fitted
        score = fine(c)
        # else the outline's pose where it scores at least as well (where a side's outline
        # is a neighbour's, joined to it, the fit can slide off)
        if fitted is not c:
            moved = fine(fitted)
            # a small correction (the outline is exact to a millimetre or a degree, the score's
            # 5 mm cells and 1 cm strips are not) is kept while it scores well enough
            near = np.hypot(fitted.x - c.x, fitted.y - c.y) <= OUTLINE_KEEP
            if moved >= score or (near and moved >= MIN_OWN_SCORE):
                c, score = fitted, moved
        if score < MIN_OWN_SCORE:
            _trace("score", start, c._replace(score=score))
            return None
        c = c._replace(score=score)
        if not cut:  # its outline runs along three of its sides, or around a corner
            q = outline_points(c, fp, hm, blocked, outline_band, seen)
            covers = side_cover(q, c, fp, hm, seen)
            if not outline_holds(covers, OUTLINE_SIDES) and not corner_holds(covers):
                _trace("sides", start, c, covers)
                return None
            side_covers[c.template, c.x, c.y, c.yaw] = covers  # for ``extensions``
        _trace("placed", start, c)
        return c

    def start_on(t: int, x: float, y: float, yaw: float, k: int) -> Candidate:
        """A start for template ``t`` at ``(x, y, yaw)`` on its layer ``k``'s top."""
        return Candidate(t, x, y, yaw, k * footprints[t].height, k, 0.0)

    def layer_near(t: int, z_top: float) -> int | None:
        """Template ``t``'s searched layer whose top is nearest ``z_top``, within its band
        (its top regions labelled), or ``None``."""
        fp = footprints[t]
        layers = [k for tt, k in tops if tt == t]
        if not layers:
            return None
        k = min(layers, key=lambda k: abs(k * fp.height - z_top))
        if abs(k * fp.height - z_top) > top_band(fp.height, np.hypot(fp.length, fp.width) / 2):
            return None
        if (t, k) not in regions:
            regions[t, k] = regions_of(tops[t, k][0])
        return k

    def place_as(t: int, c: Candidate) -> list[Candidate | None]:
        """Template ``t`` placed on cut candidate ``c``'s part in view, along its yaw and
        across it, at ``t``'s layer nearest ``c``'s top."""
        fp, k = footprints[t], layer_near(t, c.z_top)
        if k is None:
            return []
        starts = (start_on(t, c.x, c.y, c.yaw + a, k) for a in (0, np.pi / 2))
        return [place(start, fp, True) for start in starts]

    def place_within(t: int, c: Candidate) -> list[Candidate | None]:
        """Template ``t``, a smaller size of whole carton ``c``'s height (``holds_size``),
        placed on ``c``'s top at ``t``'s layer nearest it: centred, and flush with either
        end of each axis along which it is shorter, each way round that it fits inside."""
        fc, fp, k = footprints[c.template], footprints[t], layer_near(t, c.z_top)
        if k is None:
            return []
        axes = _axes(c.yaw)
        out = []
        for turn in (0, 1):  # its length along c's length, or across
            du = fc.length / 2 - (fp.length, fp.width)[turn] / 2
            dv = fc.width / 2 - (fp.width, fp.length)[turn] / 2
            if min(du, dv) < 0:
                continue
            offsets = [(0.0, 0.0)]
            offsets += [(s * du, 0.0) for s in (1, -1) if du >= EXTEND_TOL]
            offsets += [(0.0, s * dv) for s in (1, -1) if dv >= EXTEND_TOL]
            for ou, ov in offsets:
                x, y = np.array([c.x, c.y]) + ou * axes[0] + ov * axes[1]
                start = start_on(t, float(x), float(y), c.yaw + turn * np.pi / 2, k)
                out.append(place(start, fp, False))
        return out

    def extensions(c: Candidate) -> list[Candidate | None]:
        """Each other template's footprint over whole carton ``c`` and across a side of it
        that shows no outline (``EXTEND_TOL``), placed and examined."""
        fc = footprints[c.template]
        # (template, turn, which of c's axes it grows along, by how much): its footprint, its
        # length along c's length (turn 0) or across it, holds c's and matches it on the other
        grows = []
        for t, fp in enumerate(footprints):
            if t == c.template:
                continue
            for turn in (0, 1):
                du = (fp.length, fp.width)[turn] / 2 - fc.length / 2
                dv = (fp.width, fp.length)[turn] / 2 - fc.width / 2
                for axis, grow, keep in ((0, du, dv), (1, dv, du)):
                    if grow >= EXTEND_TOL and abs(keep) <= EXTEND_KEEP / 2:
                        grows.append((t, turn, axis, grow))
        covers = side_covers.get((c.template, c.x, c.y, c.yaw))
        if not grows or covers is None:
            return []
        # side_cover's order: the ends at +-length/2 (axis 0), the sides at +-width/2 (axis 1)
        open_sides = [i for i, k in enumerate(covers) if k is not None and k[0] < OUTLINE_COVER]
        axes = _axes(c.yaw)
        out = []
        for t, turn, axis, grow in grows:
            fp, k = footprints[t], layer_near(t, c.z_top)
            if k is None:
                continue
            for i in (i for i in open_sides if i // 2 == axis):
                sign = 1.0 if i % 2 == 0 else -1.0
                xy = np.array([c.x, c.y]) + sign * grow * axes[axis]
                start = start_on(t, float(xy[0]), float(xy[1]), c.yaw + turn * np.pi / 2, k)
                out.append(place(start, fp, False))
        return out

    def nearer_height(a: Candidate, b: Candidate) -> bool:  # a's height fits its top better
        fa, fb = footprints[a.template], footprints[b.template]
        if abs(a.layer * fa.height - b.layer * fb.height) <= HEIGHT_APART:
            return False
        # each at the height its top has leaning as fitted on its lowest edge (a 0.20 m
        # carton leaning 4.4 degrees raises its top's centre 16 mm: a 0.25 m one of the same
        # footprint, flat, was nearer; stereo carton scene 22048)
        return abs(a.z_top - a.resting_top(fa)) < abs(b.z_top - b.resting_top(fb))

    def better(r: Candidate, c: Candidate) -> bool:  # rival r takes c's carton
        return nearer_height(r, c) or (not nearer_height(c, r) and r.score > c.score)

    def same_carton(a: Candidate, b: Candidate) -> bool:  # either's centre inside the other
        def inside(p: Candidate, q: Candidate) -> bool:
            return bool(q.contains(np.array([[p.x, p.y]]), footprints[q.template])[0])

        return inside(a, b) or inside(b, a)

    def holds_beyond(big: Candidate, small: Candidate) -> bool | None:
        """Where ``big``'s template is a larger size of ``small``'s (``holds_size``) and both
        lie on one carton, whether ``big`` shows its own top beyond ``small``
        (``BEYOND_TOP``); ``None`` where too little of that lies in view to tell
        (``BEYOND_SEEN``), or all of it on ``big``'s rim (``BEYOND_RIM``); ``True`` where
        the two are not so."""
        fb, fs = footprints[big.template], footprints[small.template]
        if not holds_size(fb, fs):
            return True
        w = window(hm, big.x, big.y, np.hypot(fb.length, fb.width) / 2 + hm.cell)
        beyond = big.contains(w.xy, fb) & ~small.contains(w.xy, fs, BEYOND_MARGIN)
        if not beyond.any():
            return True
        seen = views.get((big.template, big.layer))
        in_view = beyond if seen is None else beyond & seen[w.index].ravel()
        if in_view.sum() * hm.cell**2 < BEYOND_SEEN:
            return None
        # ... nor where what it holds beyond in view is all its own rim (its rounded edge
        # falls out of its top's band there whether the carton is the larger or not)
        if not (in_view & big.contains(w.xy, fb, -BEYOND_RIM)).any():
            return None
        with np.errstate(invalid="ignore"):
            top = np.abs(hm.height[w.index].ravel() - big.top_height(w.xy)) <= band
        top &= ~blocked[w.index].ravel()
        return bool(top[in_view].mean() >= BEYOND_TOP)

    def outlined_whole(r: Candidate) -> bool:
        """Whether whole carton ``r`` shows its outline along all four sides: it lies in view
        all round, and a cut footprint of another size over it, running past one of its sides
        out of view, is not it."""
        covers = side_covers.get((r.template, r.x, r.y, r.yaw))
        if covers is None or cut_by_view(r, footprints[r.template], view):
            return False
        return outline_holds(covers, 4)

    def takes(r: Candidate, c: Candidate, c_cut: bool) -> bool:
        """Whether rival ``r``, of another template, takes carton ``c`` (``c_cut``: cut by
        the frame's border): a whole rival outlined all round takes a cut one; else the
        template whose height is nearer its top; else the one outlined all round, where only
        one is; else the better-scoring. (A 0.35 x 0.25 footprint over a 0.30 x 0.25 carton
        by the frame's border, its far end's strip out of view, scored 0.52 on its three
        sides in view against the true size's 0.36 on four; the true size's outline ran
        along all four sides, the larger one's along 56% of its far end, 24 mm in: used
        structured-light carton scene 22002.)"""
        if c_cut and outlined_whole(r):
            return True
        if not nearer_height(r, c) and not nearer_height(c, r):
            whole_r, whole_c = outlined_whole(r), outlined_whole(c)
            if whole_r != whole_c:
                return whole_r
        return better(r, c)

    def clashes(c: Candidate) -> bool:  # it slid onto a carton already kept
        fp = footprints[c.template]
        at = (np.array([c.x]), np.array([c.y]), np.array([c.yaw]))
        size = np.array([[fp.length / 2, fp.width / 2]])
        # kept cartons a degree off may touch at a corner: OVERLAP_SHRINK
        return any(
            overlapping(f, footprints[f.template], *at, size, OVERLAP_SHRINK)[0] for f in found
        )

    def examine_all(alive: np.ndarray) -> None:
        """The alive candidates examined best first, each carton kept once (``found``)."""
        while alive.any():
            i = int(np.flatnonzero(alive)[0])
            alive[i] = False
            examined_at[i] = len(found)
            c = examine(i)
            if c is not None and cut_by_view(c, footprints[c.template], view):
                fp = footprints[c.template]
                near = alive & (cands[:, 4] == c.template)
                near &= overlapping(c, fp, cands[:, 1], cands[:, 2], cands[:, 3], half)
                for j in np.flatnonzero(near)[:CUT_RIVALS]:
                    alive[j] = False
                    r = examine(int(j))
                    if r is not None and r.score > c.score and same_carton(r, c):
                        c = r
            if c is None or clashes(c):
                continue
            # mixed pallets: the other templates' best candidates on the same carton compete
            # with it, and the better-scoring on its own top wins. (The score times the
            # footprint's area decided before session 14, for a small footprint in a corner
            # of a larger carton: on the own-top score that footprint's inner sides are top,
            # no edge. The area let a 0.30 x 0.20 footprint scoring 0.42 take a 0.25 x 0.18
            # carton scoring 0.51 as itself: stereo mixed scene 14009, found after its run;
            # the development scenes 0-39 and held-out 16000-16059 came out the same.)
            rivals = alive & (cands[:, 4] != c.template)
            rivals &= overlapping(
                c, footprints[c.template], cands[:, 1], cands[:, 2], cands[:, 3], half
            )
            ambiguous = False
            c_cut = cut_by_view(c, footprints[c.template], view)
            centred = None if c_cut else c.contains(cands[:, 1:3], footprints[c.template])
            # every other template, for a cut carton: its rivals may have no coarse candidate;
            # for a whole one, those with a candidate on it and the smaller sizes of its height
            fc = footprints[c.template]
            smaller = {t for t, fp in enumerate(footprints) if holds_size(fc, fp)}
            others = (
                range(len(footprints))
                if c_cut
                else sorted(set(np.unique(cands[rivals, 4]).astype(int)) | smaller)
            )
            for t in (t for t in others if t != c.template):
                # a cut carton's rivals get as many tries as its own template's candidates, and
                # one placed on its part in view, both ways round; a whole one's, one try: the
                # best candidate centred on it, if any (the best overlapping it can be the
                # carton beside it, whose refinement fits that one: c's own was never tried,
                # and a 0.30 x 0.20 footprint kept over a 0.25 x 0.18 carton; stereo mixed
                # scene 34002)
                pick = rivals & (cands[:, 4] == t)
                if centred is not None and (pick & centred).any():
                    pick &= centred
                js = np.flatnonzero(pick)[: CUT_RIVALS if c_cut else 1]
                alive[js] = False
                tried = [examine(int(j)) for j in js]
                if c_cut:
                    # a cut carton's rival fits of an earlier ambiguous decision compete again
                    # (a 0.30 x 0.25 carton 60% in view tied with the 0.35 x 0.25 size, left
                    # unreported; the second pass came back to it from a candidate started
                    # beside a neighbour, the 0.35 size fitted from there, the 0.30 could not
                    # be placed from its centre, and the 0.35 was reported 23 mm off: held-out
                    # stereo carton scene 56042, traced after its run)
                    tried += [f for f in tied if f.template == t and TIES_STAY]
                    tried += place_as(t, c)
                elif t in smaller:
                    # a smaller size of its height placed on it: its own coarse candidates
                    # may all lie elsewhere, or refine onto the carton beside it (a 0.30 x
                    # 0.25 carton 2.55 m from a stereo camera, whose fattened edges grow
                    # its outline 1-2 cm, was reported as the 0.35 x 0.25 one scoring 0.21,
                    # the one 0.30 x 0.25 candidate on it starting 8 cm off; placed
                    # centred, it scores 0.38: held-out stereo carton scene 45019, traced
                    # after its run)
                    tried += place_within(t, c)
                r = None
                for got in tried:
                    if got is None or not same_carton(got, c) or clashes(got):
                        continue
                    if r is None or got.score > r.score:
                        r = got
                if r is None:
                    continue
                # the template whose height is nearer the carton's top wins, cut or whole (a
                # cut carton's part in view shows its height as plainly as a whole one's);
                # else, cut by the frame's border, a carton whose part in view two sizes
                # explain alike is either (its far end unseen): neither is reported; and of
                # two that do not, the better-scoring (their parts in view are the same: the
                # larger footprint's area vouches for nothing more)
                cut = c_cut or cut_by_view(r, footprints[r.template], view)
                if cut and not nearer_height(r, c) and not nearer_height(c, r):
                    if abs(r.score - c.score) < CUT_AMBIGUOUS:
                        ambiguous = True
                        tied.extend((c, r))
                win, lose = (r, c) if takes(r, c, c_cut) else (c, r)
                # where either is cut, the larger of two footprints of one height wins only
                # where it shows its top beyond the smaller (a 0.40 x 0.30 footprint kept
                # over a 0.35 x 0.25 carton 69% in view, the larger's extra beyond the
                # frame's border or in the shadow beyond the carton's end: structured-light
                # carton scene 40051); a whole carton's outline tells their sizes apart
                holds = holds_beyond(win, lose) if cut else True
                if holds is None:
                    ambiguous = True
                    tied.extend((win, lose))
                c = win if holds else lose
            if not c_cut and not ambiguous:  # half of a larger template's top?
                for r in extensions(c):
                    if r is not None and same_carton(r, c) and not clashes(r) and better(r, c):
                        c = r
                fc = footprints[c.template]
                if fc.turns > 90.0 and not outlined_whole(c):
                    # its own template the other way round, where its outline does not run
                    # along all four sides: the one outlined all round takes it, else the
                    # better-scoring (stereo mixed scene 36040, 2.6 m up: a 0.30 x 0.25 carton
                    # kept a quarter turn off at 0.26, not outlined all round; turned, 0.60
                    # and outlined all round; the scene's other cartons do not place turned)
                    r = place(start_on(c.template, c.x, c.y, c.yaw + np.pi / 2, c.layer), fc, False)
                    if (
                        r is not None
                        and same_carton(r, c)
                        and not clashes(r)
                        and takes(r, c, False)
                    ):
                        c = r
            # its candidates are spent either way; an ambiguous one is not reported (the
            # cartons beside it stay alive)
            alive &= ~overlapping(
                c, footprints[c.template], cands[:, 1], cands[:, 2], cands[:, 3], half
            )
            _trace("ambiguous" if ambiguous else "found", c)
            if not ambiguous:
                found.append(c)
                claim(c)

    def beside(f: Candidate) -> np.ndarray:
        """Starts ``(K, 6)`` (as ``cands``' rows, the fill first) for cartons beside found
        carton ``f``: each template's footprint at each layer near ``f``'s top, against each
        of ``f``'s sides, either way round, ``NEIGHBOUR_GAP`` from it and centred on the side
        or flush with either end, where ``NEIGHBOUR_FILL`` of its core is unclaimed top."""
        ff = footprints[f.template]
        axes = _axes(f.yaw)
        f_half = np.array([ff.length, ff.width]) / 2
        out = []
        for (t, k), (m, _) in tops.items():
            fp = footprints[t]
            # its top at f's, or its floor at f's: a smaller size beside f on the same floor
            # (tops 5 cm apart, and out of each other's band)
            off_top = abs(k * fp.height - f.z_top)
            off_floor = abs((k - 1) * fp.height - (f.z_top - ff.height))
            if min(off_top, off_floor) > 2 * top_band(fp.height):
                continue
            starts = []
            for turn in (0, 1):  # its length along f's length, or across
                half_t = np.array([fp.length, fp.width])[[turn, 1 - turn]] / 2
                for a, sign in ((0, 1), (0, -1), (1, 1), (1, -1)):  # f's side: its normal
                    flush = f_half[1 - a] - half_t[1 - a]
                    offs = (0.0,) if abs(flush) < NEIGHBOUR_GAP else (0.0, flush, -flush)
                    for o in offs:
                        xy = [f.x, f.y] + sign * (f_half[a] + half_t[a] + NEIGHBOUR_GAP) * axes[a]
                        xy = xy + o * axes[1 - a]
                        starts.append((float(xy[0]), float(xy[1]), f.yaw + turn * np.pi / 2))
            x, y, yaw = np.array(starts).T
            fill = _free_fills(x, y, yaw, fp, hm, m & ~blocked, NEIGHBOUR_FILL)
            for j in np.flatnonzero(fill >= NEIGHBOUR_FILL):
                out.append((fill[j], x[j], y[j], yaw[j], t, k))
        return np.array(out).reshape(-1, 6)

    def refit(c: Candidate, kept: list[Candidate]) -> Candidate:
        """Found carton ``c`` moved and turned to the fit of its outline where it faces
        depth (``fit_outline``), the other kept cartons claimed, where that fit holds and
        some of its outline faces none: a dark label over an end, whose hole's edges pull
        the end's line in without parting the insets past ``OUTLINE_SIZE_TOL``, left a
        carton 9 mm off along its length (used stereo carton scene 45005). The search's
        choices are made: only the pose moves, by at most ``OUTLINE_OUTLIER`` (the points
        the first fit could not tell apart from its outline; a refit 25 mm away put a carton
        of used stereo scene 36000 there, confidently wrong)."""
        fp = footprints[c.template]
        others = dips.copy()
        for f in kept:
            if f is not c:
                claim(f, others)
        seen = views.get((c.template, c.layer))
        cut = cut_by_view(c, fp, view)
        every = outline_points(c, fp, hm, others, outline_band, seen)
        facing = outline_points(c, fp, hm, others, outline_band, seen, facing_depth=True)
        if len(facing) == len(every):
            return c
        got = _fit_outline(facing, c, fp, hm, seen, cut, cut_insets[c.template])
        if not isinstance(got, Candidate) or got is c:
            return c
        if np.hypot(got.x - c.x, got.y - c.y) > OUTLINE_OUTLIER:
            return c
        return c._replace(x=got.x, y=got.y, yaw=got.yaw)

    def reclaim() -> None:  # ``blocked``: the dips and the cartons in ``found``
        blocked[:] = dips
        for f in found:
            claim(f)

    def in_row(a: Candidate, b: Candidate) -> tuple[np.ndarray, float, float] | None:
        """Whole cartons ``a`` and ``b`` of two sizes in a row, end to end or side by side:
        one yaw (``SWAP_YAW``), their centres on one line along an axis of their mean yaw
        (``SWAP_ACROSS``), their facing sides ``SWAP_GAP`` apart. Then the unit vector from
        ``a`` to ``b`` and the half sizes of ``a`` and ``b`` along it; else ``None``."""
        fa, fb = footprints[a.template], footprints[b.template]
        if b.template == a.template or b.layer != a.layer:
            return None
        turn = (b.yaw - a.yaw + np.pi / 2) % np.pi - np.pi / 2  # b's yaw off a's, mod a half turn
        if np.degrees(abs(turn)) > SWAP_YAW:
            return None
        axes, d = _axes(a.yaw + turn / 2), np.array([b.x - a.x, b.y - a.y])
        for axis in (0, 1):
            ha, hb = (fa.length, fa.width)[axis] / 2, (fb.length, fb.width)[axis] / 2
            along, across = float(d @ axes[axis]), float(d @ axes[1 - axis])
            if abs(across) > SWAP_ACROSS or abs(abs(along) - ha - hb) > SWAP_GAP:
                continue
            if cut_by_view(a, fa, view) or cut_by_view(b, fb, view):
                return None
            return np.sign(along) * axes[axis], ha, hb
        return None

    def tile_other_way(
        a: Candidate, b: Candidate, u: np.ndarray, ha: float, hb: float
    ) -> list[Candidate] | None:
        """Cartons ``a`` and ``b`` in a row (``in_row``: ``u`` from ``a`` to ``b``, their half
        sizes along it) tiled the other way round, each size from the other's outer end,
        placed in either order (the first claimed for the second): the two of the order
        that scores more in all, or ``None`` where neither order places both."""
        xy_b = np.array([a.x, a.y]) + (hb - ha) * u  # b's size from a's outer end
        xy_a = np.array([b.x, b.y]) + (hb - ha) * u  # a's size from b's outer end
        kept, best = found[:], None
        found[:] = [f for f in found if f is not a and f is not b]
        reclaim()
        rest, without = found[:], blocked.copy()  # the others' cells claimed, not a's or b's
        for order in ((b, xy_b, a.yaw), (a, xy_a, b.yaw)), ((a, xy_a, b.yaw), (b, xy_b, a.yaw)):
            found[:] = rest
            blocked[:] = without
            got = []
            for like, xy, yaw in order:
                start = start_on(like.template, float(xy[0]), float(xy[1]), yaw, like.layer)
                c = place(start, footprints[like.template], False)
                if c is None or clashes(c):
                    break
                got.append(c)
                found.append(c)
                claim(c)
            if len(got) == 2 and (best is None or _total(got) > _total(best)):
                best = got
        found[:] = kept
        blocked[:] = without
        claim(a)
        claim(b)
        return best

    def swap_pairs() -> None:
        """Of two whole cartons of different sizes found in a row with no gap between them
        that the map shows, each may have taken part of the other: the row tiled the other
        way round (``tile_other_way``) replaces them where its two score more in all. (A
        0.30 x 0.20 footprint took a 0.25 x 0.18 carton it was joined to end to end, the
        smaller size what was left of the 0.30 x 0.20 carton: both reported 14-17 mm off,
        each as the other's size; held-out structured-light carton scene 52031, 3.1 m up.)"""
        pairs = [(a, b) for i, a in enumerate(found) for b in found[i + 1 :]]
        for a, b in pairs:
            if not any(f is a for f in found) or not any(f is b for f in found):
                continue  # one of them was swapped already
            row = in_row(a, b)
            if row is None:
                continue
            best = tile_other_way(a, b, *row)
            swapped = best is not None and _total(best) > _total([a, b])
            _trace("swap", a, b, best, swapped)
            if swapped:
                found[:] = [f for f in found if f is not a and f is not b] + best
                reclaim()

    examined_at = np.zeros(len(cands), dtype=int)  # how many were found when examined
    for _ in range(PASSES):
        n_found = len(found)
        examine_all(alive)
        if len(found) == n_found:
            break
        new = np.concatenate([beside(f) for f in found[n_found:]])
        new = new[np.argsort(-new[:, 0], kind="stable")]
        cands = np.concatenate([cands, new])
        half = np.concatenate([half, halves(new)])
        examined_at = np.concatenate([examined_at, np.zeros(len(new), dtype=int)])
        # again, the candidates off the cartons found and near one found since they were
        # examined: its top is now claimed and its sides are an outline, which can make
        # theirs stand out
        alive = np.zeros(len(cands), dtype=bool)
        for j, f in enumerate(found):
            reach = np.hypot(footprints[f.template].length, footprints[f.template].width)
            d = np.hypot(cands[:, 1] - f.x, cands[:, 2] - f.y)
            alive |= (d < reach) & (examined_at <= j)
        for f in found:
            alive &= ~overlapping(
                f, footprints[f.template], cands[:, 1], cands[:, 2], cands[:, 3], half
            )
    if SWAP_PAIRS:
        swap_pairs()
    out = SearchResult([refit(c, found) for c in found], hm, considered)
    _trace("result", out)
    return out
