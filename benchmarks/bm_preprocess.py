"""Preprocessing speed on a 300k-point and a 2M-point frame, beside Open3D's own calls.

    .venv/bin/python benchmarks/bm_preprocess.py [--repeats 5] [--out benchmarks/results]

The frames are synthetic top-down pallet scenes seen through a pinhole camera (a plane at
2.0 m with 6 sacks, 2 mm depth noise and 0.5% flying pixels) at 640x480 (307k points) and
1920x1080 (2.07M points), processed with a bag cell's settings
(configs/preprocess_bagcell.yaml: 1.5 cm voxels, k=10 for the statistical filter). Open3D's
column runs its own calls with the same parameters on the same data. Each time is the
median of ``--repeats`` runs after one warm-up run, on this machine's CPU threads.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "preprocess_bagcell.yaml"


def frame(width: int, height: int, seed: int = 0) -> np.ndarray:
    """A top-down camera frame ``(width * height, 3)``: pallet plane 2.0 m below the camera,
    six 25 kg sacks (0.80 x 0.50 x 0.12 m) in two rows, 2 mm depth noise, 0.5% flying pixels.
    Pixel rays are back-projected with a 70 x 55 degree field of view."""
    from bagreg.data.bags import SackShape

    rng = np.random.default_rng(seed)
    fx = width / 2 / np.tan(np.radians(35))
    fy = height / 2 / np.tan(np.radians(27.5))
    u, v = np.meshgrid(np.arange(width) - width / 2, np.arange(height) - height / 2)
    rx, ry = u / fx, v / fy  # ray directions (x/z, y/z)
    z = np.full(u.shape, 2.0)
    sack = SackShape()
    for i in range(6):
        cx, cy = -0.9 + 0.9 * (i % 3), -0.3 + 0.6 * (i // 3)
        yaw = rng.uniform(-0.1, 0.1)  # small, so that neighbouring sacks do not touch
        c, s = np.cos(yaw), np.sin(yaw)
        # height under each ray at the pallet depth (the bags are thin next to 2 m)
        x, y = rx * 2.0 - cx, ry * 2.0 - cy
        bx, by = c * x + s * y, -s * x + c * y
        inside = (np.abs(bx) < sack.length / 2) & (np.abs(by) < sack.width / 2)
        z = np.where(inside, np.minimum(z, 2.0 - sack.top_height(bx, by)), z)
    z = z + rng.normal(0, 0.002, z.shape)
    flying = rng.random(z.shape) < 0.005
    z[flying] = rng.uniform(1.0, 2.0, flying.sum())
    return np.stack([rx * z, ry * z, z], axis=-1).reshape(-1, 3)


def median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1000.0)
    return statistics.median(times)


def bench(width: int, height: int, repeats: int) -> dict:
    import open3d as o3d

    from bagreg.config import load_yaml
    from bagreg.preprocess import PreprocessConfig, preprocess

    pts = frame(width, height)
    n_points = len(pts)
    cfg = load_yaml(PreprocessConfig, CONFIG)
    stages: dict[str, list[float]] = {}
    preprocess(pts, cfg)
    for _ in range(repeats):
        seg = preprocess(pts, cfg)
        for k, v in seg.timings_ms.items():
            stages.setdefault(k, []).append(v)
    ours = {k: statistics.median(v) for k, v in stages.items()}

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    vox = pc.voxel_down_sample(cfg.voxel.size)
    _, inl = vox.segment_plane(cfg.plane.distance, 3, cfg.plane.iterations)
    rest = vox.select_by_index(inl, invert=True)
    o3d_times = {
        "voxel": median_ms(lambda: pc.voxel_down_sample(cfg.voxel.size), repeats),
        "plane": median_ms(
            lambda: vox.segment_plane(cfg.plane.distance, 3, cfg.plane.iterations), repeats
        ),
        "outliers": median_ms(
            lambda: rest.remove_statistical_outlier(cfg.outliers.k, cfg.outliers.std_ratio), repeats
        ),
        "cluster (dbscan)": median_ms(
            lambda: rest.cluster_dbscan(cfg.cluster.eps, cfg.cluster.min_points), repeats
        ),
    }
    o3d_times["total"] = sum(o3d_times.values())
    # Farthest point sampling of one sack (the largest instance) to 1024 points, both backends.
    from bagreg.preprocess import farthest_point_sampling

    bag = max(seg.instances, key=lambda i: len(i.points)).points
    fps = {
        backend: median_ms(lambda b=backend: farthest_point_sampling(bag, 1024, 0, b), repeats)
        for backend in ("open3d", "numpy")
    }
    return {
        "points": n_points,
        "after_voxel": len(seg.points),
        "instances": len(seg.instances),
        "bagreg_ms": ours,
        "open3d_ms": o3d_times,
        "fps_one_instance": {"points": len(bag), "samples": 1024, "ms": fps},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = ap.parse_args()
    import open3d
    import torch

    rows = [bench(w, h, args.repeats) for w, h in ((640, 480), (1920, 1080))]
    meta = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "open3d": open3d.__version__,
        "torch": torch.__version__,
        "repeats": args.repeats,
        "config": str(CONFIG.relative_to(CONFIG.parents[1])),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bm_preprocess.json").write_text(
        json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n"
    )
    lines = [
        f"# Preprocessing time per stage (ms, median of {args.repeats} runs)",
        "",
        f"{meta['date']}, {meta['cpus']} CPUs, numpy {meta['numpy']}, Open3D {meta['open3d']}.",
        "",
    ]
    for r in rows:
        lines += [
            f"## {r['points']:,} points ({r['after_voxel']:,} after the voxel grid, "
            f"{r['instances']} instances)",
            "",
            "| stage | bagreg | Open3D |",
            "|---|---|---|",
        ]
        for k in ("voxel", "plane", "outliers", "cluster", "sample", "total"):
            o = r["open3d_ms"].get(k if k != "cluster" else "cluster (dbscan)")
            lines.append(
                f"| {k} | {r['bagreg_ms'].get(k, float('nan')):.1f} | "
                f"{'-' if o is None else f'{o:.1f}'} |"
            )
        f = r["fps_one_instance"]
        lines += [
            "",
            f"Farthest point sampling of the largest instance ({f['points']} points) to "
            f"1024: Open3D {f['ms']['open3d']:.1f} ms, numpy reference {f['ms']['numpy']:.1f} ms.",
            "",
        ]
    lines += [
        "The Open3D column has no sampling stage (its total omits it). Target: the whole",
        "pipeline under 150 ms for a 640x480 frame on two cores.",
        "",
    ]
    (args.out / "bm_preprocess.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
