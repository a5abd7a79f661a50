"""Synthetic package scenes seen by a top-down depth camera, with ground truth.

Two worlds (``SceneConfig.world``). ``plane`` (the default for sacks, and the only world
before issue #15): the pallet (or conveyor) surface is one infinite plane ``z = 0``, z up, the
camera ``camera_height`` above it looking down, slightly tilted. ``pallet`` (the default for
cartons and mixed loads): a pallet whose top deck is ``z = 0`` stands ``deck_height`` above a
floor that fills the rest of the view, with gaps between its deck boards, stretch wrap round
the load and clutter beside it (``bagreg.data.world``). The robot base frame is the world
frame shifted by ``base_offset``.

Packages (``SceneConfig.kind``): ``sacks`` (deformed parametric sacks, ``bagreg.data.bags``),
``cartons`` (boxes of two sizes in rows, ``bagreg.data.cartons``) or ``mixed``. Sacks are
sampled densely on their top surfaces and z-buffered, boxes are ray-cast, so only what the
camera sees is kept. Then a sensor model (``bagreg.data.sensor``) turns the ideal depth into
what a camera reports; the default is the structured-light sensor the scenes always had.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from bagreg.data.bags import TEMPLATES, Deformation, SackShape, get_template, sample_sack_top
from bagreg.data.cartons import CARTON_SIZES, parse_box_spec
from bagreg.data.sensor import (
    DARK,
    PLAIN,
    RenderedView,
    SensorModel,
    apply_sensor,
    get_sensor,
    legacy_sensor,
)
from bagreg.data.world import (
    NO_OBJECT,
    Canvas,
    Solid,
    TopMarks,
    cable_samples,
    draw_plane,
    draw_solid,
    machine_frame,
    make_pallet,
    pack_rows,
    solid_footprint,
    splat,
    wrap_solids,
)
from bagreg.errors import BagregError
from bagreg.geometry import axis_angle_to_matrix, euler_to_matrix, inverse, make_transform
from bagreg.io.depth import CameraIntrinsics

#: what a scene holds (``SceneConfig.kind``)
KINDS = ("sacks", "cartons", "mixed")
#: where the packages stand (``SceneConfig.world``); each kind's default
WORLDS = ("plane", "pallet")
DEFAULT_WORLD = {"sacks": "plane", "cartons": "pallet", "mixed": "pallet"}


@dataclass(frozen=True)
class CameraModel:
    """A top-down depth camera: its image, and the structured-light sensor's settings that
    ``render_scene`` uses when it is given no ``sensor``.

    Attributes:
        width, height: image size (pixels). fov_x_deg: horizontal field of view.
        noise_at_1m: depth noise std at 1 m (grows with depth squared), metres.
        quantisation: depth step, metres. dropout_angle_deg: surfaces seen more obliquely than
        this return no depth. flying_fraction: fraction of depth-edge pixels that report a
        mix of the two depths.
    """

    width: int = 640
    height: int = 480
    fov_x_deg: float = 65.0
    noise_at_1m: float = 0.0005
    quantisation: float = 0.001
    dropout_angle_deg: float = 75.0
    flying_fraction: float = 0.3

    def intrinsics(self) -> CameraIntrinsics:
        f = self.width / 2 / np.tan(np.radians(self.fov_x_deg) / 2)
        return CameraIntrinsics(
            self.width, self.height, f, f, (self.width - 1) / 2, (self.height - 1) / 2, 1000.0
        )

    def sensor(self) -> SensorModel:
        """The structured-light sensor with this camera's noise settings."""
        return legacy_sensor(
            self.noise_at_1m, self.quantisation, self.dropout_angle_deg, self.flying_fraction
        )


