"""Where the realistic scenes' carton poses miss "within 5 mm and 2 degrees", by distance.

    .venv/bin/python benchmarks/bags/pose_errors.py [--first-seed 52000] [--scenes 60]
                                                    [--sensor stereo] [--floor-reference]
                                                    [--out benchmarks/bags/results_errors]

``realistic_report.py`` counts a located package within 5 mm and 2 deg or not. This script
runs ``locate`` as that report does on its carton and mixed pallet scenes and splits each
located carton's error (against the true carton of its template nearest it, as the report
matches them) into what makes it up: the rotation into the tilt (the angle between the
reported and the true top's normal) and the yaw (about the base's z, modulo the box's half
turn); the origin's offset (the bottom's centre, ``H`` under the top along the reported
normal) into along and across the true carton's length and vertical; and the top centre's
horizontal offset, which the tilt's lever arm does not move (a tilt off by a degree moves
a 0.15 m carton's origin 2.6 mm sideways and leaves its top's centre in place). Per range
of the camera's distance: how many were located, how many are not within, and of those how
many fail by each part; and each part's median and 90th percentile over all located. What
fails by the tilt is the camera's noise on the top face (``top_face_bound.py``); what fails
by the top centre or the yaw is the outline's.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

KINDS = ("cartons", "mixed")
#: a part counts as failing a not-within carton past these (degrees, millimetres)
LIMITS = {
    "rotation": 2.0,
    "position": 5.0,
    "tilt": 1.5,
    "yaw": 1.5,
    "along": 4.0,
    "across": 4.0,
    "vertical": 4.0,
    "top_centre": 4.0,
}


def carton_errors(seed: int, kind: str, sensor: str, floor_reference: bool) -> list[dict]:
    """The located cartons of scene ``seed`` matched within ``bm_bags.MATCH_M`` of a true
    carton of their template, each with its distance to the camera and its error's parts."""
    import bm_bags

    from bagreg.app.config import LocateConfig
    from bagreg.app.locate import locate
    from bagreg.app.templates import parse_size
    from bagreg.data.bags import SACK_SYMMETRIES
    from bagreg.data.scenes import SceneConfig, render_scene
    from bagreg.eval.metrics import object_symmetric_err_r
    from bagreg.io import depth_to_points

    scene = render_scene(seed, SceneConfig(kind=kind, world="pallet"), sensor=sensor)
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    floor_z = bm_bags.calibrated_floor_z(scene, seed) if floor_reference else None
    templates = list(dict.fromkeys(b.template for b in scene.bags))
    cfg = LocateConfig(method="icp", split=True, floor_z=floor_z)
    res = locate(pts, ",".join(templates), scene.T_base_camera, cfg)
    out = []
    for b in res.bags:
        if not b.template.startswith("box:"):
            continue
        truths = [
            (t, scene.T_base_world @ t.T_world_bag)
            for t in scene.bags
            if bm_bags._template_name(t.template) == b.template
        ]
        if not truths:
            continue
        E = b.T_frame_bag
        truth, T = min(truths, key=lambda t: np.linalg.norm(t[1][:3, 3] - E[:3, 3]))
        d = (E[:3, 3] - T[:3, 3]) * 1000.0
        if np.linalg.norm(d) > bm_bags.MATCH_M * 1000.0:
            continue
        height = parse_size(truth.template.split(":", 1)[1], "carton")[2]
        length = T[:2, 0] / np.linalg.norm(T[:2, 0])
        yaw = np.arctan2(E[1, 0], E[0, 0]) - np.arctan2(T[1, 0], T[0, 0])
        top = (E[:3, 3] + height * E[:3, 2] - T[:3, 3] - height * T[:3, 2]) * 1000.0
        out.append(
            {
                "seed": seed,
                "id": truth.id,
                "distance": float(np.linalg.norm(T[:3, 3] - scene.T_base_camera[:3, 3])),
                "rotation": float(object_symmetric_err_r(E[:3, :3], T[:3, :3], SACK_SYMMETRIES)),
                "position": float(np.linalg.norm(d)),
                "tilt": float(np.degrees(np.arccos(np.clip(E[:3, 2] @ T[:3, 2], -1.0, 1.0)))),
                "yaw": float(np.degrees((yaw + np.pi / 2) % np.pi - np.pi / 2)),
                "along": float(d[:2] @ length),
                "across": float(d[:2] @ [-length[1], length[0]]),
                "vertical": float(d[2]),
                "top_centre": float(np.linalg.norm(top[:2])),
            }
        )
    return out


