"""Bag-positioning accuracy on synthetic scenes with ground truth.

    .venv/bin/python benchmarks/bags/bm_bags.py [--scenes 200] [--methods icp,ransac,fgr]
                                                [--first-seed 0] [--out benchmarks/bags/results]
                                                [--kind sacks|cartons|mixed]
                                                [--sensor structured_light|stereo]
                                                [--world plane|pallet]

For each scene of ``bagreg synth`` (seeds F..F+N-1 for ``--first-seed F``, default SceneConfig:
1-6 deformed sacks of one product, sometimes a second layer, a tilted camera 1.6-2.2 m up) and
each registration method (then the sack fit), ``locate`` runs with the scene's hand-eye
calibration, and every located bag is matched to the nearest true bag (within 5 cm).
Reported per method:
- position error (mm) and symmetry-aware rotation error (degrees) of matched bags, median,
  95th percentile, and the fraction under 5 mm and 2 degrees; and the fraction of *visible*
  bags located under 5 mm and 2 degrees (a bag not located counts against it);
- detection recall over *visible* bags (at least half of the bag in view) and precision
  over located bags; instances rejected; the visible bags missed, by the check that rejected
  the fit nearest them (``missed_<method>.csv`` lists them);
- confidently wrong poses: located (so above the confidence threshold) but more than 20 mm
  or 10 degrees off, the number that must be zero;
- time per scene by stage.
Besides ``bm_bags.json`` / ``.md``, ``bags_<method>.csv`` lists every located bag against its
nearest true bag (layer, visible fraction, errors, confidence, coverage, free space), for
comparing runs bag by bag. Seeds 0-199 are the development scenes (the checks' thresholds
were chosen on them); ``--first-seed 1000`` gives held-out ones, for every kind.

``--kind``, ``--sensor`` and ``--world`` choose the scenes (docs/scenes.md); the report says
which. ``locate`` runs once per scene with every template the scene holds, comma-separated
(the truths' ``template``: a sack name, or ``box:LxWxH`` for each carton size), as a cell with
a mixed pallet calls it; each located package is matched to the true packages of the template
it was reported with (one reported with a template the scene does not hold is confidently
wrong). Where ``locate`` refuses a scene, the report counts the refusals (``locate_errors``)
and its packages as missed ("locate error").
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

#: the scenes a report was made on, and what reports before issue #15 (without these keys) used
SCENE_DEFAULTS = {"kind": "sacks", "sensor": "structured_light", "world": "plane"}
VISIBLE = 0.5  # a bag counts as visible when at least this fraction of it is in view
#: the camera-to-package distances (metres) the visible packages are counted by
DISTANCE_BINS = (1.4, 2.0, 2.6)
#: with ``floor_reference``: the std of the error of the floor height a cell measured at
#: calibration (drawn once per scene, as if each were a cell of its own)
FLOOR_CALIBRATION_STD = 0.001
MATCH_M = 0.05
CSV_HEADER = (
    "seed,truth_id,layer,visible,matched,position_mm,rotation_deg,vertical_mm,confidence,coverage,"
    "free_space"
)
# every visible bag not located, and the check that rejected a fit within 5 cm of it
# ("no fit near it": its fit slid further and was rejected, or it was never an instance
# of its own)
MISSED_HEADER = "seed,truth_id,layer,visible,check"


def _template_name(template: str) -> str:
    """The name ``locate`` reports a scene's template under (``box:`` sizes normalised)."""
    from bagreg.app.templates import parse_templates

    return parse_templates(template)[0].name


def _stage_sum(timing: dict[str, float], stage: str) -> float:
    """A stage's time summed over the templates of a call (keys ``stage`` or
    ``template:stage``); NaN when no template's path reports it (the cartons' path)."""
    vals = [v for k, v in timing.items() if k == stage or k.endswith(":" + stage)]
    return sum(vals) if vals else float("nan")


def calibrated_floor_z(scene, seed: int) -> float:
    """The floor's height a cell calibrated for scene ``seed``: the scene's own, off by a draw
    of ``FLOOR_CALIBRATION_STD`` made once per scene (the same in every script)."""
    calibration = np.random.default_rng([20261221, seed])
    return scene.floor_z + calibration.normal(0.0, FLOOR_CALIBRATION_STD)


def _distance_bin(d: float) -> str:
    """The ``DISTANCE_BINS`` range (metres, ``"lo-hi"``) distance ``d`` falls in."""
    edges = (0.0, *DISTANCE_BINS, np.inf)
    k = int(np.searchsorted(DISTANCE_BINS, d, side="right"))
    hi = "" if not np.isfinite(edges[k + 1]) else f"{edges[k + 1]:.1f}"
    return f"{edges[k]:.1f}-{hi}"


