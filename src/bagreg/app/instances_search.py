"""Multi-instance footprint search: find the carton the templates explain best, claim it, repeat.

``search`` runs ``footprints``' coarse search for every template and layer, then greedily
takes the best-scoring candidate, refines it on the full-resolution height map (``refine``),
keeps it and drops every candidate whose core overlaps it, until none is left over
``footprints.MIN_SCORE``. Mixed pallets: the candidates of all templates compete in one list,
so each carton is reported once, with the template that scores best on it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bagreg.app.footprints import (
    CELL,
    CORE_MARGIN,
    DIP,
    FILL_WEIGHT,
    MIN_VALID,
    OVERLAP_SHRINK,
    SEEN_RADIUS,
    STRIP,
    Candidate,
    Footprint,
    HeightMap,
    coarse_candidates,
    dip_mask,
    height_map,
    top_mask,
)
from bagreg.app.support import top_band

#: a refined candidate is re-scored on the cells within this of its own top plane (metres),
#: or ``NOISE_BAND`` times the frame's depth noise where that is more, and kept when it scores
#: at least ``MIN_OWN_SCORE``: chosen on the scene renderer's cartons (seeds 0-19, both
#: sensors; measured with a variant that also turned each carton to its best-scoring yaw),
#: where the right ones scored p5 0.20-0.31 (median 0.5) and 7 of the 12 wrong ones
#: 0.11-0.19. (That yaw was not kept: coarser than the refinement's, 15-23 of the test
#: pallet's 260 cartons over 2 deg against 4.)
OWN_BAND, NOISE_BAND, MIN_OWN_SCORE = 0.015, 2.5, 0.2
#: a top region whose area is within this range of a footprint's is that footprint's carton
#: alone (its rounded edges and labels make it a little smaller than the footprint)
REGION_AREA = (0.6, 1.1)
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
#: layers searched at most (cartons on cartons of the same kind)
MAX_LAYERS = 3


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
    ha = np.array([fp.length / 2, fp.width / 2]) - shrink
    hb = np.maximum(half - shrink, 0.0)
    ua = np.array([np.cos(cand.yaw), np.sin(cand.yaw)])
    va = np.array([-ua[1], ua[0]])
    ub = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    vb = np.stack([-ub[:, 1], ub[:, 0]], axis=1)
    d = np.stack([x - cand.x, y - cand.y], axis=1)
    sep = np.zeros(len(x), dtype=bool)
    for axis in (np.broadcast_to(ua, ub.shape), np.broadcast_to(va, ub.shape), ub, vb):

        def proj(v: np.ndarray, axis: np.ndarray = axis) -> np.ndarray:
            return np.abs((v * axis).sum(axis=1))

        reach = ha[0] * proj(ua) + ha[1] * proj(va) + hb[:, 0] * proj(ub) + hb[:, 1] * proj(vb)
        sep |= proj(d) > reach
    return ~sep


def score_at(
    cand: Candidate, fp: Footprint, hm: HeightMap, top: np.ndarray, edge: np.ndarray
) -> float:
    """``score_maps``' score of one footprint at ``cand``'s pose, on the full-resolution
    ``top`` (bool) and ``edge`` (float, as ``score_maps``') maps, sampled every cell."""
    c, s = np.cos(cand.yaw), np.sin(cand.yaw)
    R = np.array([[c, s], [-s, c]])  # footprint (u, v) -> support (x, y): p = (u, v) @ R

    def look(u: np.ndarray, v: np.ndarray, m: np.ndarray) -> np.ndarray:
        xy = np.stack([u.ravel(), v.ravel()], axis=1) @ R + [cand.x, cand.y]
        rc = hm.cell_of(xy)
        ok = (rc >= 0).all(axis=1) & (rc[:, 0] < m.shape[0]) & (rc[:, 1] < m.shape[1])
        out = np.zeros(len(xy), dtype=float)
        out[ok] = m[rc[ok, 0], rc[ok, 1]]
        return out

    hl, hw, step = fp.length / 2, fp.width / 2, hm.cell
    u, v = np.meshgrid(
        np.arange(-hl + CORE_MARGIN, hl - CORE_MARGIN, step) + step / 2,
        np.arange(-hw + CORE_MARGIN, hw - CORE_MARGIN, step) + step / 2,
    )
    t, val = look(u, v, top), look(u, v, np.isfinite(hm.height))
    if val.sum() < MIN_VALID * val.size:
        return -np.inf
    off = np.arange(0.0, STRIP, step) + step / 2
    along_l, along_w = np.arange(-hl, hl, step) + step / 2, np.arange(-hw, hw, step) + step / 2
    sides = []
    for sign in (-1.0, 1.0):
        a, o = np.meshgrid(along_l, sign * (hw + off))
        sides.append(look(a, o, edge).mean())
        o, a = np.meshgrid(sign * (hl + off), along_w)
        sides.append(look(o, a, edge).mean())
    lowest = np.sort(sides)[:2].mean()
    return float(lowest - FILL_WEIGHT * (1.0 - t.sum() / val.sum()))


class TopCells(NamedTuple):
    """The top cells of one template's layer: their centres ``xy`` ``(K, 2)`` and heights."""

    xy: np.ndarray
    z: np.ndarray


class SearchResult(NamedTuple):
    """What ``search`` found: the kept candidates (best first), the height map, and how many
    coarse candidates were considered."""

    found: list[Candidate]
    height_map: HeightMap
    considered: int


def _cell_centres(hm: HeightMap, mask: np.ndarray) -> TopCells:
    i, j = np.nonzero(mask)
    xy = hm.origin + (np.stack([j, i], axis=1) + 0.5) * hm.cell
    return TopCells(xy, hm.height[i, j])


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


def _edge_yaw(cand: Candidate, fp: Footprint, hm: HeightMap, grad: Gradients) -> float:
    """The yaw (radians, the equivalent nearest ``cand.yaw`` modulo 90 degrees) of the edges
    around ``cand``: the fourfold mean direction of the height gradients on a band about its
    sides that point into it (its own rounded edges and drops, not its neighbours', whose
    gradients point away), weighted by their squared magnitude."""
    half = np.hypot(fp.length, fp.width) / 2 + EDGE_BAND
    lo = hm.cell_of(np.array([[cand.x - half, cand.y - half]]))[0]
    hi = hm.cell_of(np.array([[cand.x + half, cand.y + half]]))[0] + 1
    lo, hi = np.maximum(lo, 0), np.minimum(hi, hm.height.shape)
    i, j = np.mgrid[lo[0] : hi[0], lo[1] : hi[1]]
    xy = hm.origin + (np.stack([j.ravel(), i.ravel()], axis=1) + 0.5) * hm.cell
    band = cand.contains(xy, fp, EDGE_BAND) & ~cand.contains(xy, fp, -EDGE_BAND)
    gx, gy = grad.gx[i.ravel(), j.ravel()][band], grad.gy[i.ravel(), j.ravel()][band]
    inward = (gx * (cand.x - xy[band, 0]) + gy * (cand.y - xy[band, 1])) > 0
    gx, gy = gx[inward], gy[inward]
    w = gx**2 + gy**2
    if w.sum() <= 0:
        return cand.yaw
    theta = np.arctan2(gy, gx)
    phi = 0.25 * np.arctan2((w * np.sin(4 * theta)).sum(), (w * np.cos(4 * theta)).sum())
    return cand.yaw + float((phi - cand.yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4)


def refine(
    cand: Candidate,
    fp: Footprint,
    hm: HeightMap,
    grad: Gradients,
    cells: TopCells,
    regions: np.ndarray | None = None,
) -> Candidate:
    """``cand`` with its centre at the centroid of its top cells (those inside it within
    ``DIP`` of its top's plane: a carton's top less its rounded edges is symmetric about its
    centre, whatever lies around it) and its yaw that of their major axis (``_moment_yaw``),
    within ``REFINE_YAW`` of the starting yaw; alternated ``REFINE_ROUNDS`` times. Its top is
    a plane (``z_top`` over its centre, ``slope``: a carton may lean), fitted to its top cells.

    ``regions``: the connected regions of the top mask (``scipy.ndimage.label``). Where the
    region under the candidate's core has about a footprint's area (dips or drops all round
    it: an isolated carton, or one whose gaps show), the start is that region's centroid and
    major axis: the coarse search's yaw can be well off on such a carton, whose score barely
    changes with yaw."""
    fixed_yaw = False
    if regions is not None:
        start = _region_start(cand, fp, hm, regions)
        fixed_yaw, cand = start is not cand, start
    near = np.hypot(*(cells.xy - [cand.x, cand.y]).T) <= np.hypot(fp.length, fp.width) / 2 + 0.05
    xy, z = cells.xy[near], cells.z[near]
    yaw0, lim = cand.yaw, np.radians(REFINE_YAW)
    inside = cand.contains(xy, fp)
    if inside.sum() < 10:
        return cand
    cand = _top_plane(cand._replace(z_top=float(np.median(z[inside]))), xy[inside], z[inside])
    for _ in range(REFINE_ROUNDS):
        inside = cand.contains(xy, fp, margin=OWN_MARGIN)
        inside &= np.abs(z - cand.top_height(xy)) <= DIP
        if inside.sum() < 10:
            return cand
        cx, cy = xy[inside].mean(axis=0)
        cand = _top_plane(cand._replace(x=float(cx), y=float(cy)), xy[inside], z[inside])
        if fixed_yaw:  # the region's own yaw: the edges' gradients would only blur it
            continue
        yaw = _edge_yaw(cand, fp, hm, grad)
        cand = cand._replace(yaw=float(np.clip(yaw, yaw0 - lim, yaw0 + lim)))
    return cand


def _region_start(cand: Candidate, fp: Footprint, hm: HeightMap, regions: np.ndarray) -> Candidate:
    """``cand`` moved to the centroid and turned to the major axis of the top region under
    its core, when that region's area is ``REGION_AREA`` of its footprint's (else as it is)."""
    half = np.hypot(fp.length, fp.width) / 2
    lo = np.maximum(hm.cell_of(np.array([[cand.x - half, cand.y - half]]))[0], 0)
    hi = np.minimum(hm.cell_of(np.array([[cand.x + half, cand.y + half]]))[0] + 1, regions.shape)
    i, j = np.mgrid[lo[0] : hi[0], lo[1] : hi[1]]
    xy = hm.origin + (np.stack([j.ravel(), i.ravel()], axis=1) + 0.5) * hm.cell
    lab = regions[i.ravel(), j.ravel()]
    core = lab[cand.contains(xy, fp, -CORE_MARGIN) & (lab > 0)]
    if len(core) == 0:
        return cand
    own = int(np.bincount(core).argmax())
    region = np.argwhere(regions == own)
    area = len(region) * hm.cell**2 / (fp.length * fp.width)
    if not REGION_AREA[0] <= area <= REGION_AREA[1]:
        return cand
    rxy = hm.origin + (region[:, ::-1] + 0.5) * hm.cell
    c = cand._replace(x=float(rxy[:, 0].mean()), y=float(rxy[:, 1].mean()))
    return c._replace(yaw=fit_yaw(rxy - [c.x, c.y], fp, cand.yaw, 0.5 * fp.turns))


def fit_yaw(xy: np.ndarray, fp: Footprint, yaw: float, span: float) -> float:
    """The yaw (radians) within ``span`` degrees of ``yaw`` at which the footprint, centred
    on the origin, holds the most of the cells ``xy`` ``(N, 2)`` (a region's cells about its
    centroid): 1-degree steps, then 0.1 degrees about the best; of equal counts, the middle.
    Unlike the region's second moments, the footprint's known size tells a nearly square
    top's yaw (its corners stick out when it is turned)."""

    def best(yaws: np.ndarray) -> float:
        c, s = np.cos(yaws), np.sin(yaws)
        u = xy[:, :1] * c + xy[:, 1:] * s  # (N, K) along each yaw
        v = -xy[:, :1] * s + xy[:, 1:] * c
        count = ((np.abs(u) <= fp.length / 2) & (np.abs(v) <= fp.width / 2)).sum(axis=0)
        top = np.flatnonzero(count == count.max())
        return float(yaws[top].mean()) if np.ptp(top) <= len(top) else float(yaws[top[0]])

    coarse = best(yaw + np.radians(np.arange(-span, span + 0.5, 1.0)))
    return best(coarse + np.radians(np.arange(-1.0, 1.05, 0.1)))


def _own_top(
    cand: Candidate, fp: Footprint, hm: HeightMap, dips: np.ndarray, band: float
) -> np.ndarray:
    """``(R, C)`` bool: cells within ``band`` of ``cand``'s top plane and not in a dip, in the
    window ``score_at`` looks at (its footprint and strips); False elsewhere."""
    out = np.zeros(hm.height.shape, dtype=bool)
    half = np.hypot(fp.length, fp.width) / 2 + STRIP + hm.cell
    lo = np.maximum(hm.cell_of(np.array([[cand.x - half, cand.y - half]]))[0], 0)
    hi = np.minimum(hm.cell_of(np.array([[cand.x + half, cand.y + half]]))[0] + 1, out.shape)
    if (hi <= lo).any():
        return out
    i, j = np.mgrid[lo[0] : hi[0], lo[1] : hi[1]]
    xy = hm.origin + (np.stack([j.ravel(), i.ravel()], axis=1) + 0.5) * hm.cell
    win = (slice(lo[0], hi[0]), slice(lo[1], hi[1]))
    with np.errstate(invalid="ignore"):
        near = np.abs(hm.height[win].ravel() - cand.top_height(xy)) <= band
    out[win] = near.reshape(i.shape) & ~dips[win]
    return out


def _top_plane(cand: Candidate, xy: np.ndarray, z: np.ndarray) -> Candidate:
    """``cand`` with its top's plane (``z_top`` over its centre, ``slope``) fitted by least
    squares to top cells ``xy`` ``(K, 2)``, ``z`` ``(K,)``, then again on those within ``DIP``
    of the first fit; a slope steeper than ``support.MAX_TILT_DEG`` is no resting package's
    and leaves the top level at the cells' median."""
    from bagreg.app.support import MAX_TILT_DEG

    keep = np.ones(len(z), dtype=bool)
    for _ in range(2):
        if keep.sum() < 10:
            break
        a = np.column_stack([xy[keep] - [cand.x, cand.y], np.ones(int(keep.sum()))])
        sx, sy, z0 = np.linalg.lstsq(a, z[keep], rcond=None)[0]
        if np.hypot(sx, sy) > np.tan(np.radians(MAX_TILT_DEG)):
            return cand._replace(z_top=float(np.median(z)), slope=(0.0, 0.0))
        cand = cand._replace(z_top=float(z0), slope=(float(sx), float(sy)))
        keep = np.abs(z - cand.top_height(xy)) <= DIP
    return cand


def _layers(hm: HeightMap, fp: Footprint, dips: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """``(layer, top mask)`` of each layer of a template that holds enough top cells."""
    need = MIN_LAYER_FILL * fp.length * fp.width / hm.cell**2
    out = []
    for k in range(1, MAX_LAYERS + 1):
        m = top_mask(
            hm, k * fp.height, top_band(fp.height, np.hypot(fp.length, fp.width) / 2), dips
        )
        if m.sum() >= need:
            out.append((k, m))
    return out


def search(
    points_support: np.ndarray,
    footprints: list[Footprint],
    cell: float = CELL,
    workers: int = 2,
    noise: float = 0.0,
) -> SearchResult:
    """The cartons of ``footprints`` among support-frame points ``(N, 3)`` (z: height over
    the support plane; only points above it matter), best first. ``noise``: the frame's depth
    noise (metres, ``support.plane_noise``), which widens the refined top's band."""
    # the support plane itself stays in the map: beside a carton it is a drop (an edge)
    pts = points_support[points_support[:, 2] > -BELOW_SUPPORT]
    if len(pts) < 3:
        return SearchResult(
            [],
            height_map(points_support[:3] if len(points_support) >= 3 else np.zeros((1, 3)), cell),
            0,
        )
    hm = height_map(pts, cell)
    dips = dip_mask(hm)
    valid = np.isfinite(hm.height)
    grad = gradients(hm)
    from scipy import ndimage

    seen = ndimage.binary_dilation(valid, iterations=SEEN_RADIUS)
    half_seen = 0.5 * (seen.astype(float) + valid)
    pool = []  # (score, x, y, yaw, template, layer)
    tops, keys, fps = {}, [], []
    for t, fp in enumerate(footprints):
        for k, m in _layers(hm, fp, dips):
            tops[t, k] = (m, _cell_centres(hm, m))
            keys.append((t, k))
            fps.append(fp)
    if not keys:  # nothing at any template's height
        return SearchResult([], hm, 0)
    coarse = coarse_candidates([tops[key][0] for key in keys], valid, hm, fps, workers)
    for (t, k), co in zip(keys, coarse, strict=True):
        n = len(co.score)
        pool.append(np.stack([co.score, co.x, co.y, co.yaw, np.full(n, t), np.full(n, k)], 1))
    cands = np.concatenate(pool) if pool else np.zeros((0, 6))
    considered = len(cands)
    cands = cands[np.argsort(-cands[:, 0], kind="stable")]
    half = np.array(
        [[footprints[int(t)].length / 2, footprints[int(t)].width / 2] for t in cands[:, 4]]
    ).reshape(-1, 2)
    alive = np.ones(len(cands), dtype=bool)
    found: list[Candidate] = []
    regions: dict[tuple[int, int], np.ndarray] = {}  # the top masks' connected regions
    while alive.any():
        i = int(np.flatnonzero(alive)[0])
        alive[i] = False
        s, x, y, yaw, t, k = cands[i]
        t, k = int(t), int(k)
        fp = footprints[t]
        c = Candidate(t, float(x), float(y), float(yaw), float(k * fp.height), k, float(s))
        m, cells = tops[t, k]
        if (t, k) not in regions:
            regions[t, k] = ndimage.label(m)[0]
        c = refine(c, fp, hm, grad, cells, regions[t, k])
        # the refined pose must still look like a carton (a footprint turned a quarter off,
        # refined onto a carton's top, does not)
        # re-scored against its own top: the cells within ``own_band`` of its fitted top
        # plane (a band around the template's height also holds a stereo camera's fattened
        # edges and a rounded edge's fall, 1-2 cm lower, so the strips outside a carton's
        # sides look like top and its true pose scores ~0)
        own = _own_top(c, fp, hm, dips, max(OWN_BAND, NOISE_BAND * noise))
        fine = score_at(c, fp, hm, own, half_seen - own)
        if fine < MIN_OWN_SCORE:
            continue
        c = c._replace(score=fine)
        if any(
            overlapping(
                f,
                footprints[f.template],
                np.array([c.x]),
                np.array([c.y]),
                np.array([c.yaw]),
                np.array([[fp.length / 2, fp.width / 2]]),
                OVERLAP_SHRINK,  # kept cartons a degree off may touch at a corner
            )[0]
            for f in found
        ):
            continue  # it slid onto a carton already kept
        found.append(c)
        alive &= ~overlapping(c, fp, cands[:, 1], cands[:, 2], cands[:, 3], half)
    return SearchResult(found, hm, considered)
