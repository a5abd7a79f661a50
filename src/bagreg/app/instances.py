"""The instances of a bag scene: their full-resolution points, touching bags split apart,
and the initial poses of a bag from the support plane and its principal axes."""

from __future__ import annotations

import numpy as np

from bagreg.geometry import make_transform
from bagreg.preprocess.pipeline import SceneSegmentation


def initial_poses(
    points: np.ndarray, plane_normal: np.ndarray, template: np.ndarray
) -> list[np.ndarray]:
    """Initial ``T_camera_bag`` guesses: bag z along the plane normal, bag x along the
    instance's major axis in the plane (and the other in-plane axis), origin below the centroid."""
    n = plane_normal / np.linalg.norm(plane_normal)
    c = points.mean(axis=0)
    flat = (points - c) - np.outer((points - c) @ n, n)
    _, _, vt = np.linalg.svd(flat, full_matrices=False)
    guesses = []
    for x in (vt[0], vt[1]):
        x = x - (x @ n) * n
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(n, x), n], axis=1)  # columns: bag axes in the camera frame
        origin = c - n * float(template[:, 2].mean())
        guesses.append(make_transform(R, origin))
    return guesses


def plane_coords(points: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """``(N, 2)`` coordinates of ``points`` in a basis of the plane with ``normal``."""
    n = normal / np.linalg.norm(normal)
    a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    return np.stack([points @ a, points @ np.cross(n, a)], axis=1)


def cell_keys(cells: np.ndarray) -> np.ndarray:
    """One int64 per 2-D integer cell ``(N, 2)`` (cells within +-2^31 of the origin)."""
    return (cells[:, 0] << 32) + (cells[:, 1] & 0xFFFFFFFF)


def footprint_area(xy: np.ndarray, cell: float = 0.02) -> float:
    """Area (m^2) of the ``cell``-sized squares that 2-D points ``(N, 2)`` occupy."""
    if len(xy) == 0:
        return 0.0
    return len(np.unique(cell_keys(np.floor(xy / cell).astype(np.int64)))) * cell * cell


def kmeans(xy: np.ndarray, k: int, seed: int, rounds: int = 25) -> np.ndarray:
    """Labels ``(N,)`` of ``k`` clusters of 2-D points: scipy's ``kmeans2`` with k-means++
    seeding (it replaced a hand-written Lloyd's loop; the 50-scene ICP bag report was the same
    with either, to every printed digit)."""
    from scipy.cluster.vq import kmeans2

    return kmeans2(xy.astype(np.float64), k, iter=rounds, minit="++", seed=seed)[1]


def split_touching(
    points: np.ndarray,
    normal: np.ndarray,
    plane_offset: float,
    template_area: float,
    template_height: float,
    ratio: float,
    seed: int,
    seam: bool = True,
) -> list[np.ndarray]:
    """Boolean masks over an instance's points ``(N, 3)``, one per bag it seems to hold.

    - Layers: when the instance rises more than 1.6 template heights above the support
      plane (a bag on top of others whose tops show), the points within 0.75 template
      heights of its top are one part and the rest, split into connected pieces, others.
    - Side by side: a part whose footprint on the plane is ``ratio`` times the template's or
      more is split into one part per crown that its height map shows, along the valleys
      between them; where fewer than two show, into round(footprint / template) parts by
      k-means on the plane, kept where a seam shows between them (``seam=False``: whether or
      not one does, for an instance whose fit as one bag was rejected). ``_split_footprint``.
    One mask (all points) when neither applies.
    """
    from bagreg.preprocess.cluster import euclidean_cluster_labels

    n = normal / np.linalg.norm(normal)
    h = points @ n + plane_offset  # height above the support plane
    layers = [np.ones(len(points), dtype=bool)]
    xy = plane_coords(points, n)
    if h.max() > 1.6 * template_height:
        top = h >= h.max() - 0.75 * template_height
        # the top bag's own sides lie under its footprint (within a cell): they stay with it
        cells = np.floor(xy / 0.03).astype(np.int64)
        top_keys = np.unique(cell_keys(cells[top]))
        near = np.zeros(len(points), dtype=bool)
        for a in (-1, 0, 1):
            for b in (-1, 0, 1):
                near |= np.isin(cell_keys(cells + np.array([a, b])), top_keys)
        top |= near
        layers = [top]
        rest = np.flatnonzero(~top)
        if len(rest) >= 3:
            lab = euclidean_cluster_labels(points[rest], 0.03)
            for j in range(int(lab.max()) + 1):
                m = np.zeros(len(points), dtype=bool)
                m[rest[lab == j]] = True
                if footprint_area(xy[m]) >= 0.25 * template_area:
                    layers.append(m)
                else:  # too small to be a bag worth fitting: leave it with the top one
                    layers[0] |= m
    out = []
    for j, layer in enumerate(layers):
        r = footprint_area(xy[layer]) / max(template_area, 1e-9)
        if r < ratio:
            out.append(layer)
            continue
        k = int(min(8, max(2, round(r))))
        idx = np.flatnonzero(layer)
        labels = _split_footprint(
            xy[idx], h[idx], k, template_area, template_height, seed + j, seam
        )
        if labels is None:  # no seam between the parts: one big object, not touching bags
            out.append(layer)
            continue
        for c in range(int(labels.max()) + 1):
            m = np.zeros(len(points), dtype=bool)
            m[idx[labels == c]] = True
            out.append(m)
    return [m for m in out if m.sum() >= 3]


def _split_footprint(
    xy: np.ndarray,
    h: np.ndarray,
    k: int,
    template_area: float,
    template_height: float,
    seed: int,
    seam: bool = True,
    cell: float = 0.02,
) -> np.ndarray | None:
    """Labels ``(N,)`` of the parts of a footprint, or ``None`` when the split is not
    supported by the surface. The parts are the bags' crowns' where two or more show
    (``crown_labels``). Else ``k`` parts by k-means on the occupied cells (so dense sides do
    not pull the boundary), kept only where they meet in a valley, as touching filled sacks
    do (their seams sag): the points along the boundary between two parts must lie clearly
    lower than the parts' crowns (``seam=False``: not required)."""
    crowns = crown_labels(xy, h, template_area, template_height, cell)
    if crowns is not None:
        return crowns
    cells = np.floor(xy / cell).astype(np.int64)
    _, first, inverse_ = np.unique(cell_keys(cells), return_index=True, return_inverse=True)
    centres = (cells[first] + 0.5) * cell
    cl = kmeans(centres, k, seed)
    labels = cl[inverse_]
    if not seam:
        return labels
    # distance of each point to its own and to the nearest other part centre
    c = np.array([centres[cl == j].mean(0) if (cl == j).any() else centres[0] for j in range(k)])
    d = np.sqrt(((xy[:, None] - c[None]) ** 2).sum(-1))  # (N, k)
    srt = np.sort(d, axis=1)
    boundary = (srt[:, 1] - srt[:, 0]) < 2 * cell
    if boundary.sum() < 3:
        return None
    crowns = [np.percentile(h[labels == j], 90) for j in range(k) if (labels == j).sum() >= 3]
    if np.median(h[boundary]) > min(crowns) - 0.25 * template_height:
        return None
    return labels


#: crowns are searched at these fractions of the instance's 95th-percentile height, each a
#: component of the cells at least that high of at least ``CROWN_AREA`` template footprints
CROWN_LEVELS, CROWN_AREA = (0.9, 0.85, 0.8, 0.75, 0.7, 0.65, 0.6, 0.55, 0.5), 0.1
#: ... whose highest cell is at least this fraction of that height: a bag's crown, not the
#: top of stretch wrap around the pallet (0.7 of the sacks' in stereo sack scene 21051)
CROWN_TOP = 0.8
#: two crowns are one bag's unless the cells where their regions meet lie at least this many
#: template heights under the lower crown (its 90th-percentile height): a seam
SEAM_DEPTH = 0.25


def crown_labels(
    xy: np.ndarray, h: np.ndarray, template_area: float, template_height: float, cell: float
) -> np.ndarray | None:
    """Labels ``(N,)`` of the bags of a footprint by their crowns, or ``None`` when fewer than
    two show. Filled sacks side by side are each a dome: at some height the cells above it
    fall apart into one component per sack. The markers are the components at the level of
    ``CROWN_LEVELS`` that gives the most of a bag's size whose top is a bag's crown
    (``CROWN_AREA``, ``CROWN_TOP``); of equal counts, the highest level's (lower down, two
    sacks' crowns may have merged while some lesser bump makes up the count: stereo sack
    scene 23). Every other cell goes to the marker it is reached from first as the regions
    grow downhill (a watershed of the height map), so the parts meet along the valleys; two
    regions that meet higher than a seam (``SEAM_DEPTH``) are merged. Unlike k-means on the
    footprint, this follows the seams whatever the bags' layout (k-means' five parts of five
    sacks in two rows, one lengthwise and one crosswise, cut across them: stereo sack scene
    19030)."""
    from scipy import ndimage

    cells = np.floor(xy / cell).astype(np.int64)
    cells -= cells.min(axis=0)
    shape = tuple(int(v) for v in cells.max(axis=0) + 1)
    total = np.zeros(shape)
    count = np.zeros(shape)
    np.add.at(total, (cells[:, 0], cells[:, 1]), h)
    np.add.at(count, (cells[:, 0], cells[:, 1]), 1.0)
    occupied = count > 0
    # a cell's mean height, smoothed over its occupied neighbours (a far stereo camera's noise)
    weight = ndimage.gaussian_filter(occupied.astype(float), 1.0)
    height = ndimage.gaussian_filter(np.where(occupied, total / np.maximum(count, 1), 0.0), 1.0)
    height = np.where(occupied, height / np.maximum(weight, 1e-9), -np.inf)
    top = float(np.percentile(height[occupied], 95))
    min_cells = CROWN_AREA * template_area / cell**2
    best, best_n = None, 1
    for f in CROWN_LEVELS:
        lab, n = ndimage.label(height >= f * top)
        sizes = np.bincount(lab.ravel(), minlength=n + 1)[1:]
        peaks = ndimage.maximum(height, lab, np.arange(1, n + 1)) if n else np.zeros(0)
        keep = np.flatnonzero((sizes >= min_cells) & (np.asarray(peaks) >= CROWN_TOP * top)) + 1
        if len(keep) > best_n:
            best_n = len(keep)
            best = np.where(np.isin(lab, keep), lab, 0)
    if best is None:
        return None
    regions = _merge_without_seam(
        _grow(best, height, occupied), height, SEAM_DEPTH * template_height
    )
    # a cell the regions could not reach (not 4-connected to any) goes to the nearest one
    near = ndimage.distance_transform_edt(regions == 0, return_distances=False, return_indices=True)
    regions = regions[near[0], near[1]]
    ids, labels = np.unique(regions[cells[:, 0], cells[:, 1]], return_inverse=True)
    if len(ids) < 2:
        return None
    return labels.ravel()


def _grow(markers: np.ndarray, height: np.ndarray, occupied: np.ndarray) -> np.ndarray:
    """``markers`` (0: none) grown over the occupied cells, highest first: each cell goes to
    the labelled 4-neighbour it is first reached from (a priority flood)."""
    import heapq

    out = markers.copy()
    rows, cols = out.shape
    heap: list[tuple[float, int, int, int]] = []

    def push_neighbours(i: int, j: int) -> None:
        for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)):
            if 0 <= a < rows and 0 <= b < cols and occupied[a, b] and out[a, b] == 0:
                heapq.heappush(heap, (-float(height[a, b]), a, b, int(out[i, j])))

    for i, j in zip(*np.nonzero(out), strict=True):
        push_neighbours(int(i), int(j))
    while heap:
        _, i, j, r = heapq.heappop(heap)
        if out[i, j]:
            continue
        out[i, j] = r
        push_neighbours(i, j)
    return out