def _visible(bag) -> float:
    """The fraction of a true bag that the camera sees."""
    return bag.visible_points / bag.footprint_pixels if bag.footprint_pixels else 0.0


def run(
    method: str,
    scenes: int,
    split: bool = True,
    first_seed: int = 0,
    kind: str = "sacks",
    sensor: str = "structured_light",
    world: str = "",
    floor_reference: bool = False,
) -> dict:
    """The accuracy row of ``method`` on ``scenes`` scenes from ``first_seed``.
    ``floor_reference``: ``locate`` is given the floor's height in the base frame, as a
    calibrated cell knows it (``LocateConfig.floor_z``; the scene's own, off by a draw of
    ``FLOOR_CALIBRATION_STD``), and removes each frame's depth offset on it."""
    from bagreg.app.demo import measure
    from bagreg.app.locate import LocateConfig, locate
    from bagreg.data.scenes import SceneConfig, render_scene
    from bagreg.errors import BagregError
    from bagreg.io import depth_to_points

    cfg = SceneConfig(kind=kind, world=world)
    pos, rot, hor, ver, wrong, times = (
        [],
        [],
        [],
        [],
        0,
        {"preprocess": [], "register": [], "total": []},
    )
    visible = found_visible = visible_within = located = matched = rejected = 0
    misses: dict[str, int] = {}  # visible bags not located, by the check that rejected them
    missed = []  # (seed, truth_id, layer, visible, check)
    # visible packages, found, within 5 mm and 2 deg, by the camera's distance to them
    by_distance = {_distance_bin(d): [0, 0, 0] for d in (0.0, *DISTANCE_BINS)}
    per_bag = []  # every located bag against its nearest true bag (CSV_HEADER)
    errors = []  # (seed, template, message): locate refused the scene's template
    for seed in range(first_seed, first_seed + scenes):
        scene = render_scene(seed, cfg, sensor=sensor)
        cloud = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
        cloud = cloud[np.isfinite(cloud).all(axis=1)]
        # one locate call with every template the scene holds (one for a sacks scene; two
        # carton sizes, or a carton size and a sack, on a pallet: the mixed-pallet call a
        # cell makes), each located package measured against the true packages of the
        # template it was reported with
        templates = list(dict.fromkeys(b.template for b in scene.bags))
        names = [_template_name(t) for t in templates]
        hit, within = set(), set()
        rejected_near: dict[int, list] = {}  # truth id -> the rejected fits of its template
        floor_z = calibrated_floor_z(scene, seed) if floor_reference else None
        t = time.perf_counter()
        try:
            res = locate(
                cloud,
                ",".join(templates),
                scene.T_base_camera,
                LocateConfig(method=method, split=split, floor_z=floor_z),
            )
        except BagregError as e:
            errors.append((seed, ",".join(templates), str(e)))
            res = None
        total_ms = (time.perf_counter() - t) * 1000
        pre_ms = reg_ms = float("nan")
        if res is not None:
            pre_ms = _stage_sum(res.timing_ms, "preprocess_total")
            reg_ms = _stage_sum(res.timing_ms, "register")
            located += len(res.bags)
            rejected += len(res.rejected)
        for template, name in zip(templates, names, strict=True):
            truth_ids = [b.id for b in scene.bags if b.template == template]
            for i in truth_ids:
                rejected_near[i] = None if res is None else res.rejected
            if res is None:
                continue
            mine = [b for b in res.bags if b.template == name]
            own = scene._replace(bags=[scene.bags[i] for i in truth_ids])
            errs = [
                replace(e, truth_id=truth_ids[e.truth_id])
                for e in measure(res._replace(bags=mine), own)
            ]
            for bag, e in zip(mine, errs, strict=True):
                per_bag.append(
                    (
                        seed,
                        e.truth_id,
                        scene.bags[e.truth_id].layer,
                        _visible(scene.bags[e.truth_id]),
                        int(e.position_mm <= MATCH_M * 1000),
                        e.position_mm,
                        e.rotation_deg,
                        e.vertical_mm,
                        bag.confidence,
                        bag.coverage,
                        bag.free_space,
                    )
                )
                if e.position_mm <= MATCH_M * 1000:
                    matched += 1
                    hit.add(e.truth_id)
                    if e.position_mm < 5 and e.rotation_deg < 2:
                        within.add(e.truth_id)
                    pos.append(e.position_mm)
                    rot.append(e.rotation_deg)
                    hor.append(e.horizontal_mm)
                    ver.append(e.vertical_mm)
                if e.position_mm > 20 or e.rotation_deg > 10:
                    wrong += 1
            # a package reported with a template no true package of the scene has
        if res is not None:
            for bag in res.bags:
                if bag.template not in names:
                    wrong += 1
        times["total"].append(total_ms)
        times["preprocess"].append(pre_ms)
        times["register"].append(reg_ms)
        truths = [scene.T_base_world @ b.T_world_bag for b in scene.bags]
        for b in scene.bags:
            if _visible(b) < VISIBLE:
                continue
            visible += 1
            found_visible += b.id in hit
            visible_within += b.id in within
            d = float(np.linalg.norm(truths[b.id][:3, 3] - scene.T_base_camera[:3, 3]))
            counts = by_distance[_distance_bin(d)]
            counts[0] += 1
            counts[1] += b.id in hit
            counts[2] += b.id in within
            if b.id in hit:
                continue
            if rejected_near[b.id] is None:  # locate refused its template
                check = "locate error"
            else:  # a visible bag not located: the check that rejected a fit near it, if any
                at = truths[b.id][:3, 3]
                near = [
                    (float(np.linalg.norm(r.T_frame_bag[:3, 3] - at)), r)
                    for r in rejected_near[b.id]
                    if r.T_frame_bag is not None
                ]
                near = [(d, r) for d, r in near if d <= MATCH_M]
                check = min(near, key=lambda dr: dr[0])[1].check if near else "no fit near it"
            misses[check] = misses.get(check, 0) + 1
            missed.append((seed, b.id, b.layer, _visible(b), check))
    p, r = np.array(pos), np.array(rot)
    return {
        "method": method,
        "split": split,
        "scenes": scenes,
        "first_seed": first_seed,
        "kind": kind,
        "sensor": sensor,
        "world": cfg.resolved_world,
        # (seed, template) pairs locate refused, with the first few messages
        "locate_errors": len(errors),
        "locate_error_examples": [f"seed {s}: {t}: {m}" for s, t, m in errors[:3]],
        "visible_bags": visible,
        "recall_visible": found_visible / max(visible, 1),
        "precision": matched / max(located, 1),
        "located": located,
        "rejected": rejected,
        "confidently_wrong": wrong,
        "position_mm_median": float(np.median(p)) if len(p) else None,
        "position_mm_p95": float(np.percentile(p, 95)) if len(p) else None,
        "rotation_deg_median": float(np.median(r)) if len(r) else None,
        "rotation_deg_p95": float(np.percentile(r, 95)) if len(r) else None,
        "within_5mm_2deg": float(np.mean((p < 5) & (r < 2))) if len(p) else None,
        # of the visible bags, those located and within 5 mm and 2 degrees: the issue's
        # target counted over every visible bag, a bag not located counting as a miss
        "visible_within_5mm_2deg": visible_within / max(visible, 1),
        # "lo-hi" m -> [visible, found, within 5 mm and 2 deg]
        "by_distance": by_distance,
        "misses": misses,
        "horizontal_mm_median": float(np.median(hor)) if hor else None,
        "vertical_mm_median": float(np.median(ver)) if ver else None,
        "vertical_abs_mm_median": float(np.median(np.abs(ver))) if ver else None,
        "rejection_rate": rejected / max(rejected + located, 1),
        "time_ms_median": {k: statistics.median(v) for k, v in times.items()},
        "per_bag": per_bag,
        "missed": missed,
    }


