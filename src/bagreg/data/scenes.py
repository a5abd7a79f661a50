"""Synthetic bag scenes seen by a top-down depth camera, with ground truth.

World frame: the pallet (or conveyor) surface is ``z = 0``, z up; the robot base frame is
the world frame shifted by ``base_offset``. The camera hangs ``camera_height`` above the
pallet looking down, slightly tilted. Bags are sampled densely on their (deformed) top
surfaces, projected through the pinhole model and z-buffered, so only what the camera sees is
kept (occlusion by neighbours and upper layers included). Then the sensor: depth noise that
grows with distance squared (structured light / stereo), dropouts at grazing angles, flying
pixels on depth edges, and depth quantisation.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from bagreg.data.bags import TEMPLATES, Deformation, SackShape, get_template, sample_sack_top
from bagreg.errors import BagregError
from bagreg.geometry import euler_to_matrix, inverse, make_transform
from bagreg.io.depth import CameraIntrinsics


@dataclass(frozen=True)
class CameraModel:
    """A top-down structured-light camera.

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


@dataclass(frozen=True)
class SceneConfig:
    #: camera height above the pallet, metres (the paper's camera sits 1.5-2.5 m up)
    camera_height: tuple[float, float] = (1.6, 2.2)
    #: camera tilt from straight down, degrees (each of two axes ~ U[-t, t])
    camera_tilt_deg: float = 4.0
    #: bags in the first layer, and the chance of a partial second layer on top
    bags: tuple[int, int] = (1, 6)
    second_layer_probability: float = 0.3
    #: deformation strength (0 = every bag is its template)
    deformation: float = 1.0
    #: templates to draw from (empty: all eight)
    templates: tuple[str, ...] = ()
    #: robot base position in the world (pallet) frame, metres
    base_offset: tuple[float, float, float] = (-1.2, 0.0, -0.3)


class BagTruth(NamedTuple):
    """A bag of a scene: its pose, layer, the pixels it shows and the pixels it would show
    with nothing in front of it (``visible_points / footprint_pixels`` is its visible part)."""

    id: int
    template: str
    T_world_bag: np.ndarray
    layer: int
    visible_points: int
    footprint_pixels: int = 0


class Scene(NamedTuple):
    """A rendered scene: ``depth`` ``(H, W)`` metres (NaN invalid), camera intrinsics, poses."""

    depth: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_camera: np.ndarray
    T_base_world: np.ndarray
    bags: list[BagTruth]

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