def _kind(kind: str, scenes: int, first: int, sensor: str, floor_reference: bool) -> list:
    import torch

    torch.set_num_threads(1)
    rows = []
    for seed in range(first, first + scenes):
        rows += carton_errors(seed, kind, sensor, floor_reference)
    return rows


def summarise(rows: list[dict]) -> dict:
    """Per distance range (``bm_bags.DISTANCE_BINS``): located, not within, the not-within
    ones failing by each part (``LIMITS``), and each part's median and p90 (absolute)."""
    import bm_bags

    out = {}
    for name in dict.fromkeys(bm_bags._distance_bin(r["distance"]) for r in rows):
        rs = [r for r in rows if bm_bags._distance_bin(r["distance"]) == name]
        bad = [r for r in rs if not (r["position"] < 5.0 and r["rotation"] < 2.0)]
        out[name] = {
            "located": len(rs),
            "not_within": len(bad),
            "failing_by": {k: sum(abs(r[k]) > v for r in bad) for k, v in LIMITS.items()},
            "median": {k: float(np.median([abs(r[k]) for r in rs])) for k in LIMITS},
            "p90": {k: float(np.percentile([abs(r[k]) for r in rs], 90)) for k in LIMITS},
        }
    return dict(sorted(out.items(), key=lambda kv: float(kv[0].split("-")[0])))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--first-seed", type=int, default=52000)
    ap.add_argument("--scenes", type=int, default=60, help="scenes of each kind")
    ap.add_argument("--sensor", default="stereo")
    ap.add_argument("--floor-reference", action="store_true", help="locate given floor_z")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results_errors")
    args = ap.parse_args()
    from bagreg.provenance import git_revision

    with ProcessPoolExecutor(args.jobs) as pool:
        futs = [
            pool.submit(_kind, k, args.scenes, args.first_seed, args.sensor, args.floor_reference)
            for k in KINDS
        ]
        rows = [r for f in futs for r in f.result()]
    summary = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "git": git_revision(),
        "sensor": args.sensor,
        "first_seed": args.first_seed,
        "scenes_per_kind": args.scenes,
        "floor_reference": args.floor_reference,
        "limits": LIMITS,
        "by_distance": summarise(rows),
        "cartons": rows,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    tag = f"{args.sensor}_{args.first_seed}{'_floor' if args.floor_reference else ''}"
    (args.out / f"pose_errors_{tag}.json").write_text(json.dumps(summary, indent=1) + "\n")
    parts = list(LIMITS)
    lines = [
        f"# Carton pose errors by part: {args.sensor} sensor, seeds from {args.first_seed}"
        + (", floor reference" if args.floor_reference else ""),
        "",
        f"{summary['date']}, git {summary['git']}. The located cartons of {args.scenes} carton "
        f"and {args.scenes} mixed pallet scenes (`benchmarks/bags/pose_errors.py`). Failing "
        "by a part: of the cartons not within 5 mm and 2 deg, those with that part past "
        + ", ".join(f"{k} {v:g}" for k, v in LIMITS.items())
        + " (deg, mm; a carton may fail by several).",
        "",
        "| distance (m) | located | not within | " + " | ".join(parts) + " |",
        "|---|---|---|" + "---|" * len(parts),
    ]
    for name, v in summary["by_distance"].items():
        cells = " | ".join(str(v["failing_by"][k]) for k in parts)
        lines.append(f"| {name} | {v['located']} | {v['not_within']} | {cells} |")
    lines += [
        "",
        "Each part's median / 90th percentile over the located cartons:",
        "",
        "| distance (m) | " + " | ".join(parts) + " |",
        "|---|" + "---|" * len(parts),
    ]
    for name, v in summary["by_distance"].items():
        cells = " | ".join(f"{v['median'][k]:.2f} / {v['p90'][k]:.2f}" for k in parts)
        lines.append(f"| {name} | {cells} |")
    (args.out / f"pose_errors_{tag}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