def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=200)
    ap.add_argument("--methods", default="icp,ransac,fgr")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    ap.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="scenes are seeds first-seed .. first-seed + scenes - 1 (the checks' thresholds "
        "were chosen on seeds 0-199; 1000 and up are held out)",
    )
    ap.add_argument("--kind", default="sacks", help="sacks, cartons or mixed scenes")
    ap.add_argument(
        "--sensor",
        default="structured_light",
        help="structured_light (the scenes' sensor before issue #15) or stereo (RealSense-class)",
    )
    ap.add_argument(
        "--world", default="", help="plane or pallet (default: plane for sacks, else pallet)"
    )
    ap.add_argument(
        "--compare-split",
        action="store_true",
        help="also run each method without splitting touching bags",
    )
    ap.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="methods run in this many processes at once (each with one torch thread); "
        "their times then include the sharing of the cores",
    )
    args = ap.parse_args()
    from bagreg.provenance import git_revision

    # when the runs started, and the code they ran
    stamp = {"date": datetime.now(UTC).isoformat(timespec="seconds"), "git": git_revision()}
    runs = [
        (m, split)
        for m in args.methods.split(",")
        for split in ((True, False) if args.compare_split else (True,))
    ]
    if args.jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(args.jobs, initializer=_one_thread) as pool:
            futures = [
                pool.submit(
                    run, m, args.scenes, split, args.first_seed, args.kind, args.sensor, args.world
                )
                for m, split in runs
            ]
            rows = [{**f.result(), **stamp} for f in futures]
        write_report(args.out, args.scenes, args.jobs, rows)
    else:  # each method's row is written as soon as it is done
        for m, split in runs:
            row = run(m, args.scenes, split, args.first_seed, args.kind, args.sensor, args.world)
            write_report(args.out, args.scenes, 1, [{**row, **stamp}])


