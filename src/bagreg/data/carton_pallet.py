"""Synthetic top-down depth frames of touching cartons on a pallet (RealSense-like), the fixed
test and benchmark pallet of the carton search (`bagreg.app.footprints`): a fixed layout and a
simple noise model, drawn with the scene renderer's ray-cast boxes (`bagreg.data.world`); the
general scene renderer with sensor models is `bagreg.data.scenes` (`--kind cartons`).

What a real frame of issue #15 showed, reproduced: cartons of two sizes touching with 0-10 mm
gaps and a few degrees of yaw, their rounded edges a ~20 mm dip where two meet, on a pallet
deck above a floor that fills the view, a machine frame in one corner, a camera ~2.3 m above
the floor tilted 8 degrees, depth noise sigma 3 mm in 1 mm steps and 9% invalid pixels.
The base frame: floor at z = 0, z up; the deck's corner at the origin.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bagreg.data.world import NO_MARKS, Canvas, Solid, draw_plane, draw_solid
from bagreg.geometry import inverse, make_transform
from bagreg.io.depth import CameraIntrinsics

#: a RealSense D435-class depth camera at 640x480
INTRINSICS = CameraIntrinsics(640, 480, 615.0, 615.0, 320.0, 240.0, 1000.0)
#: the deck's top above the floor, and its size (x, y), metres
DECK_HEIGHT, DECK_SIZE = 0.14, (1.72, 1.40)
#: how deep a carton's rounded edge falls at the very edge, and over what width, metres: two
#: touching cartons meet in a dip ~20 mm deep and ~25 mm wide, as the camera of issue #15 saw
EDGE_DROP, EDGE_WIDTH = 0.02, 0.012
SMALL, LARGE = (0.40, 0.30, 0.20), (0.60, 0.40, 0.25)


class Carton(NamedTuple):
    """A carton in the base frame: bottom centre ``(x, y, z)``, ``yaw`` (radians) and size."""

    x: float
    y: float
    z: float
    yaw: float
    length: float
    width: float
    height: float


class CartonScene(NamedTuple):
    depth: np.ndarray  # (480, 640) metres, NaN invalid
    intrinsics: CameraIntrinsics
    T_base_camera: np.ndarray
    cartons: list[Carton]  # the cartons to find (not the deck or machine frame)
    obstacles: list[Carton]  # the deck and the machine frame


def layout(rng: np.random.Generator, yaw_jitter_deg: float = 3.0) -> list[Carton]:
    """13 cartons (11 small, 2 large) in four misaligned rows on the deck, gaps 0-10 mm (the
    second row's gaps all 0)."""
    rows = [
        (0.02, [SMALL, SMALL, SMALL, SMALL], 0.0),
        (0.06, [SMALL, SMALL, SMALL, SMALL], 0.0),
        (0.02, [LARGE, LARGE, (SMALL[1], SMALL[0], SMALL[2])], 1.0),
        (0.10, [SMALL, SMALL], 1.0),
    ]
    out, y0 = [], 0.03
    for r, (x0, sizes, gap_scale) in enumerate(rows):
        x = x0
        depth = max(s[1] for s in sizes)
        for s in sizes:
            gap = rng.uniform(0.0, 0.010) if r != 1 else 0.0
            yaw = np.radians(rng.uniform(-yaw_jitter_deg, yaw_jitter_deg))
            L, W, H = s
            turn = np.pi / 2 if L < W else 0.0
            out.append(
                Carton(x + L / 2, y0 + W / 2, DECK_HEIGHT, yaw + turn, max(L, W), min(L, W), H)
            )
            x += L + gap
        y0 += depth + rng.uniform(0.0, 0.010) * gap_scale
    return out


def _solid(c: Carton, label: int) -> Solid:
    """The carton (or obstacle) as the world's ray-cast box, its top's edges rounded."""
    R = np.array(
        [[np.cos(c.yaw), -np.sin(c.yaw), 0.0], [np.sin(c.yaw), np.cos(c.yaw), 0.0], [0, 0, 1.0]]
    )
    centre = np.array([c.x, c.y, c.z + c.height / 2])
    half = np.array([c.length, c.width, c.height]) / 2
    return Solid(make_transform(R, centre), half, label, NO_MARKS, EDGE_DROP, EDGE_WIDTH)


def render(
    seed: int,
    cartons: list[Carton] | None = None,
    machine_frame: bool = True,
    deck: bool = True,
    noise: float = 0.003,
    invalid: float = 0.09,
    tilt_deg: float = 8.0,
    camera_height: float = 2.3,
) -> CartonScene:
    """A depth frame of ``cartons`` (default ``layout(rng)``) on the deck, seen from
    ``camera_height`` metres over the floor, aimed at the deck's centre."""
    rng = np.random.default_rng(seed)
    cartons = layout(rng) if cartons is None else cartons
    obstacles = []
    if deck:
        obstacles.append(
            Carton(DECK_SIZE[0] / 2, DECK_SIZE[1] / 2, 0.0, 0.0, *DECK_SIZE, DECK_HEIGHT)
        )
    if machine_frame:  # a column at the corner, beside the deck
        obstacles.append(Carton(-0.25, -0.2, 0.0, 0.0, 0.3, 0.3, 1.0))
    a = np.radians(tilt_deg)
    # looking down (camera z = -base z, x = base x), then tilted about the camera's x
    R_down = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
    R = R_down @ tilt
    target = np.array([DECK_SIZE[0] / 2, DECK_SIZE[1] / 2, DECK_HEIGHT])
    z_axis = R[:, 2]
    pos = target - z_axis * ((camera_height - DECK_HEIGHT) / -z_axis[2])
    T_base_camera = make_transform(R, pos)
    K = INTRINSICS
    canvas = Canvas.empty(K.height, K.width)
    draw_plane(canvas, K, T_base_camera, 0.0)  # the floor
    T_camera_base = inverse(T_base_camera)
    for i, c in enumerate([*obstacles, *cartons]):
        draw_solid(canvas, K, T_camera_base, _solid(c, i - len(obstacles)))
    z = canvas.depth.ravel()  # camera z of the nearest hit (inf: nothing)
    z = np.round((z + rng.normal(0.0, noise, z.shape)) * 1000.0) / 1000.0
    z[rng.random(z.shape) < invalid] = np.nan
    z[~np.isfinite(z)] = np.nan
    return CartonScene(z.reshape(K.height, K.width), K, T_base_camera, cartons, obstacles)
