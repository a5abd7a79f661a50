"""One entry point for every point cloud file bagreg reads, chosen by the file's suffix."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from bagreg.errors import PointCloudFileError
from bagreg.io.ply import read_ply, read_ply_mesh, triangulate
from bagreg.io.types import Mesh, PointCloud, finite_cloud

POINT_CLOUD_SUFFIXES = (".ply", ".pcd", ".xyz", ".txt", ".pts", ".csv", ".npy", ".npz", ".off")


def read_point_cloud(path: str | os.PathLike) -> PointCloud:
    """Reads PLY, PCD, XYZ/TXT/PTS/CSV, NPY/NPZ or OFF (vertices) as ``(N, 3)`` points in metres.

    Non-finite points are dropped and counted in ``num_dropped``. A file that is missing,
    empty, truncated, of an unknown format or without a single finite point raises
    ``PointCloudFileError`` naming the file and the problem. For depth PNGs use
    ``read_depth_image`` (it needs intrinsics).
    """
    path = Path(path)
    if not path.is_file():
        raise PointCloudFileError(path, "no such file" if not path.exists() else "not a file")
    if path.stat().st_size == 0:
        raise PointCloudFileError(path, "the file is empty")
    suffix = path.suffix.lower()
    if suffix == ".ply":
        cloud = read_ply(path)
    elif suffix == ".pcd":
        from bagreg.io.pcd import read_pcd

        cloud = read_pcd(path)
    elif suffix in (".xyz", ".txt", ".pts", ".csv"):
        cloud = _read_text(path)
    elif suffix in (".npy", ".npz"):
        cloud = _read_numpy(path)
    elif suffix == ".off":
        cloud = finite_cloud(read_off(path).vertices)
    elif suffix in (".png", ".tif", ".tiff"):
        raise PointCloudFileError(
            path,
            "a depth image needs camera intrinsics; pass them "
            "(for example --intrinsics camera.json)",
        )
    else:
        raise PointCloudFileError(
            path,
            f"unknown point cloud format {suffix!r}; supported: " + ", ".join(POINT_CLOUD_SUFFIXES),
        )
    if len(cloud) == 0:
        what = f" (all {cloud.num_dropped} points are NaN/inf)" if cloud.num_dropped else ""
        raise PointCloudFileError(path, f"no finite points{what}")
    return cloud


def read_scene(path: str | os.PathLike, intrinsics: str | os.PathLike | None = None) -> PointCloud:
    """A camera frame: a depth PNG with its intrinsics JSON, or any point cloud file."""
    path = Path(path)
    if path.suffix.lower() == ".png":
        from bagreg.io.depth import read_depth_image, read_intrinsics

        if intrinsics is None:
            raise PointCloudFileError(
                path,
                "a depth image needs camera intrinsics; pass them "
                "(for example --intrinsics camera.json)",
            )
        return read_depth_image(path, read_intrinsics(intrinsics))
    return read_point_cloud(path)


def read_mesh(path: str | os.PathLike) -> Mesh:
    """Reads a triangle mesh from OFF or PLY."""
    path = Path(path)
    if not path.is_file():
        raise PointCloudFileError(path, "no such file")
    suffix = path.suffix.lower()
    if suffix == ".off":
        return read_off(path)
    if suffix == ".ply":
        return read_ply_mesh(path)
    raise PointCloudFileError(path, f"unknown mesh format {suffix!r}; supported: .off, .ply")


def _read_text(path: Path) -> PointCloud:
    with open(path, errors="replace") as f:
        first = next((ln for ln in f if ln.strip() and not ln.lstrip().startswith("#")), "")
    delimiter = "," if "," in first else None
    try:
        arr = np.loadtxt(path, delimiter=delimiter, comments="#", ndmin=2, dtype=np.float64)
    except ValueError as e:
        raise PointCloudFileError(path, f"not a table of numbers ({e})") from None
    if arr.shape[1] < 3:
        raise PointCloudFileError(
            path, f"expected at least 3 columns (x y z), found {arr.shape[1]}"
        )
    normals = arr[:, 3:6] if arr.shape[1] >= 6 and path.suffix.lower() == ".xyz" else None
    return finite_cloud(arr[:, :3], normals=normals)


def _read_numpy(path: Path) -> PointCloud:
    try:
        loaded = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as e:
        raise PointCloudFileError(path, f"not a readable numpy file ({e})") from None
    if isinstance(loaded, np.lib.npyio.NpzFile):
        with loaded:
            keys = list(loaded.keys())
            key = next((k for k in ("points", "xyz", "pts") if k in keys), None)
            if key is None and len(keys) == 1:
                key = keys[0]
            if key is None:
                raise PointCloudFileError(
                    path,
                    f"NPZ has arrays {keys}; name the points 'points' (or store a single array)",
                )
            arr = loaded[key]
    else:
        arr = loaded
    if arr.dtype.kind not in "fiu":
        raise PointCloudFileError(path, f"array dtype {arr.dtype} is not numeric")
    if arr.ndim == 3 and arr.shape[-1] >= 3:  # organised (H, W, C)
        h, w = arr.shape[:2]
        return finite_cloud(arr[..., :3].reshape(-1, 3), grid_shape=(h, w))
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise PointCloudFileError(path, f"array of shape {arr.shape}: expected (N, 3) or (H, W, 3)")
    return finite_cloud(arr[:, :3])


def read_off(path: str | os.PathLike) -> Mesh:
    """Reads an OFF mesh, including ModelNet's quirk of counts glued to the keyword
    (``OFF8 12 0`` on the first line)."""
    path = Path(path)
    try:
        tokens = path.read_text(errors="replace").split("\n")
    except OSError as e:
        raise PointCloudFileError(path, f"cannot read: {e.strerror}") from None
    lines = [ln.split("#", 1)[0].strip() for ln in tokens]
    lines = [ln for ln in lines if ln]
    if not lines or not lines[0].upper().startswith(("OFF", "COFF", "NOFF")):
        raise PointCloudFileError(path, "not an OFF file (it does not start with 'OFF')")
    head = lines[0].upper()
    keyword = head[: head.index("OFF") + 3]
    rest = lines[0][len(keyword) :].split()
    body = lines[1:]
    if not rest:
        if not body:
            raise PointCloudFileError(path, "OFF file ends after its keyword")
        rest, body = body[0].split(), body[1:]
    try:
        nv, nf = int(rest[0]), int(rest[1])
    except (IndexError, ValueError):
        raise PointCloudFileError(path, f"OFF counts line {rest!r} is not 'V F E'") from None
    if len(body) < nv + nf:
        raise PointCloudFileError(
            path, f"truncated: {nv} vertices and {nf} faces declared, {len(body)} lines present"
        )
    try:
        verts = np.array([ln.split()[:3] for ln in body[:nv]], dtype=np.float64).reshape(nv, 3)
        polys = [np.array(ln.split(), dtype=np.int64) for ln in body[nv : nv + nf]]
    except ValueError:
        raise PointCloudFileError(path, "OFF vertex or face rows are malformed") from None
    faces = [p[1 : 1 + p[0]] for p in polys if len(p) > 0 and len(p) >= 1 + p[0]]
    tris = triangulate(faces)
    if tris.size and (tris.max() >= nv or tris.min() < 0):
        raise PointCloudFileError(path, "OFF face refers to a vertex that does not exist")
    return Mesh(verts, tris)


def sample_mesh_surface(mesh: Mesh, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points ``(n, 3)`` uniform on the mesh surface (triangles chosen by area)."""
    v = mesh.vertices[mesh.triangles]  # (F, 3 corners, 3)
    area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    if mesh.triangles.size == 0 or area.sum() <= 0:
        raise ValueError("the mesh has no triangles with area to sample from")
    tri = rng.choice(len(area), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    bary = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)  # (n, 3)
    return np.einsum("nk,nkd->nd", bary, v[tri])
