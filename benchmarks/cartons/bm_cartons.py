"""Touching cartons on synthetic pallets: found, pose errors and time (data.carton_pallet).

    .venv/bin/python benchmarks/cartons/bm_cartons.py [--seeds 0-2] [--locate]
                                                      [--out benchmarks/cartons/results]

For each seed: 13 cartons (11 of 0.40 x 0.30 x 0.20 m, 2 of 0.60 x 0.40 x 0.25 m) touching
with 0-10 mm gaps, yaw jitter +-3 deg, on a deck 0.14 m above a floor that fills the view, a
machine frame at a corner, a camera 2.3 m above the floor tilted 8 deg, depth noise 3 mm in
1 mm steps, 9% invalid pixels. The search runs on the pallet's ROI; with ``--locate`` the whole
``locate`` (both templates, ``--roi``) is timed instead, from the frame's 16-bit depth PNG
(decoding included), with its stages. Writes ``summary.json`` with the
machine's load: other jobs on the two cores inflate every time (``cpu_ms`` is the process's
CPU time, less inflated by them).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

SPECS = "box:0.4x0.3x0.2,box:0.6x0.4x0.25"
ROI = "-0.02,1.75,-0.02,1.45"


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def _errors(scene, poses: list[tuple[str, np.ndarray]]) -> dict:
    """Per-carton centre (mm) and yaw (deg, modulo the half turn) errors of the nearest
    reported carton of the right size; missed cartons counted."""
    from bagreg.app.templates import parse_template

    centre, yaw, missed, wrong = [], [], 0, 0
    for truth in scene.cartons:
        best = None
        for name, T in poses:
            d = float(np.hypot(T[0, 3] - truth.x, T[1, 3] - truth.y))
            if best is None or d < best[0]:
                best = (d, name, T)
        if best is None or best[0] > 0.05:
            missed += 1
            continue
        d, name, T = best
        s = parse_template(name)
        wrong += (s.length, s.width) != (truth.length, truth.width)
        centre.append(d * 1000.0)
        a = np.degrees(np.arctan2(T[1, 0], T[0, 0]) - truth.yaw)
        yaw.append(abs((a + 90.0) % 180.0 - 90.0))
    return {"centre_mm": centre, "yaw_deg": yaw, "missed": missed, "wrong_size": int(wrong)}


def run(seed: int, use_locate: bool) -> dict:
    from bagreg.app.boxes import find_cartons
    from bagreg.app.support import parse_roi, roi_mask
    from bagreg.app.templates import parse_templates
    from bagreg.data.carton_pallet import render
    from bagreg.io import depth_to_points

    scene = render(seed)
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    stages: dict[str, float] = {}
    if use_locate:  # from the 640x480 16-bit depth PNG a camera driver writes, decoding included
        import tempfile

        from bagreg.app.locate import LocateConfig, locate
        from bagreg.io.depth import read_depth_image, write_depth_png

        with tempfile.TemporaryDirectory() as tmp:
            png = Path(tmp) / "frame.png"
            write_depth_png(png, scene.depth)
            w0, c0 = time.perf_counter(), time.process_time()
            pts = read_depth_image(png, scene.intrinsics).points
            stages["decode"] = (time.perf_counter() - w0) * 1000.0
            cfg = LocateConfig(roi=tuple(parse_roi(ROI).as_list()[:4]))
            res = locate(pts, SPECS, scene.T_base_camera, cfg)
        stages.update(res.timing_ms)
        poses = [(b.template, b.T_frame_bag) for b in res.bags]
    else:
        w0, c0 = time.perf_counter(), time.process_time()
        frame = pts[np.isfinite(pts).all(axis=1)]
        pts = frame[roi_mask(frame, parse_roi(ROI), scene.T_base_camera)]
        specs = parse_templates(SPECS)
        found = find_cartons(pts, specs, frame=frame).cartons  # as locate calls it
        poses = [(specs[f.spec].name, scene.T_base_camera @ f.T_camera_bag) for f in found]
    wall, cpu = (time.perf_counter() - w0) * 1000.0, (time.process_time() - c0) * 1000.0
    row = {"seed": seed, "wall_ms": wall, "cpu_ms": cpu, "reported": len(poses)}
    return row | ({"stages_ms": stages} if stages else {}) | _errors(scene, poses)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-2", help="first-last seed (inclusive)")
    ap.add_argument("--locate", action="store_true", help="time the whole locate")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = ap.parse_args()
    from bagreg.provenance import git_revision

    load_before = os.getloadavg()[0]
    run(0, args.locate)  # warm-up: imports, template clouds
    rows = [run(s, args.locate) for s in _seeds(args.seeds)]
    centre = [e for r in rows for e in r["centre_mm"]]
    yaw = [e for r in rows for e in r["yaw_deg"]]
    summary = {
        "what": "whole locate" if args.locate else "find_cartons (support, search, poses)",
        "seeds": args.seeds,
        "cartons": 13 * len(rows),
        "found": len(centre),
        "missed": sum(r["missed"] for r in rows),
        "wrong_size": sum(r["wrong_size"] for r in rows),
        "reported": sum(r["reported"] for r in rows),
        "centre_mm": {"median": statistics.median(centre), "max": max(centre)} if centre else {},
        "yaw_deg": {"median": statistics.median(yaw), "max": max(yaw)} if yaw else {},
        "centre_over_10mm": int(sum(e > 10.0 for e in centre)),
        "yaw_over_2deg": int(sum(e > 2.0 for e in yaw)),
        "wall_ms_median": statistics.median(r["wall_ms"] for r in rows),
        "cpu_ms_median": statistics.median(r["cpu_ms"] for r in rows),
        # --locate: the median of each stage (decode: the depth PNG to points)
        "stages_ms_median": {
            k: statistics.median(r["stages_ms"][k] for r in rows if k in r["stages_ms"])
            for k in rows[0].get("stages_ms", {})
        },
        "load_average": [load_before, os.getloadavg()[0]],
        "cores": os.cpu_count(),
        "revision": git_revision(),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "per_seed": [
            {k: v for k, v in r.items() if k not in ("centre_mm", "yaw_deg")} for r in rows
        ],
    }
    args.out.mkdir(parents=True, exist_ok=True)
    name = f"summary{'_locate' if args.locate else ''}_{args.seeds}.json"
    (args.out / name).write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if k != "per_seed"}, indent=2))


if __name__ == "__main__":
    main()