@dataclass(frozen=True)
class SceneConfig:
    #: camera height above the pallet, metres (the paper's camera sits 1.5-2.5 m up); plane world
    camera_height: tuple[float, float] = (1.6, 2.2)
    #: camera tilt from straight down, degrees (each of two axes ~ U[-t, t]); plane world
    camera_tilt_deg: float = 4.0
    #: bags in the first layer, and the chance of a partial second layer on top (sacks on the
    #: plane; on a pallet, as many packages as fit)
    bags: tuple[int, int] = (1, 6)
    second_layer_probability: float = 0.3
    #: deformation strength (0 = every bag is its template)
    deformation: float = 1.0
    #: templates to draw from (empty: all eight)
    templates: tuple[str, ...] = ()
    #: robot base position in the world (pallet) frame, metres
    base_offset: tuple[float, float, float] = (-1.2, 0.0, -0.3)
    #: what the scene holds: sacks, cartons or mixed (cartons and a row of sacks)
    kind: str = "sacks"
    #: plane or pallet; empty: the kind's default (sacks: plane; cartons, mixed: pallet)
    world: str = ""
    #: pallet world: the camera's height above the floor, metres
    floor_camera_height: tuple[float, float] = (1.0, 3.0)
    #: pallet world: camera tilt from straight down, degrees (U[0, t] in a random direction)
    pallet_camera_tilt_deg: float = 8.0
    #: pallet world: the top deck's height above the floor, metres
    deck_height: tuple[float, float] = (0.10, 0.15)
    #: cartons: gap between neighbours in a row (and between touching rows), metres
    carton_gap: tuple[float, float] = (0.0, 0.010)
    #: cartons: yaw jitter and tilt (not sitting flat) about each horizontal axis, degrees
    carton_yaw_deg: float = 3.0
    carton_tilt_deg: float = 4.0
    #: cartons: how far a top face's rounded edges fall at the very edge, and over what
    #: width, metres (touching cartons meet in a dip ~20 mm deep: the real frame of #15)
    carton_edge_drop: tuple[float, float] = (0.010, 0.025)
    carton_edge_width: tuple[float, float] = (0.008, 0.020)
    #: cartons: the fraction of the larger of the two sizes
    big_carton_fraction: float = 0.15
    #: cartons: chance that 1-3 cartons are missing (a partly unloaded pallet)
    remove_probability: float = 0.4
    #: package tops: chance of a tape strip (cartons) and of a dark label (cartons, sacks)
    tape_probability: float = 0.7
    label_probability: float = 0.5
    #: pallet world: chance that stretch wrap surrounds the load
    wrap_probability: float = 0.5

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise BagregError(f"scene kind {self.kind!r}: choose one of {', '.join(KINDS)}")
        if self.world and self.world not in WORLDS:
            raise BagregError(f"scene world {self.world!r}: choose one of {', '.join(WORLDS)}")
        lo, hi = self.floor_camera_height
        if not 0.5 <= lo <= hi:
            raise BagregError(
                f"floor_camera_height {self.floor_camera_height}: need 0.5 <= low <= high (m)"
            )

    @property
    def resolved_world(self) -> str:
        return self.world or DEFAULT_WORLD[self.kind]


class BagTruth(NamedTuple):
    """A package of a scene: its pose, layer, the pixels it shows and the pixels it would show
    with nothing in front of it (``visible_points / footprint_pixels`` is its visible part).

    ``template`` is what ``locate`` takes: a sack template name, or ``box:LxWxH`` for a
    carton; ``kind`` is ``sack`` or ``carton``. A sack's frame: the centre of its seam plane
    (``bagreg.data.bags``); a carton's: the centre of its bottom face, z up, x along its
    length (the frame of ``locate``'s ``box:`` template, ``bagreg.app.templates``).
    """

    id: int
    template: str
    T_world_bag: np.ndarray
    layer: int
    visible_points: int
    footprint_pixels: int = 0
    kind: str = "sack"


