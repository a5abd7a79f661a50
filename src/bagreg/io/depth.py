"""Depth images and pinhole intrinsics -> organised point clouds in the camera frame."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from bagreg.errors import BagregError, PointCloudFileError
from bagreg.io.types import PointCloud, finite_cloud


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a depth camera (OpenCV convention: x right, y down, z forward).

    Attributes:
        width, height: image size in pixels.
        fx, fy: focal lengths in pixels.
        cx, cy: principal point in pixels (column, row).
        depth_scale: stored depth units per metre (1000 for a PNG in millimetres).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale: float = 1000.0

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise BagregError(f"intrinsics: image size {self.width}x{self.height} is not positive")
        if self.fx <= 0 or self.fy <= 0:
            raise BagregError(f"intrinsics: focal lengths fx={self.fx}, fy={self.fy} must be > 0")
        if self.depth_scale <= 0:
            raise BagregError(f"intrinsics: depth_scale={self.depth_scale} must be > 0")

    @property
    def K(self) -> np.ndarray:
        """The 3x3 camera matrix."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def to_json(self, path: str | os.PathLike) -> None:
        Path(path).write_text(json.dumps(asdict(self), indent=2) + "\n")


def read_intrinsics(path: str | os.PathLike) -> CameraIntrinsics:
    """Reads intrinsics JSON: either bagreg's flat form
    ``{"width", "height", "fx", "fy", "cx", "cy", "depth_scale"}``, or Open3D's
    ``{"width", "height", "intrinsic_matrix": [9 numbers, column-major]}``, or a row-major
    ``"K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``. ``depth_scale`` defaults to 1000.
    """
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except OSError as e:
        raise PointCloudFileError(path, f"cannot read intrinsics: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise PointCloudFileError(path, f"intrinsics are not valid JSON ({e.msg})") from None
    try:
        if "intrinsic_matrix" in d:
            K = np.asarray(d["intrinsic_matrix"], dtype=np.float64).reshape(3, 3).T
        elif "K" in d:
            K = np.asarray(d["K"], dtype=np.float64).reshape(3, 3)
        else:
            K = np.array([[d["fx"], 0, d["cx"]], [0, d["fy"], d["cy"]], [0, 0, 1]], np.float64)
        return CameraIntrinsics(
            int(d["width"]),
            int(d["height"]),
            float(K[0, 0]),
            float(K[1, 1]),
            float(K[0, 2]),
            float(K[1, 2]),
            float(d.get("depth_scale", 1000.0)),
        )
    except (KeyError, TypeError, ValueError) as e:
        raise PointCloudFileError(
            path,
            f"intrinsics JSON lacks or mangles a field ({e}); "
            "expected width, height, fx, fy, cx, cy",
        ) from None


def depth_to_points(depth_m: np.ndarray, K: CameraIntrinsics) -> np.ndarray:
    """Back-projects a depth image ``(H, W)`` in metres to ``(H, W, 3)`` camera-frame points.

    Pixels with depth <= 0 or non-finite become NaN (invalid), as organised PCD files do.
    """
    h, w = depth_m.shape
    u = np.arange(w, dtype=np.float64)[None, :]
    v = np.arange(h, dtype=np.float64)[:, None]
    z = np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m, np.nan).astype(np.float64)
    x = (u - K.cx) / K.fx * z
    y = (v - K.cy) / K.fy * z
    return np.stack([x, y, z], axis=-1)


def read_depth_image(png: str | os.PathLike, intrinsics: CameraIntrinsics) -> PointCloud:
    """Reads a 16-bit (or 32-bit integer) depth PNG into an organised point cloud in metres."""
    from PIL import Image

    png = Path(png)
    try:
        with Image.open(png) as im:
            depth = np.asarray(im)
    except FileNotFoundError:
        raise PointCloudFileError(png, "no such file") from None
    except OSError as e:
        raise PointCloudFileError(png, f"not a readable image ({e})") from None
    if depth.ndim != 2 or depth.dtype.kind not in "uif":
        raise PointCloudFileError(
            png, f"expected a single-channel depth image, got {depth.dtype} of shape {depth.shape}"
        )
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise PointCloudFileError(
            png,
            f"image is {depth.shape[1]}x{depth.shape[0]} but the "
            f"intrinsics are {intrinsics.width}x{intrinsics.height}",
        )
    pts = depth_to_points(depth.astype(np.float64) / intrinsics.depth_scale, intrinsics)
    return finite_cloud(pts.reshape(-1, 3), grid_shape=depth.shape)


def write_depth_png(
    path: str | os.PathLike, depth_m: np.ndarray, depth_scale: float = 1000.0
) -> None:
    """Writes a depth image in metres as a 16-bit PNG (0 = invalid), rounding to 1/depth_scale."""
    from PIL import Image

    d = np.where(np.isfinite(depth_m), depth_m * depth_scale, 0)
    if d.max(initial=0) > 65535:
        raise BagregError(
            f"depth up to {np.nanmax(depth_m):.2f} m does not fit 16 bits at "
            f"depth_scale={depth_scale}"
        )
    Image.fromarray(np.round(d).astype(np.uint16)).save(path)