def render_scene(
    seed: int, cfg: SceneConfig | None = None, camera: CameraModel | None = None
) -> Scene:
    """Renders scene ``seed``: deterministic for a given seed and configs."""
    cfg = cfg or SceneConfig()
    camera = camera or CameraModel()
    rng = np.random.default_rng([20261215, seed])
    K = camera.intrinsics()
    height = rng.uniform(*cfg.camera_height)
    tilt = rng.uniform(-cfg.camera_tilt_deg, cfg.camera_tilt_deg, 2)
    # Camera looking down: its z axis along world -z, x along world x.
    R_wc = euler_to_matrix(np.array([rng.uniform(-180, 180), tilt[0], tilt[1]]), "ZYX") @ np.diag(
        [1.0, -1.0, -1.0]
    )
    T_world_camera = make_transform(R_wc, np.array([*rng.uniform(-0.1, 0.1, 2), height]))
    T_camera_world = inverse(T_world_camera)
    H, W = camera.height, camera.width
    depth = np.full((H, W), np.inf)
    label = np.full((H, W), -1, dtype=np.int64)
    normal_cos = np.ones((H, W))

    # Background: the pallet plane z = 0, ray by ray.
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u, float)], -1)  # z=1
    rays_w = rays @ R_wc.T  # (H, W, 3) directions in the world
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -T_world_camera[2, 3] / rays_w[..., 2]  # world z = 0
    depth = np.where(lam > 0, lam, np.inf)  # depth along the camera z axis (rays have z=1)
    normal_cos = np.abs(rays_w[..., 2]) / np.linalg.norm(rays_w, axis=-1)

    bags = []
    for i, (name, shape, T_wb, layer) in enumerate(_place_bags(cfg, rng)):
        deform = Deformation.random(shape, rng, cfg.deformation)
        area = shape.length * shape.width
        # oversample: about 6 surface points per pixel footprint at this distance
        pix = (height / K.fx) ** 2
        n = int(min(4e6, 6 * area / pix))
        top = sample_sack_top(shape, n, rng)
        pts_b = deform.apply(shape, top)
        nrm_b = _deformed_normals(shape, deform, top)  # for the dropouts and the depth
        T_cb = T_camera_world @ T_wb
        pc = pts_b @ T_cb[:3, :3].T + T_cb[:3, 3]
        nc = nrm_b @ T_cb[:3, :3].T
        z = pc[:, 2]
        ok = z > 0.1
        px = np.round(pc[ok, 0] / z[ok] * K.fx + K.cx).astype(int)
        py = np.round(pc[ok, 1] / z[ok] * K.fy + K.cy).astype(int)
        inside = (px >= 0) & (px < W) & (py >= 0) & (py < H)
        # the pixels the bag would cover in a boundless image with nothing in front of it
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
        cosang = np.abs(
            (
                nc[ok][inside]
                * (pc[ok][inside] / np.linalg.norm(pc[ok][inside], axis=1, keepdims=True))
            ).sum(1)
        )
        order = np.argsort(-zz)  # far first, so the nearest point of a pixel is written last
        flat = py[order] * W + px[order]
        d_flat, l_flat, c_flat = depth.reshape(-1), label.reshape(-1), normal_cos.reshape(-1)
        nearer = zz[order] < d_flat[flat]
        d_flat[flat[nearer]] = zz[order][nearer]
        l_flat[flat[nearer]] = i
        c_flat[flat[nearer]] = cosang[order][nearer]
        bags.append((i, name, T_wb, layer, footprint))

    _fill_see_through(depth, label, normal_cos)

    # Sensor effects.
    valid = np.isfinite(depth)
    grazing = normal_cos < np.cos(np.radians(camera.dropout_angle_deg))
    depth[grazing] = np.nan
    noisy = depth + rng.normal(0.0, 1.0, depth.shape) * camera.noise_at_1m * depth**2
    # flying pixels: on depth edges, some pixels report a value between the two sides (a
    # mix of this pixel's depth and its neighbour's across the edge, toward that neighbour)
    d = np.where(np.isfinite(depth), depth, np.nan)
    pad = np.pad(d, 1, mode="edge")
    diffs = np.stack([pad[:-2, 1:-1] - d, pad[2:, 1:-1] - d, pad[1:-1, :-2] - d, pad[1:-1, 2:] - d])
    diffs = np.nan_to_num(diffs, nan=0.0)  # a neighbour with no depth makes no flying pixel
    across = np.take_along_axis(diffs, np.abs(diffs).argmax(axis=0)[None], axis=0)[0]
    jump = np.abs(across)
    edge = (jump > 0.03) & valid & ~grazing & (rng.random(depth.shape) < camera.flying_fraction)
    noisy[edge] += rng.uniform(0.0, 1.0, edge.sum()) * across[edge]
    noisy = np.round(noisy / camera.quantisation) * camera.quantisation
    noisy[~np.isfinite(depth)] = np.nan
    T_base_world = make_transform(np.eye(3), -np.asarray(cfg.base_offset))
    truths = [
        BagTruth(i, name, T, layer, int((label == i).sum()), foot)
        for i, name, T, layer, foot in bags
    ]
    return Scene(noisy, K, T_world_camera, T_base_world, truths)


def write_scene(scene: Scene, out_dir: Path, stem: str) -> list[Path]:
    """Writes ``stem.ply`` (camera frame), ``stem_depth.png`` + ``stem_intrinsics.json``,
    ``stem_truth.json`` (poses in camera and base frames) and ``stem_hand_eye.json``."""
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
        "intrinsics": asdict(scene.intrinsics),
    }
    (out_dir / f"{stem}_truth.json").write_text(json.dumps(truth, indent=2) + "\n")
    (out_dir / f"{stem}_hand_eye.json").write_text(
        json.dumps({"T_base_camera": scene.T_base_camera.tolist()}, indent=2) + "\n"
    )
    files += [out_dir / f"{stem}_truth.json", out_dir / f"{stem}_hand_eye.json"]
    return files


def synth(out_dir: Path, scenes: int, seed: int = 0, cfg: SceneConfig | None = None) -> list[Path]:
    """``bagreg synth``: ``scenes`` scenes ``scene_0000 ...`` from seeds ``seed, seed+1, ...``."""
    if scenes < 1:
        raise BagregError(f"--scenes must be >= 1, got {scenes}")
    files: list[Path] = []
    for i in range(scenes):
        files += write_scene(render_scene(seed + i, cfg), out_dir, f"scene_{seed + i:04d}")
    return files