def _merge_without_seam(regions: np.ndarray, height: np.ndarray, depth: float) -> np.ndarray:
    """``regions`` (0: no region) with every two that meet less than ``depth`` under the
    lower one's crown (its 90th-percentile height) made one; two regions meet at the median,
    over their touching cell pairs, of the pair's lower height."""
    ids = [int(r) for r in np.unique(regions[regions > 0])]
    crown = {r: float(np.percentile(height[regions == r], 90)) for r in ids}
    meet: dict[tuple[int, int], list[float]] = {}
    for a, b, ha, hb in (
        (regions[:-1], regions[1:], height[:-1], height[1:]),
        (regions[:, :-1], regions[:, 1:], height[:, :-1], height[:, 1:]),
    ):
        touch = (a != b) & (a > 0) & (b > 0)
        for ra, rb, z in zip(a[touch], b[touch], np.minimum(ha, hb)[touch], strict=True):
            meet.setdefault((int(min(ra, rb)), int(max(ra, rb))), []).append(float(z))
    parent = {r: r for r in ids}

    def root(r: int) -> int:
        while parent[r] != r:
            r = parent[r]
        return r

    for (ra, rb), zs in meet.items():
        if np.median(zs) > min(crown[ra], crown[rb]) - depth:
            parent[root(rb)] = root(ra)
    out = regions.copy()
    for r in ids:
        out[regions == r] = root(r)
    return out


def full_resolution(raw: np.ndarray, seg: SceneSegmentation, voxel: float) -> list[np.ndarray]:
    """The raw points ``raw`` (those ``seg`` was made from) of each instance: those whose
    voxel is in it, or where ``seg`` does not tell the voxels, whose nearest processed point
    is. Only points above the support plane count."""
    labels = seg.labels
    n = len(seg.instances)
    if n == 0:
        return []
    above = seg.plane.signed_distance(raw) > 0.5 * voxel
    if seg.source is not None:
        lab = np.where(seg.source >= 0, labels[np.maximum(seg.source, 0)], -1)
        lab[~above] = -1
    else:
        from scipy.spatial import cKDTree

        keep = labels >= 0
        raw = raw[above]
        d, j = cKDTree(seg.points[keep]).query(
            raw, distance_upper_bound=max(voxel, 0.005), workers=-1
        )
        lab = np.full(len(raw), -1)
        ok = np.isfinite(d)
        lab[ok] = labels[keep][j[ok]]
    order = np.argsort(lab, kind="stable")
    bounds = np.searchsorted(lab[order], np.arange(n + 1))
    return [raw[order[bounds[i] : bounds[i + 1]]] for i in range(n)]
