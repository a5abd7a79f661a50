"""How accurate an ideal carton estimator could be on the realistic scenes' frames.

    .venv/bin/python benchmarks/bags/top_face_bound.py [--first-seed 29000] [--scenes 60]
                                                       [--sensor stereo]
                                                       [--out benchmarks/bags/results_bound]

A carton's tilt, seen from above, comes from its top face: ``locate`` fits a plane to the
top's points (``boxes._pose``), and its origin, a carton height below the top's centre along
that plane's normal, moves sideways by ``H`` times the tilt's error. Under a stereo camera's
spatially correlated noise (``sensor.SENSORS["stereo"]``: 7 mm at 2.4 m, correlated over
~1.5 pixels) a 0.25 x 0.18 top holds a few dozen independent depths, and its plane's tilt
is off by about a degree, whatever finds the carton.

This script measures that floor. For every visible carton of the carton and mixed scenes, an
*ideal* estimator is given what ``locate`` has to find: the carton's true footprint and yaw
and its true top's centre. It takes the frame's points over the true top, 2 cm in from its
sides (the rounded edges' band, ``boxes.ROUNDED_EDGE``) and within 4 cm of the true top's
plane, fits a plane to them by least squares, and reports the carton as the true top centre's
projection on that plane less ``H`` along its normal, the frame's depth offset first
removed on the scene's true floor (what ``locate --floor-z`` does with a calibrated one).
Its "within 5 mm and 2 degrees" (the issue's accuracy target, over all visible cartons) is
what any estimator that takes the tilt from the top face can hope for: least squares is
efficient for a plane under smooth correlated noise, so the floor is the sensor's, not the
fit's. An estimator that also used the cartons' walls, or a prior on how cartons rest, could
do better; ``locate`` does neither.
The scenes are rendered exactly as ``realistic_report.py`` renders them (no ``locate`` run).
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

#: the ideal estimator's points: this far in from the true top's sides, and this near its plane
INSET, BAND = 0.02, 0.04
#: fewer points than this over the top (a carton mostly cut by the frame's border): no plane
MIN_POINTS = 30


def ideal_errors(seed: int, kind: str, sensor: str) -> list[tuple[float, float, float]]:
    """``(distance to the camera m, position error mm, rotation error deg)`` of the ideal
    estimator for each visible carton of scene ``seed`` (``inf`` errors: too few points)."""
    import bm_bags

    from bagreg.app.depth_bias import corrected_frame
    from bagreg.app.templates import parse_size
    from bagreg.data.scenes import SceneConfig, render_scene
    from bagreg.io import depth_to_points

    scene = render_scene(seed, SceneConfig(kind=kind, world="pallet"), sensor=sensor)
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    T_bc = scene.T_base_camera
    pts = corrected_frame(pts, T_bc, scene.floor_z)[0]  # the frame's depth offset removed
    base = pts @ T_bc[:3, :3].T + T_bc[:3, 3]
    out = []
    for bag in scene.bags:
        if bag.kind != "carton" or bm_bags._visible(bag) < bm_bags.VISIBLE:
            continue
        length, width, height = parse_size(bag.template.split(":", 1)[1], "box")
        T = scene.T_base_world @ bag.T_world_bag  # the origin: the bottom's centre
        distance = float(np.linalg.norm(T[:3, 3] - T_bc[:3, 3]))
        q = (base - T[:3, 3]) @ T[:3, :3]  # the carton's frame: the top at z = height
        on = (
            (np.abs(q[:, 0]) < length / 2 - INSET)
            & (np.abs(q[:, 1]) < width / 2 - INSET)
            & (np.abs(q[:, 2] - height) < BAND)
        )
        if on.sum() < MIN_POINTS:
            out.append((distance, np.inf, np.inf))
            continue
        a = np.c_[q[on, :2], np.ones(on.sum())]
        sx, sy, z0 = np.linalg.lstsq(a, q[on, 2], rcond=None)[0]
        normal = np.array([-sx, -sy, 1.0]) / np.sqrt(1.0 + sx * sx + sy * sy)
        origin = np.array([0.0, 0.0, z0]) - height * normal
        rotation = float(np.degrees(np.arccos(min(normal[2], 1.0))))
        out.append((distance, float(np.linalg.norm(origin)) * 1000.0, rotation))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--first-seed", type=int, default=29000)
    ap.add_argument("--scenes", type=int, default=60, help="scenes of each kind")
    ap.add_argument("--sensor", default="stereo")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results_bound")
    args = ap.parse_args()
    import bm_bags

    from bagreg.provenance import git_revision

    rows = []
    for kind in ("cartons", "mixed"):
        for seed in range(args.first_seed, args.first_seed + args.scenes):
            rows += ideal_errors(seed, kind, args.sensor)
    e = np.array(rows).reshape(-1, 3)
    within = (e[:, 1] < 5) & (e[:, 2] < 2)
    bins = np.array([bm_bags._distance_bin(d) for d in e[:, 0]])
    by_distance = {
        b: {"visible": int((bins == b).sum()), "within": float(within[bins == b].mean())}
        for b in dict.fromkeys(sorted(bins, key=lambda b: float(b.split("-")[0])))
    }
    finite = np.isfinite(e[:, 2])
    summary = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "git": git_revision(),
        "sensor": args.sensor,
        "first_seed": args.first_seed,
        "scenes_per_kind": args.scenes,
        "visible_cartons": len(e),
        "within_5mm_2deg": float(within.mean()),
        "rotation_deg_median": float(np.median(e[finite, 2])),
        "rotation_deg_p90": float(np.percentile(e[finite, 2], 90)),
        "position_mm_median": float(np.median(e[finite, 1])),
        "by_distance": by_distance,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    tag = f"{args.sensor}_{args.first_seed}"
    (args.out / f"top_face_bound_{tag}.json").write_text(json.dumps(summary, indent=2) + "\n")
    lines = [
        f"# The ideal top-face estimator: {args.sensor} sensor, seeds from {args.first_seed}",
        "",
        f"{summary['date']}, git {summary['git']}. Every visible carton of {args.scenes} carton "
        f"and {args.scenes} mixed pallet scenes; its true footprint, yaw and top centre given, "
        "its tilt from a least-squares plane on the frame's points over its true top "
        f"({INSET * 100:.0f} cm in from its sides), the frame's depth offset removed on the "
        "true floor. `benchmarks/bags/top_face_bound.py`.",
        "",
        "| visible cartons | within 5 mm & 2 deg | rotation median / p90 (deg) "
        "| position median (mm) |",
        "|---|---|---|---|",
        f"| {len(e)} | {within.mean():.3f} | {summary['rotation_deg_median']:.2f} / "
        f"{summary['rotation_deg_p90']:.2f} | {summary['position_mm_median']:.1f} |",
        "",
        "| distance (m) | visible | within 5 mm & 2 deg |",
        "|---|---|---|",
    ]
    lines += [f"| {b} | {v['visible']} | {v['within']:.3f} |" for b, v in by_distance.items()]
    (args.out / f"top_face_bound_{tag}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
