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
      more is split into round(footprint / template) parts by k-means on the plane (touching
      sacks split along their seam; ``seam=False``: whether or not a seam shows, for an
      instance whose fit as one bag was rejected).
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
        labels = _split_footprint(xy[idx], h[idx], k, template_height, seed + j, seam)
        if labels is None:  # no seam between the parts: one big object, not touching bags
            out.append(layer)
            continue
        for c in range(k):
            m = np.zeros(len(points), dtype=bool)
            m[idx[labels == c]] = True
            out.append(m)
    return [m for m in out if m.sum() >= 3]


def _split_footprint(
    xy: np.ndarray,
    h: np.ndarray,
    k: int,
    template_height: float,
    seed: int,
    seam: bool = True,
    cell: float = 0.02,
) -> np.ndarray | None:
    """Labels ``(N,)`` of ``k`` parts of a footprint, or ``None`` when the split is not
    supported by the surface: touching filled sacks meet in a valley (their seams sag), so
    the points along the boundary between two parts must lie clearly lower than the parts'
    crowns (``seam=False``: not required). k-means runs on the occupied cells, so dense
    sides do not pull the boundary."""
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
