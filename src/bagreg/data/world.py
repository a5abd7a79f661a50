"""Drawing a scene into a camera image: ray-cast boxes, splatted surfaces, and the pallet world.

Everything is drawn into a ``Canvas`` (per pixel: nearest depth along the camera z axis, the
object label, |cos| between the ray and the surface normal, and a material code). Boxes
(cartons, pallet boards, machine-frame beams, stretch-wrap film) are ray-cast exactly: for each
pixel of the box's projected bounding rectangle the ray is clipped against the box's three
slabs. Curved surfaces (sacks, cables) are sampled densely and splatted with a z-buffer; a
pixel then reports where the ray through its centre meets the nearest sample's tangent plane.

The pallet world (world frame: the pallet's top deck is ``z = 0``, z up, the pallet centred on
the origin with its length along x): the floor ``deck_height`` below, the pallet's deck boards
with gaps, the boards and blocks under them, and beside the pallet a machine frame (box-section
beams at a corner of the view) and cables (thin tubes) on the floor.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bagreg.data.sensor import DARK, PLAIN, TAPE
from bagreg.geometry import euler_to_matrix, make_transform
from bagreg.io.depth import CameraIntrinsics

NO_OBJECT = -1  # the label of everything that is not a package (floor, pallet, clutter)


class Canvas(NamedTuple):
    """Per-pixel buffers ``(H, W)``, filled nearest-first; arrays are changed in place."""

    depth: np.ndarray
    label: np.ndarray
    normal_cos: np.ndarray
    material: np.ndarray

    @staticmethod
    def empty(height: int, width: int) -> Canvas:
        return Canvas(
            np.full((height, width), np.inf),
            np.full((height, width), NO_OBJECT, dtype=np.int64),
            np.ones((height, width)),
            np.zeros((height, width), dtype=np.uint8),
        )


class TopMarks(NamedTuple):
    """Marks on a carton's top face, in the box frame: a tape strip along x of half-width
    ``tape_half`` (0: none) and dark label rectangles ``(n, 4)`` rows ``(x0, x1, y0, y1)``."""

    tape_half: float
    labels: np.ndarray


NO_MARKS = TopMarks(0.0, np.zeros((0, 4)))


class Solid(NamedTuple):
    """A box in the world: pose of its centre frame, half sizes ``(3,)``, label, top marks,
    and its top face's rounded edges: the top falls ``edge_drop`` at the very edge, linearly
    over the last ``edge_width`` (0: sharp). A carton's cardboard edges are rounded: two
    touching cartons seen from above meet in a dip ~20 mm deep (the real frame of issue #15)."""

    T_world_solid: np.ndarray
    half: np.ndarray
    label: int = NO_OBJECT
    marks: TopMarks = NO_MARKS
    edge_drop: float = 0.0
    edge_width: float = 0.0


def _rays(K: CameraIntrinsics, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """Ray directions ``(N, 3)`` with z = 1 through pixel centres ``(us, vs)``."""
    return np.stack([(us - K.cx) / K.fx, (vs - K.cy) / K.fy, np.ones(len(us))], axis=1)


def box_rect(
    T_camera_box: np.ndarray, half: np.ndarray, K: CameraIntrinsics, clip: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates ``(us, vs)`` (flat) of the box's projected bounding rectangle, clipped
    to the image unless ``clip`` is False (then the rectangle of a boundless image)."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    corners = (signs * half) @ T_camera_box[:3, :3].T + T_camera_box[:3, 3]  # (8, 3)
    if (corners[:, 2] <= 0.05).any():  # reaches behind the camera: try every pixel
        u0, u1, v0, v1 = 0, K.width - 1, 0, K.height - 1
    else:
        u = corners[:, 0] / corners[:, 2] * K.fx + K.cx
        v = corners[:, 1] / corners[:, 2] * K.fy + K.cy
        u0, u1 = int(np.floor(u.min())) - 1, int(np.ceil(u.max())) + 1
        v0, v1 = int(np.floor(v.min())) - 1, int(np.ceil(v.max())) + 1
        if clip:
            u0, u1 = max(u0, 0), min(u1, K.width - 1)
            v0, v1 = max(v0, 0), min(v1, K.height - 1)
    if u1 < u0 or v1 < v0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    us, vs = np.meshgrid(np.arange(u0, u1 + 1), np.arange(v0, v1 + 1))
    return us.ravel(), vs.ravel()


class BoxHit(NamedTuple):
    """Rays that meet a box: their pixels, depth, |cos| to the normal, the hit point in the
    box frame ``(N, 3)`` and the face's axis (0, 1, 2) and side (+-1)."""

    us: np.ndarray
    vs: np.ndarray
    depth: np.ndarray
    normal_cos: np.ndarray
    p_box: np.ndarray
    axis: np.ndarray
    side: np.ndarray


def raycast_box(
    T_camera_box: np.ndarray, half: np.ndarray, K: CameraIntrinsics, us: np.ndarray, vs: np.ndarray
) -> BoxHit:
    """Where the rays through pixels ``(us, vs)`` first meet the box (slab test)."""
    R, t = T_camera_box[:3, :3], T_camera_box[:3, 3]
    rays = _rays(K, us, vs)  # (N, 3) camera frame
    o = -R.T @ t  # the camera centre in the box frame
    d = rays @ R  # (N, 3) directions in the box frame
    d = np.where(np.abs(d) < 1e-12, 1e-12, d)
    t1, t2 = (-half - o) / d, (half - o) / d  # (N, 3)
    t_near = np.minimum(t1, t2)
    lam_in = t_near.max(axis=1)
    lam_out = np.maximum(t1, t2).min(axis=1)
    hit = (lam_out >= lam_in) & (lam_in > 0)
    axis = t_near.argmax(axis=1)[hit]
    lam = lam_in[hit]
    dh = d[hit]
    side = -np.sign(dh[np.arange(len(axis)), axis])
    cos = np.abs(dh[np.arange(len(axis)), axis]) / np.linalg.norm(dh, axis=1)
    p = o + lam[:, None] * dh
    return BoxHit(us[hit], vs[hit], lam, cos, p, axis, side)  # rays have z = 1: lam is depth


def _marks_material(hit: BoxHit, marks: TopMarks) -> np.ndarray:
    mat = np.full(len(hit.depth), PLAIN, dtype=np.uint8)
    top = (hit.axis == 2) & (hit.side > 0)
    x, y = hit.p_box[:, 0], hit.p_box[:, 1]
    if marks.tape_half > 0:
        mat[top & (np.abs(y) < marks.tape_half)] = TAPE
    for x0, x1, y0, y1 in marks.labels:
        mat[top & (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)] = DARK
    return mat


def _write(canvas: Canvas, flat: np.ndarray, z, cos, label: int, mat) -> None:
    """Writes where nearer than what is there (``flat`` pixel indices unique)."""
    d, lab, c, m = (a.reshape(-1) for a in canvas)
    nearer = z < d[flat]
    f = flat[nearer]
    d[f] = z[nearer]
    lab[f] = label
    c[f] = (cos if np.ndim(cos) else np.full(len(z), cos))[nearer]
    m[f] = (mat if np.ndim(mat) else np.full(len(z), mat))[nearer]


def draw_solid(canvas: Canvas, K: CameraIntrinsics, T_camera_world: np.ndarray, s: Solid) -> None:
    T_cb = T_camera_world @ s.T_world_solid
    us, vs = box_rect(T_cb, s.half, K)
    if len(us) == 0:
        return
    hit = raycast_box(T_cb, s.half, K, us, vs)
    if s.edge_drop > 0 and s.edge_width > 0:
        extra, moved, missed = _edge_fall(T_cb, s, K, hit)
        # a wall's hit moved onto the fall is seen as the top is (the top's own hits keep it)
        ray = _rays(K, hit.us, hit.vs) @ T_cb[:3, :3]
        cos = np.where(moved, np.abs(ray[:, 2]) / np.linalg.norm(ray, axis=1), hit.normal_cos)
        keep = ~missed
        hit = hit._replace(
            us=hit.us[keep], vs=hit.vs[keep], depth=(hit.depth + extra)[keep],
            normal_cos=cos[keep], p_box=hit.p_box[keep], axis=hit.axis[keep],
            side=hit.side[keep],
        )  # fmt: skip
    depth, cos = hit.depth, hit.normal_cos
    _write(
        canvas, hit.vs * K.width + hit.us, depth, cos, s.label,
        _marks_material(hit, s.marks),
    )  # fmt: skip


def _edge_fall(
    T_cb: np.ndarray, s: Solid, K: CameraIntrinsics, hit: BoxHit
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the rays of ``hit`` meet the box with its rounded top edges: ``(N,)`` the extra
    depth of each hit, ``(N,)`` bool the hits that move onto the fallen top surface
    ``z = half_z - fall(x, y)`` (box frame), and ``(N,)`` bool the rays that miss the box
    after all (they pass over its edge, outward and above the fall: the far side of a
    rounded edge seen obliquely).

    Those are the top face's hits and the side walls' hits above the fallen edge (the box's
    walls stop ``edge_drop`` below its top plane, where the rounded edge begins; a ray that
    meets a wall above that passes over the edge onto the fall). Each ray goes on sideways
    as it descends, so the fall is found where the ray meets it, not under where it crossed
    the top's plane: a bisection on ``d = fall(xy(d))``, ``d`` the descent below the top's
    plane, from where the ray entered (``d - fall`` is below 0 there and not below 0 at
    ``edge_drop``)."""
    top = (hit.axis == 2) & (hit.side > 0)
    z0 = s.half[2] - hit.p_box[:, 2]  # descent below the top's plane where the ray entered
    wall = (hit.axis < 2) & (z0 < s.edge_drop)
    out, moved = np.zeros(len(hit.depth)), np.zeros(len(hit.depth), dtype=bool)
    missed = moved.copy()
    idx = np.flatnonzero(top | wall)
    if len(idx) == 0:
        return out, moved, missed
    ray = _rays(K, hit.us[idx], hit.vs[idx]) @ T_cb[:3, :3]  # box frame, camera z = 1
    down = np.maximum(-ray[:, 2], 1e-6)  # descent along the box's -z per unit of depth
    sideways = ray[:, :2] / down[:, None]
    start = np.maximum(z0[idx], 0.0)
    p_plane = hit.p_box[idx, :2] - start[:, None] * sideways  # where it crossed the plane

    def edge(d: np.ndarray) -> np.ndarray:  # distance inside the face's nearest edge
        xy = p_plane + d[:, None] * sideways
        return np.minimum(s.half[0] - np.abs(xy[:, 0]), s.half[1] - np.abs(xy[:, 1]))

    def fall(d: np.ndarray) -> np.ndarray:
        return s.edge_drop * np.clip(1.0 - edge(d) / s.edge_width, 0.0, 1.0)

    lo, hi = start.copy(), np.full(len(idx), s.edge_drop)
    for _ in range(30):  # to ~1e-11 m
        mid = 0.5 * (lo + hi)
        below = mid < fall(mid)
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    d = 0.5 * (lo + hi)
    out[idx] = (d - start) / down
    moved[idx] = out[idx] > 0
    missed[idx] = edge(d) < -1e-9
    return out, moved, missed


def solid_footprint(K: CameraIntrinsics, T_camera_world: np.ndarray, s: Solid) -> int:
    """Pixels the box would cover in a boundless image with nothing in front of it."""
    T_cb = T_camera_world @ s.T_world_solid
    us, vs = box_rect(T_cb, s.half, K, clip=False)
    return len(raycast_box(T_cb, s.half, K, us, vs).depth)


def splat(
    canvas: Canvas,
    K: CameraIntrinsics,
    pc: np.ndarray,
    nc: np.ndarray,
    label: int,
    material: np.ndarray | None = None,
) -> int:
    """Z-buffers surface samples ``pc`` ``(N, 3)`` with normals ``nc`` (camera frame) into the
    canvas; returns the pixels they cover in a boundless image."""
    W, H = K.width, K.height
    z = pc[:, 2]
    ok = z > 0.1
    px = np.round(pc[ok, 0] / z[ok] * K.fx + K.cx).astype(int)
    py = np.round(pc[ok, 1] / z[ok] * K.fy + K.cy).astype(int)
    inside = (px >= 0) & (px < W) & (py >= 0) & (py < H)
    # the pixels the surface would cover in a boundless image with nothing in front of it
    footprint = len(np.unique(np.stack([px, py], axis=1), axis=0))
    px, py, zz = px[inside], py[inside], z[ok][inside]
    # a pixel reports the depth where the ray through its centre meets the surface, not
    # that of whichever surface sample fell into it (that would bias slopes toward the
    # camera by a fraction of a pixel's depth span): the sample's tangent plane, met by
    # the centre ray (samples at grazing angles, dropped below anyway, keep their depth)
    ray = np.stack([(px - K.cx) / K.fx, (py - K.cy) / K.fy, np.ones(len(px))], axis=1)
    n_in, p_in = nc[ok][inside], pc[ok][inside]
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (n_in * p_in).sum(1) / (n_in * ray).sum(1)
    zz = np.where(np.abs(lam - zz) < 0.01, lam, zz)
    cosang = np.abs((n_in * (p_in / np.linalg.norm(p_in, axis=1, keepdims=True))).sum(1))
    order = np.argsort(-zz)  # far first, so the nearest point of a pixel is written last
    flat = py[order] * W + px[order]
    d_flat, l_flat, c_flat, m_flat = (a.reshape(-1) for a in canvas)
    nearer = zz[order] < d_flat[flat]
    d_flat[flat[nearer]] = zz[order][nearer]
    l_flat[flat[nearer]] = label
    c_flat[flat[nearer]] = cosang[order][nearer]
    if material is not None:
        m_flat[flat[nearer]] = material[ok][inside][order][nearer]
    else:
        m_flat[flat[nearer]] = PLAIN
    return footprint


def draw_plane(canvas: Canvas, K: CameraIntrinsics, T_world_camera: np.ndarray, z0: float) -> None:
    """The horizontal plane ``z = z0`` of the world, ray by ray (label ``NO_OBJECT``)."""
    H, W = canvas.depth.shape
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u, float)], -1)
    rays_w = rays @ T_world_camera[:3, :3].T  # (H, W, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (z0 - T_world_camera[2, 3]) / rays_w[..., 2]
    lam = np.where(lam > 0, lam, np.inf)
    cos = np.abs(rays_w[..., 2]) / np.linalg.norm(rays_w, axis=-1)
    _write(canvas, np.arange(H * W), lam.ravel(), cos.ravel(), NO_OBJECT, PLAIN)


def floor_point(K: CameraIntrinsics, T_world_camera: np.ndarray, u: float, v: float, z0: float):
    """Where the ray through pixel ``(u, v)`` meets the plane ``z = z0`` (world), or None."""
    ray = T_world_camera[:3, :3] @ np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
    if ray[2] >= -1e-6:
        return None
    lam = (z0 - T_world_camera[2, 3]) / ray[2]
    return T_world_camera[:3, 3] + lam * ray


def _box(center, size, yaw: float = 0.0, label: int = NO_OBJECT) -> Solid:
    R = euler_to_matrix(np.array([np.degrees(yaw), 0.0, 0.0]), "ZYX")
    return Solid(make_transform(R, np.asarray(center, float)), np.asarray(size, float) / 2, label)


class Pallet(NamedTuple):
    """A pallet centred on the world origin, top deck at ``z = 0``: its length (x), width (y),
    deck height above the floor and its boards and blocks."""

    length: float
    width: float
    deck_height: float
    solids: list[Solid]


def make_pallet(rng: np.random.Generator, deck_height: float) -> Pallet:
    """A block pallet (EUR 1.2 x 0.8 m or 1.2 x 1.0 m): top deck boards along x with gaps
    between them, three cross boards under them, nine blocks, three bottom boards."""
    length, width = (1.2, 0.8) if rng.random() < 0.5 else (1.2, 1.0)
    t = 0.022  # board thickness
    n_top = 5 if width < 0.9 else 7
    board_w = rng.uniform(0.10, 0.145)
    ys = np.linspace(-width / 2 + board_w / 2, width / 2 - board_w / 2, n_top)
    solids = [_box((0, y, -t / 2), (length, board_w, t)) for y in ys]
    xs = (-length / 2 + 0.0725, 0.0, length / 2 - 0.0725)
    solids += [_box((x, 0, -1.5 * t), (0.145, width, t)) for x in xs]
    block_h = max(deck_height - 3 * t, 0.01)
    for x in xs:
        for y in (-width / 2 + 0.05, 0.0, width / 2 - 0.05):
            solids.append(_box((x, y, -2 * t - block_h / 2), (0.145, 0.1, block_h)))
    for y in (-width / 2 + 0.05, 0.0, width / 2 - 0.05):
        solids.append(_box((0, y, -deck_height + t / 2), (length, 0.1, t)))
    return Pallet(length, width, deck_height, solids)


class Placement(NamedTuple):
    """An item placed on a rectangle: centre ``(x, y)``, yaw (rad), its half extents along
    x and y after the turn, and which item."""

    x: float
    y: float
    yaw: float
    ex: float
    ey: float
    item: int


def pack_rows(
    rng: np.random.Generator,
    x_range: tuple[float, float],
    y_range: tuple[float, float],
    footprints: list[tuple[float, float]],
    pick: callable,
    gap: tuple[float, float],
    yaw_jitter_deg: float,
    overhang: float = 0.02,
) -> list[Placement]:
    """Rows of items along x, rows stacked along y, as a pallet is loaded: within a row the
    items stand ``gap`` apart (measured between their turned bounding boxes, so they never
    overlap), each turned by up to ``yaw_jitter_deg``; half the rows have their items turned
    90 degrees; between rows either a touching gap (``gap``) or a wider one (2-8 cm) that
    shows the pallet. ``pick(rng)`` chooses an item index into ``footprints`` ((length,
    width) pairs)."""
    out: list[Placement] = []
    y = y_range[0] + rng.uniform(0, 0.02)
    while True:
        row = []
        first = rng.random() < 0.5  # half the rows are turned 90 degrees
        for turned in (first, not first):  # the other way round when the first does not fit
            row = _fill_row(rng, x_range, footprints, pick, gap, yaw_jitter_deg, turned, overhang)
            if row and y + 2 * max(p.ey for p in row) <= y_range[1] + overhang:
                break
            row = []
        if not row:
            break
        band = 2 * max(p.ey for p in row)
        out += [p._replace(y=y + p.ey + rng.uniform(0, band - 2 * p.ey)) for p in row]
        y += band + (rng.uniform(*gap) if rng.random() < 0.5 else rng.uniform(0.02, 0.08))
    return out


def _fill_row(rng, x_range, footprints, pick, gap, yaw_jitter_deg, turned, overhang):
    row: list[Placement] = []
    x = x_range[0] + rng.uniform(0, 0.02)
    while True:
        item = int(pick(rng))
        L, W = footprints[item]
        yaw = (np.pi / 2 if turned else 0.0) + np.radians(
            rng.uniform(-yaw_jitter_deg, yaw_jitter_deg)
        )
        c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
        ex, ey = L / 2 * c + W / 2 * s, L / 2 * s + W / 2 * c
        if x + 2 * ex > x_range[1] + overhang:
            return row
        row.append(Placement(x + ex, 0.0, yaw, ex, ey, item))
        x += 2 * ex + rng.uniform(*gap)


def machine_frame(
    rng: np.random.Generator,
    K: CameraIntrinsics,
    T_world_camera: np.ndarray,
    pallet: Pallet,
) -> list[Solid]:
    """Box-section beams at one corner of the view, outside the pallet: a post from the floor
    and two beams from its top along the image's edges (none if the pallet fills that corner)."""
    floor = -pallet.deck_height
    corner = int(rng.integers(4))
    u = (0.08 if corner % 2 == 0 else 0.92) * (K.width - 1)
    v = (0.08 if corner < 2 else 0.92) * (K.height - 1)
    p = floor_point(K, T_world_camera, u, v, floor)
    margin = 0.15
    if p is None or (
        abs(p[0]) < pallet.length / 2 + margin and abs(p[1]) < pallet.width / 2 + margin
    ):
        return []
    s = rng.uniform(0.05, 0.10)  # section
    clearance = T_world_camera[2, 3] - floor - 0.5  # keep the frame 0.5 m below the camera
    post_h = min(rng.uniform(0.3, 0.9), clearance)
    if post_h < 0.1:
        return []
    top = floor + post_h
    sx, sy = np.sign(p[0]) or 1.0, np.sign(p[1]) or 1.0  # away from the pallet
    la, lb = rng.uniform(0.4, 1.0, 2)
    return [
        _box((p[0], p[1], floor + post_h / 2), (s, s, post_h)),
        _box((p[0] + sx * la / 2, p[1], top - s / 2), (la, s, s)),
        _box((p[0], p[1] + sy * lb / 2, top - s / 2), (s, lb, s)),
    ]


def cable_samples(
    rng: np.random.Generator,
    K: CameraIntrinsics,
    T_world_camera: np.ndarray,
    pallet: Pallet,
    pixel_area: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Surface samples and normals ``(N, 3)`` (world) of 0-2 cables lying on the floor beside
    the pallet: tubes 8-20 mm thick along random smooth curves 0.6-2 m long."""
    floor = -pallet.deck_height
    pts, nrm = [np.zeros((0, 3))], [np.zeros((0, 3))]
    for _ in range(int(rng.integers(0, 3))):
        start = floor_point(
            K, T_world_camera, rng.uniform(0, K.width - 1), rng.uniform(0, K.height - 1), floor
        )
        if start is None:
            continue
        r = rng.uniform(0.004, 0.010)
        length = rng.uniform(0.6, 2.0)
        step = 0.005
        heading = rng.uniform(0, 2 * np.pi) + np.cumsum(rng.normal(0, 0.03, int(length / step)))
        tangent = np.stack([np.cos(heading), np.sin(heading), np.zeros_like(heading)], axis=1)
        centre = start[None, :2] + np.cumsum(tangent[:, :2] * step, axis=0)  # (n, 2)
        off = (np.abs(centre[:, 0]) < pallet.length / 2 + 0.02) & (
            np.abs(centre[:, 1]) < pallet.width / 2 + 0.02
        )
        centre, tangent = centre[~off], tangent[~off]
        n_surf = int(6 * len(centre) * step * np.pi * r / pixel_area) + 1
        k = rng.integers(0, max(len(centre), 1), n_surf) if len(centre) else np.zeros(0, int)
        along = rng.uniform(-step / 2, step / 2, len(k))
        theta = rng.uniform(0, np.pi, len(k))
        side = np.stack([-tangent[k, 1], tangent[k, 0], np.zeros(len(k))], axis=1)
        normal = np.cos(theta)[:, None] * side + np.sin(theta)[:, None] * np.array([0, 0, 1.0])
        c3 = np.concatenate([centre[k], np.full((len(k), 1), floor + r)], axis=1)
        pts.append(c3 + along[:, None] * tangent[k] + r * normal)
        nrm.append(normal)
    return np.concatenate(pts), np.concatenate(nrm)


def wrap_solids(placed: list[Solid], rng: np.random.Generator) -> list[Solid]:
    """Stretch wrap: four 2 mm films around the load's bounding box (1 cm out), from the deck up
    to 0-5 cm below the load's top."""
    if not placed:
        return []
    corners = []
    for s in placed:
        signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)])
        corners.append((signs * s.half) @ s.T_world_solid[:3, :3].T + s.T_world_solid[:3, 3])
    c = np.concatenate(corners)
    out = np.array([0.01, 0.01, 0.0])
    lo, hi = c.min(axis=0) - out, c.max(axis=0) + out
    top = hi[2] - rng.uniform(0.0, 0.05)
    if top <= 0.02:
        return []
    mid = (lo + hi) / 2
    size = hi - lo
    f = 0.002
    return [
        _box((lo[0], mid[1], top / 2), (f, size[1], top)),
        _box((hi[0], mid[1], top / 2), (f, size[1], top)),
        _box((mid[0], lo[1], top / 2), (size[0], f, top)),
        _box((mid[0], hi[1], top / 2), (size[0], f, top)),
    ]
