"""What the carton search did near the packages of one realistic scene.

    .venv/bin/python scripts/trace_search.py KIND SENSOR SEED [--ids 1,2] [--radius 0.06]
                                             [--floor-reference]

Renders pallet scene ``SEED`` as ``benchmarks/bags/realistic_report.py`` does (``KIND``:
sacks, cartons or mixed; ``SENSOR``: structured_light or stereo), runs ``locate`` with every
template of the scene in one call and ``instances_search.TRACE`` on, and prints, for the
support plane the cartons were taken on: each true package (its template, support-frame
position and yaw, how much of it is in view), then each search event whose start or candidate
lies within ``--radius`` of it (``--ids``: those packages only): the starts the search
rejected, by their outline fit, their own score or their outline's sides, those it placed and
its decisions; last, what ``locate`` reported and how far each is from the nearest truth. The
tool the sessions' "traced" notes in docs/cartons.md were made with.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks" / "bags"))


def _fmt(c) -> str:
    return f"t{c.template} ({c.x:+.3f}, {c.y:+.3f}) yaw {np.degrees(c.yaw):6.1f} s {c.score:.3f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("kind", choices=("sacks", "cartons", "mixed"))
    ap.add_argument("sensor", choices=("structured_light", "stereo"))
    ap.add_argument("seed", type=int)
    ap.add_argument("--ids", default="", help="comma-separated package ids (default: all)")
    ap.add_argument("--radius", type=float, default=0.06, help="metres around a package")
    ap.add_argument("--floor-reference", action="store_true", help="locate given floor_z")
    args = ap.parse_args()

    import bm_bags
    import torch

    from bagreg.app import instances_search
    from bagreg.app.config import LocateConfig
    from bagreg.app.locate import locate
    from bagreg.data.scenes import SceneConfig, render_scene
    from bagreg.io import depth_to_points

    torch.set_num_threads(1)
    scene = render_scene(args.seed, SceneConfig(kind=args.kind, world="pallet"), sensor=args.sensor)
    pts = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    floor_z = bm_bags.calibrated_floor_z(scene, args.seed) if args.floor_reference else None
    templates = list(dict.fromkeys(b.template for b in scene.bags))
    instances_search.TRACE = []
    try:
        res = locate(
            pts,
            ",".join(templates),
            scene.T_base_camera,
            LocateConfig(method="icp", split=True, floor_z=floor_z),
        )
        events = instances_search.TRACE
    finally:
        instances_search.TRACE = None
    print(f"{args.kind} {args.sensor} {args.seed}: templates {', '.join(templates)}")
    chosen = [e[1] for e in events if e[0] == "chosen"]
    if not chosen:
        print("no carton search ran (no box template, or no support plane)")
    else:
        T_cs = chosen[-1]
        # the chosen support's search: the events after its "support" event, to the next
        starts = [i for i, e in enumerate(events) if e[0] == "support"]
        first = next(i for i in starts if np.allclose(events[i][1], T_cs))
        later = [i for i in starts if i > first] + [len(events)]
        mine = events[first + 1 : later[0]]
        fps = mine[0][1]
        print(
            "footprints: "
            + ", ".join(f"t{t} {f.length}x{f.width}x{f.height}" for t, f in enumerate(fps))
        )
        T_sb = np.linalg.inv(T_cs) @ np.linalg.inv(scene.T_base_camera)
        ids = [int(i) for i in args.ids.split(",") if i] or [b.id for b in scene.bags]
        for b in scene.bags:
            if b.id not in ids:
                continue
            T = T_sb @ scene.T_base_world @ b.T_world_bag
            xy = T[:2, 3]
            yaw = np.degrees(np.arctan2(T[1, 0], T[0, 0]))
            print(
                f"== {b.id} {b.template} ({xy[0]:+.3f}, {xy[1]:+.3f}) yaw {yaw:.1f} "
                f"in view {bm_bags._visible(b):.2f}"
            )
            for e in mine:
                if e[0] in ("outline", "score", "sides", "placed"):
                    start, c = e[1], e[2]
                    if min(np.hypot(*(xy - [p.x, p.y])) for p in (start, c)) > args.radius:
                        continue
                    extra = (
                        ""
                        if len(e) < 4
                        else f" covers {[None if k is None else round(k[0], 2) for k in e[3]]}"
                    )
                    print(f"   {e[0]:8s} start {_fmt(start)} -> {_fmt(c)}{extra}")
                elif e[0] == "swap":  # a row of two sizes tiled the other way round
                    a, b, best, kept = e[1:]
                    if min(np.hypot(*(xy - [c.x, c.y])) for c in (a, b)) > args.radius:
                        continue
                    then = "no tiling placed" if best is None else " + ".join(map(_fmt, best))
                    print(
                        f"   swap     {_fmt(a)} + {_fmt(b)} -> {then}"
                        f" ({'kept' if kept else 'not kept'})"
                    )
                elif e[0] in ("found", "ambiguous"):
                    c = e[1]
                    if np.hypot(*(xy - [c.x, c.y])) <= args.radius:
                        print(f"   {e[0]:8s} {_fmt(c)}")
    truths = [(b, scene.T_base_world @ b.T_world_bag) for b in scene.bags]
    print("reported:")
    for r in res.bags:
        b, T = min(truths, key=lambda t: np.linalg.norm(t[1][:3, 3] - r.T_frame_bag[:3, 3]))
        d = np.linalg.norm(T[:3, 3] - r.T_frame_bag[:3, 3]) * 1000
        print(
            f"   {r.template} confidence {r.confidence:.2f}: nearest {b.id} ({b.template}) "
            f"{d:.1f} mm"
        )
    for r in res.rejected:
        print(f"   rejected ({r.check}): {r.reason}")


if __name__ == "__main__":
    main()