def _write_csv(path: Path, header: str, rows: list[tuple]) -> None:
    lines = [",".join(f"{v:.4f}" if isinstance(v, float) else str(v) for v in row) for row in rows]
    path.write_text("\n".join([header, *lines]) + "\n")


def write_report(out: Path, scenes: int, jobs: int, rows: list[dict]) -> None:
    """Writes bm_bags.json and bm_bags.md in ``out``: ``rows`` plus the rows of other methods
    that an earlier run on the same scenes left there (each row says when and at which
    revision it ran)."""
    from bagreg.provenance import git_revision

    out.mkdir(parents=True, exist_ok=True)
    for r in rows:  # each matched bag of a row, for comparing runs bag by bag
        name = f"bags_{r['method']}{'' if r['split'] else '_nosplit'}.csv"
        _write_csv(out / name, CSV_HEADER, r.pop("per_bag", []))
        _write_csv(out / name.replace("bags_", "missed_"), MISSED_HEADER, r.pop("missed", []))
        print(json.dumps(r), flush=True)
    first_seed = rows[0].get("first_seed", 0)
    # which scenes: rows of other scenes (another kind, sensor or world) are never merged
    made = {k: rows[0].get(k, d) for k, d in SCENE_DEFAULTS.items()}
    old_file = out / "bm_bags.json"
    if old_file.exists():
        old = json.loads(old_file.read_text())
        same = all(old["meta"].get(k, d) == made[k] for k, d in SCENE_DEFAULTS.items())
        if (
            same
            and old["meta"]["scenes"] == scenes
            and old["meta"].get("first_seed", 0) == first_seed
        ):
            done = {(r["method"], r["split"]) for r in rows}
            rows = [r for r in old["rows"] if (r["method"], r["split"]) not in done] + rows
    from bagreg.app.locate import BAG_WEIGHTS

    meta = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "scenes": scenes,
        "first_seed": first_seed,
        **made,
        "visible_threshold": VISIBLE,
        "match_distance_m": MATCH_M,
        "git": git_revision(),
        "jobs": jobs,
        "dcdnet_weights": str(BAG_WEIGHTS.relative_to(BAG_WEIGHTS.parents[3]))
        if BAG_WEIGHTS.is_file()
        else None,
    }
    (out / "bm_bags.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    lines = [
        f"# Bag positioning on {scenes} synthetic scenes "
        f"(seeds {first_seed}-{first_seed + scenes - 1})",
        "",
        f"Scenes: {made['kind']} on the {made['world']}, {made['sensor']} sensor.",
        "",
        f"Written {meta['date']} (git {meta['git']}); each row's run: "
        + "; ".join(f"{r['method']} {r.get('date', '?')} git {r.get('git', '?')}" for r in rows)
        + f". Last run: {jobs} process(es) at once.",
        "",
        "| method (+ICP) | recall (visible) | precision | confidently wrong | pos. median / "
        "p95 (mm) | horizontal / vertical median (mm) | rot. median / p95 (deg) | within 5 mm "
        "& 2 deg (located / visible) | rejected | ms/scene (preprocess, register) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:

        def f(key: str, spec: str, r=r) -> str:  # "-" where nothing was matched
            return "-" if r.get(key) is None else format(r[key], spec)

        t = r["time_ms_median"]
        lines.append(
            f"| {r['method']}{'' if r['split'] else ' (no split)'} | "
            f"{r['recall_visible']:.3f} | {r['precision']:.3f} | {r['confidently_wrong']} | "
            f"{f('position_mm_median', '.1f')} / {f('position_mm_p95', '.1f')} | "
            f"{f('horizontal_mm_median', '.1f')} / {f('vertical_mm_median', '+.1f')} | "
            f"{f('rotation_deg_median', '.2f')} / {f('rotation_deg_p95', '.2f')} | "
            f"{f('within_5mm_2deg', '.3f')} / {f('visible_within_5mm_2deg', '.3f')} | "
            f"{r['rejection_rate']:.1%} | "
            f"{t['total']:.0f} ({t['preprocess']:.0f}, {t['register']:.0f}) |"
        )
    lines += ["", "Visible bags not located, by the check that rejected the fit nearest them:", ""]
    for r in rows:
        m = r.get("misses")
        if m is not None:
            text = ", ".join(f"{k} {v}" for k, v in sorted(m.items(), key=lambda kv: -kv[1]))
            lines.append(f"- {r['method']}: {text or 'none'}")
    for r in rows:
        if r.get("locate_errors"):
            lines.append(
                f"- {r['method']}: locate refused {r['locate_errors']} (scene, template) pair(s), "
                f"e.g. {r['locate_error_examples'][0]}"
            )
    (out / "bm_bags.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