class Scene(NamedTuple):
    """A rendered scene: ``depth`` ``(H, W)`` metres (NaN invalid), camera intrinsics, poses,
    and what made it (kind, sensor name, world)."""

    depth: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_camera: np.ndarray
    T_base_world: np.ndarray
    bags: list[BagTruth]
    kind: str = "sacks"
    sensor: str = "structured_light"
    world: str = "plane"
    #: the floor's height in the world frame (the one plane's, 0, in the plane world): what a
    #: cell measures once at calibration (``LocateConfig.floor_z``, in the base frame)
    floor_z_world: float = 0.0

    @property
    def floor_z(self) -> float:
        """The floor's height in the base frame (its z axis is the world's)."""
        return float((self.T_base_world @ np.array([0.0, 0.0, self.floor_z_world, 1.0]))[2])

    @property
    def T_base_camera(self) -> np.ndarray:
        return self.T_base_world @ self.T_world_camera


def _place_bags(
    cfg: SceneConfig, rng: np.random.Generator
) -> list[tuple[str, SackShape, np.ndarray, int]]:
    names = list(cfg.templates or TEMPLATES)
    name = names[int(rng.integers(len(names)))]  # one product per pallet, as in practice
    shape = get_template(name)
    n = int(rng.integers(cfg.bags[0], cfg.bags[1] + 1))
    placed: list[tuple[str, SackShape, np.ndarray, int]] = []
    cols = max(1, int(np.ceil(np.sqrt(n))))
    rows = int(np.ceil(n / cols))
    for i in range(n):
        r, c = divmod(i, cols)
        yaw = (0.0 if (r + c) % 2 == 0 else np.pi / 2) + rng.uniform(-0.25, 0.25)
        if rng.random() < 0.5:
            yaw += np.pi  # sacks lie either way round
        pitch = rng.uniform(-2, 2)
        pos = np.array(
            [
                (c - (cols - 1) / 2) * (shape.length * 0.95 + 0.05),
                (r - (rows - 1) / 2) * (shape.length * 0.95 + 0.05),
                0.0,
            ]
        )
        pos[:2] += rng.uniform(-0.04, 0.04, 2)
        T = make_transform(
            euler_to_matrix(np.array([np.degrees(yaw), pitch, rng.uniform(-2, 2)]), "ZYX"), pos
        )
        placed.append((name, shape, T, 0))
    if n > 1 and rng.random() < cfg.second_layer_probability:
        for i in range(int(rng.integers(1, max(2, n // 2 + 1)))):
            base = placed[int(rng.integers(n))][2]
            yaw = rng.uniform(-np.pi, np.pi)
            pos = base[:3, 3] + np.array([*rng.uniform(-0.1, 0.1, 2), shape.height * 0.8])
            T = make_transform(
                euler_to_matrix(
                    np.array([np.degrees(yaw), rng.uniform(-4, 4), rng.uniform(-4, 4)]), "ZYX"
                ),
                pos,
            )
            placed.append((name, shape, T, 1))
            if i >= 2:
                break
    return placed


def _deformed_normals(shape: SackShape, deform: Deformation, top: np.ndarray) -> np.ndarray:
    """Unit normals ``(N, 3)`` of the deformed sack at the images of undeformed top points."""
    eps = 1e-3

    def lifted(dx: float, dy: float) -> np.ndarray:
        x, y = top[:, 0] + dx, top[:, 1] + dy
        return deform.apply(shape, np.stack([x, y, shape.top_height(x, y)], axis=1))

    n = np.cross(lifted(eps, 0) - lifted(-eps, 0), lifted(0, eps) - lifted(0, -eps))
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def _fill_see_through(depth: np.ndarray, label: np.ndarray, normal_cos: np.ndarray) -> None:
    """Closes pixels that no surface sample of the bag in front fell into (about e^-6 of a
    bag's pixels at 6 samples a pixel): a pixel whose four neighbours all show one bag, all
    clearly nearer than it, takes their mean depth and that bag, in place."""
    pad_l = np.pad(label, 1, constant_values=-2)
    pad_d = np.pad(depth, 1, constant_values=np.inf)
    nb_l = np.stack([pad_l[:-2, 1:-1], pad_l[2:, 1:-1], pad_l[1:-1, :-2], pad_l[1:-1, 2:]])
    nb_d = np.stack([pad_d[:-2, 1:-1], pad_d[2:, 1:-1], pad_d[1:-1, :-2], pad_d[1:-1, 2:]])
    same = (nb_l == nb_l[0]).all(axis=0) & (nb_l[0] >= 0) & (nb_l[0] != label)
    with np.errstate(invalid="ignore"):
        hole = same & (nb_d.max(axis=0) < depth - 0.01)
    depth[hole] = nb_d[:, hole].mean(axis=0)
    label[hole] = nb_l[0][hole]
    pad_c = np.pad(normal_cos, 1, mode="edge")
    normal_cos[hole] = pad_c[:-2, 1:-1][hole]


def _render_plane_sacks(
    cfg: SceneConfig, camera: CameraModel, rng: np.random.Generator
) -> tuple[RenderedView, np.ndarray, list[BagTruth]]:
    """The scenes before issue #15: sacks on one infinite plane (``rng`` drawn in the order
    it always was, so each seed gives the same scene)."""
    K = camera.intrinsics()
    height = rng.uniform(*cfg.camera_height)
    tilt = rng.uniform(-cfg.camera_tilt_deg, cfg.camera_tilt_deg, 2)
    # Camera looking down: its z axis along world -z, x along world x.
    R_wc = euler_to_matrix(np.array([rng.uniform(-180, 180), tilt[0], tilt[1]]), "ZYX") @ np.diag(
        [1.0, -1.0, -1.0]
    )
    T_world_camera = make_transform(R_wc, np.array([*rng.uniform(-0.1, 0.1, 2), height]))
    T_camera_world = inverse(T_world_camera)
    canvas = Canvas.empty(camera.height, camera.width)
    draw_plane(canvas, K, T_world_camera, 0.0)  # the pallet plane z = 0

    bags = []
    for i, (name, shape, T_wb, layer) in enumerate(_place_bags(cfg, rng)):
        deform = Deformation.random(shape, rng, cfg.deformation)
        area = shape.length * shape.width
        # oversample: about 6 surface points per pixel footprint at this distance
        pix = (height / K.fx) ** 2
        n = int(min(4e6, 6 * area / pix))
        top = sample_sack_top(shape, n, rng)
        footprint = _splat_sack(canvas, K, T_camera_world @ T_wb, shape, deform, top, i)
        bags.append(BagTruth(i, name, T_wb, layer, 0, footprint))

    _fill_see_through(canvas.depth, canvas.label, canvas.normal_cos)
    view = RenderedView(
        canvas.depth, canvas.normal_cos, canvas.material, np.full(canvas.depth.shape, np.inf)
    )
    return view, T_world_camera, _count_visible(bags, canvas.label)


def _splat_sack(
    canvas: Canvas,
    K: CameraIntrinsics,
    T_camera_bag: np.ndarray,
    shape: SackShape,
    deform: Deformation,
    top: np.ndarray,
    label: int,
    material: np.ndarray | None = None,
) -> int:
    """Splats the deformed sack's top surface (undeformed samples ``top`` ``(N, 3)``)."""
    pts_b = deform.apply(shape, top)
    nrm_b = _deformed_normals(shape, deform, top)  # for the dropouts and the depth
    pc = pts_b @ T_camera_bag[:3, :3].T + T_camera_bag[:3, 3]
    nc = nrm_b @ T_camera_bag[:3, :3].T
    return splat(canvas, K, pc, nc, label, material)


def _count_visible(bags: list[BagTruth], label: np.ndarray) -> list[BagTruth]:
    counts = np.bincount(label[label >= 0].ravel(), minlength=len(bags))
    return [b._replace(visible_points=int(counts[b.id])) for b in bags]


def _label_rects(rng: np.random.Generator, half_l: float, half_w: float, p: float) -> np.ndarray:
    """With probability ``p``, one dark label rectangle ``(1, 4)`` ``(x0, x1, y0, y1)`` inside a
    top face of half sizes ``(half_l, half_w)``; else none ``(0, 4)``."""
    if rng.random() >= p:
        return np.zeros((0, 4))
    lx = min(rng.uniform(0.04, 0.08), 0.8 * half_l)
    ly = min(rng.uniform(0.03, 0.05), 0.8 * half_w)
    cx = rng.uniform(-half_l + lx, half_l - lx)
    cy = rng.uniform(-half_w + ly, half_w - ly)
    return np.array([[cx - lx, cx + lx, cy - ly, cy + ly]])


def _pallet_camera(cfg: SceneConfig, rng: np.random.Generator, deck_height: float) -> np.ndarray:
    """``T_world_camera``: looking down from ``cfg.floor_camera_height`` above the floor,
    tilted by up to ``cfg.pallet_camera_tilt_deg`` in a random direction, over the pallet."""
    h = rng.uniform(*cfg.floor_camera_height) - deck_height
    tilt = np.radians(rng.uniform(0, cfg.pallet_camera_tilt_deg))
    phi = rng.uniform(0, 2 * np.pi)
    R_tilt = axis_angle_to_matrix(tilt * np.array([np.cos(phi), np.sin(phi), 0.0]))
    R_yaw = euler_to_matrix(np.array([rng.uniform(-180, 180), 0.0, 0.0]), "ZYX")
    R_wc = R_tilt @ R_yaw @ np.diag([1.0, -1.0, -1.0])
    return make_transform(R_wc, np.array([*rng.uniform(-0.15, 0.15, 2), h]))


class _Package(NamedTuple):
    kind: str  # "carton" or "sack"
    template: str
    T_world_obj: np.ndarray
    size: tuple[float, float, float]  # length, width, height (for the wrap)


def _place_packages(
    cfg: SceneConfig, rng: np.random.Generator, x_range: tuple[float, float], y_range
) -> list[_Package]:
    """Packages on the deck: rows of cartons (two sizes), 1-3 rows of sacks, or both (mixed:
    cartons on one part of the pallet, a row of sacks on the rest)."""
    out: list[_Package] = []
    x0, x1 = x_range
    sack_name, sack = None, None
    if cfg.kind in ("sacks", "mixed"):
        names = list(cfg.templates or TEMPLATES)
        sack_name = names[int(rng.integers(len(names)))]
        sack = get_template(sack_name)
    if cfg.kind == "mixed":  # a column of sacks lengthwise along y at the +x end
        split = x1 - sack.width - rng.uniform(0.02, 0.06)
        out += _sacks_on(cfg, rng, sack_name, sack, (split, x1), y_range, across=True)
        x1 = split - rng.uniform(0.0, 0.03)
    if cfg.kind in ("cartons", "mixed"):
        sizes = list(CARTON_SIZES)
        a = int(rng.integers(len(sizes) - 2))  # the smaller: one of the first four
        b = int(rng.integers(a + 1, min(a + 3, len(sizes))))  # the larger of the two
        small, big = sizes[a], sizes[b]
        shapes = [small, big]
        placed = pack_rows(
            rng,
            (x0, x1),
            y_range,
            [(s.length, s.width) for s in shapes],
            lambda r: int(r.random() < cfg.big_carton_fraction),
            cfg.carton_gap,
            cfg.carton_yaw_deg,
        )
        if len(placed) > 3 and rng.random() < cfg.remove_probability:  # partly unloaded
            drop = set(rng.choice(len(placed), int(rng.integers(1, 4)), replace=False).tolist())
            placed = [p for j, p in enumerate(placed) if j not in drop]
        for p in placed:
            box = shapes[p.item]
            pitch, roll = rng.uniform(-cfg.carton_tilt_deg, cfg.carton_tilt_deg, 2)
            # resting on its lowest edge: lift the centre by what the tilt lowers it
            z = box.height / 2 + 0.5 * (
                box.length * abs(np.sin(np.radians(pitch)))
                + box.width * abs(np.sin(np.radians(roll)))
            )
            R = euler_to_matrix(np.array([np.degrees(p.yaw), pitch, roll]), "ZYX")
            out.append(
                _Package("carton", box.spec, make_transform(R, np.array([p.x, p.y, z])), box.size)
            )
    if cfg.kind == "sacks":
        out += _sacks_on(cfg, rng, sack_name, sack, (x0, x1), y_range, across=False)
    return out


def _sacks_on(cfg, rng, name, shape, x_range, y_range, across: bool) -> list[_Package]:
    """Sacks of one product in rows on the rectangle (lengthwise along y when ``across``)."""
    fp = [(shape.width, shape.length)] if across else [(shape.length, shape.width)]
    placed = pack_rows(rng, x_range, y_range, fp, lambda r: 0, (0.0, 0.03), 6.0, overhang=0.05)
    if across:  # one column only
        placed = [p for p in placed if p.x - p.ex <= x_range[0] + 0.05]
    out = []
    for p in placed:
        yaw = p.yaw + (np.pi / 2 if across else 0.0) + (np.pi if rng.random() < 0.5 else 0.0)
        R = euler_to_matrix(np.array([np.degrees(yaw), *rng.uniform(-2, 2, 2)]), "ZYX")
        T = make_transform(R, np.array([p.x, p.y, 0.0]))
        out.append(_Package("sack", name, T, (shape.length, shape.width, shape.height)))
    return out


def _render_pallet_world(
    cfg: SceneConfig, camera: CameraModel, rng: np.random.Generator
) -> tuple[RenderedView, np.ndarray, list[BagTruth], float]:
    """Cartons and/or sacks on a pallet that stands on a floor, with clutter beside it
    (``cfg.world == "pallet"``), or on one infinite plane (``"plane"``); the view, the camera's
    pose, the packages and the floor's height (world frame)."""
    K = camera.intrinsics()
    pallet_world = cfg.resolved_world == "pallet"
    deck = rng.uniform(*cfg.deck_height) if pallet_world else 0.0
    pallet = make_pallet(rng, deck) if pallet_world else None
    if pallet_world:
        T_world_camera = _pallet_camera(cfg, rng, deck)
        x_range = (-pallet.length / 2, pallet.length / 2)
        y_range = (-pallet.width / 2, pallet.width / 2)
    else:  # the plane scenes' camera
        height = rng.uniform(*cfg.camera_height)
        tilt = rng.uniform(-cfg.camera_tilt_deg, cfg.camera_tilt_deg, 2)
        R_wc = euler_to_matrix(
            np.array([rng.uniform(-180, 180), tilt[0], tilt[1]]), "ZYX"
        ) @ np.diag([1.0, -1.0, -1.0])
        T_world_camera = make_transform(R_wc, np.array([*rng.uniform(-0.1, 0.1, 2), height]))
        x_range, y_range = (-0.6, 0.6), (-0.5, 0.5)
    T_camera_world = inverse(T_world_camera)
    canvas = Canvas.empty(camera.height, camera.width)
    draw_plane(canvas, K, T_world_camera, -deck)  # the floor (or the one plane)
    if pallet_world:
        for s in pallet.solids:
            draw_solid(canvas, K, T_camera_world, s)
        for s in machine_frame(rng, K, T_world_camera, pallet):
            draw_solid(canvas, K, T_camera_world, s)
        pix_floor = ((T_world_camera[2, 3] + deck) / K.fx) ** 2
        pts, nrm = cable_samples(rng, K, T_world_camera, pallet, pix_floor)
        if len(pts):
            pc = pts @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
            nc = nrm @ T_camera_world[:3, :3].T
            dark = np.full(len(pc), DARK if rng.random() < 0.5 else PLAIN, dtype=np.uint8)
            splat(canvas, K, pc, nc, NO_OBJECT, dark)

    bags: list[BagTruth] = []
    bounds: list[Solid] = []  # each package's bounding box, for the stretch wrap
    pix = (T_world_camera[2, 3] / K.fx) ** 2
    for i, pkg in enumerate(_place_packages(cfg, rng, x_range, y_range)):
        if pkg.kind == "carton":
            box = parse_box_spec(pkg.template)
            tape = rng.uniform(0.024, 0.03) if rng.random() < cfg.tape_probability else 0.0
            marks = TopMarks(
                tape, _label_rects(rng, box.length / 2, box.width / 2, cfg.label_probability)
            )
            # rounded cardboard edges: the top falls 10-25 mm over its last 8-20 mm
            edge = (rng.uniform(*cfg.carton_edge_drop), rng.uniform(*cfg.carton_edge_width))
            s = Solid(pkg.T_world_obj, np.array(box.size) / 2, i, marks, *edge)
            draw_solid(canvas, K, T_camera_world, s)
            footprint = solid_footprint(K, T_camera_world, s)
            bounds.append(s)
        else:
            shape = get_template(pkg.template)
            deform = Deformation.random(shape, rng, cfg.deformation)
            n = int(min(4e6, 6 * shape.length * shape.width / pix))
            top = sample_sack_top(shape, n, rng)
            rects = _label_rects(rng, shape.length / 4, shape.width / 4, cfg.label_probability)
            mat = np.full(len(top), PLAIN, dtype=np.uint8)
            for x0, x1, y0, y1 in rects:
                inside = (top[:, 0] >= x0) & (top[:, 0] <= x1)
                mat[inside & (top[:, 1] >= y0) & (top[:, 1] <= y1)] = DARK
            footprint = _splat_sack(
                canvas, K, T_camera_world @ pkg.T_world_obj, shape, deform, top, i, mat
            )
            centre = pkg.T_world_obj.copy()
            centre[:3, 3] += centre[:3, 2] * shape.height / 2
            bounds.append(Solid(centre, np.array(pkg.size) / 2, i))
        kind = "carton" if pkg.kind == "carton" else "sack"
        T_truth = pkg.T_world_obj
        if kind == "carton":  # the template frame's origin: the centre of the box's bottom
            T_truth = T_truth @ make_transform(np.eye(3), np.array([0.0, 0.0, -pkg.size[2] / 2]))
        bags.append(BagTruth(i, pkg.template, T_truth, 0, 0, footprint, kind))
    _fill_see_through(canvas.depth, canvas.label, canvas.normal_cos)

    wrap = Canvas.empty(camera.height, camera.width)
    if pallet_world and rng.random() < cfg.wrap_probability:
        for s in wrap_solids(bounds, rng):
            draw_solid(wrap, K, T_camera_world, s)
    view = RenderedView(canvas.depth, canvas.normal_cos, canvas.material, wrap.depth)
    return view, T_world_camera, _count_visible(bags, canvas.label), -deck


def render_scene(
    seed: int,
    cfg: SceneConfig | None = None,
    camera: CameraModel | None = None,
    sensor: str | SensorModel | None = None,
) -> Scene:
    """Renders scene ``seed``: a pure function of the seed and the configs.

    ``sensor`` (a ``SENSORS`` name or a ``SensorModel``) defaults to the structured-light
    sensor with ``camera``'s noise settings, the scenes' sensor before issue #15. Sacks on the
    plane (the default ``SceneConfig``) are drawn as they always were; the sensor draws its
    random effects after the scene, so one seed and kind give the same geometry under every
    sensor.
    """
    cfg = cfg or SceneConfig()
    camera = camera or CameraModel()
    sensor = get_sensor(sensor) if sensor is not None else camera.sensor()
    K = camera.intrinsics()
    if cfg.kind == "sacks" and cfg.resolved_world == "plane":
        rng = np.random.default_rng([20261215, seed])
        view, T_world_camera, bags = _render_plane_sacks(cfg, camera, rng)
        floor = 0.0
        sensor_rng = rng  # as the scenes always drew it
    else:
        rng = np.random.default_rng([20261215, seed, KINDS.index(cfg.kind) + 1])
        view, T_world_camera, bags, floor = _render_pallet_world(cfg, camera, rng)
        sensor_rng = np.random.default_rng([20261215, seed, 100])
    extra_rng = np.random.default_rng([20261215, seed, 101])
    depth = apply_sensor(view, sensor, K.fx, K.cx, sensor_rng, extra_rng)
    T_base_world = make_transform(np.eye(3), -np.asarray(cfg.base_offset))
    return Scene(
        depth,
        K,
        T_world_camera,
        T_base_world,
        bags,
        cfg.kind,
        sensor.name,
        cfg.resolved_world,
        floor,
    )


def write_scene(scene: Scene, out_dir: Path, stem: str) -> list[Path]:
    """Writes ``stem.ply`` (camera frame), ``stem_depth.png`` + ``stem_intrinsics.json``,
    ``stem_truth.json`` (each package's kind, template and pose in the camera and base
    frames, and the scene's kind, sensor and world) and ``stem_hand_eye.json``."""
    from bagreg.io import depth_to_points, write_depth_png, write_ply

    out_dir.mkdir(parents=True, exist_ok=True)
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    files = [write_ply(out_dir / f"{stem}.ply", pts, overwrite=True)]
    write_depth_png(out_dir / f"{stem}_depth.png", scene.depth, scene.intrinsics.depth_scale)
    files.append(out_dir / f"{stem}_depth.png")
    scene.intrinsics.to_json(out_dir / f"{stem}_intrinsics.json")
    files.append(out_dir / f"{stem}_intrinsics.json")
    T_cw = inverse(scene.T_world_camera)
    truth = {
        "bags": [
            {
                "id": b.id,
                "kind": b.kind,
                "template": b.template,
                "layer": b.layer,
                "visible_pixels": b.visible_points,
                "footprint_pixels": b.footprint_pixels,
                "T_camera_bag": (T_cw @ b.T_world_bag).tolist(),
                "T_base_bag": (scene.T_base_world @ b.T_world_bag).tolist(),
            }
            for b in scene.bags
        ],
        "T_base_camera": scene.T_base_camera.tolist(),
        "floor_z_base": scene.floor_z,
        "intrinsics": asdict(scene.intrinsics),
        "scene": {"kind": scene.kind, "sensor": scene.sensor, "world": scene.world},
    }
    (out_dir / f"{stem}_truth.json").write_text(json.dumps(truth, indent=2) + "\n")
    (out_dir / f"{stem}_hand_eye.json").write_text(
        json.dumps({"T_base_camera": scene.T_base_camera.tolist()}, indent=2) + "\n"
    )
    files += [out_dir / f"{stem}_truth.json", out_dir / f"{stem}_hand_eye.json"]
    return files


def synth(
    out_dir: Path,
    scenes: int,
    seed: int = 0,
    cfg: SceneConfig | None = None,
    sensor: str | SensorModel | None = None,
) -> list[Path]:
    """``bagreg synth``: ``scenes`` scenes ``scene_0000 ...`` from seeds ``seed, seed+1, ...``."""
    if scenes < 1:
        raise BagregError(f"--scenes must be >= 1, got {scenes}")
    files: list[Path] = []
    for i in range(scenes):
        scene = render_scene(seed + i, cfg, sensor=sensor)
        files += write_scene(scene, out_dir, f"scene_{seed + i:04d}")
    return files
