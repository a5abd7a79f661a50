"""The realistic-sensor accuracy report of issue #15: sack, carton and mixed pallet scenes.

    .venv/bin/python benchmarks/bags/realistic_report.py [--scenes 60,60,60] [--first-seed 0]
                                                         [--sensor stereo] [--jobs 2]
                                                         [--floor-reference]
                                                         [--out benchmarks/bags/results_realistic]

Runs ``bm_bags.run`` (ICP, the default ``locate``) on the pallet world for each kind, with the
given sensor, and writes one ``<kind>_<seeds>.json`` per kind plus ``report_<seeds>.md``: the
three rows and their union (every visible package counted once), and the recall and "within"
by the camera's distance to the package (``bm_bags.DISTANCE_BINS``). Seeds 0 and up are the
development scenes (the thresholds of issue #15's carton and support-plane work were looked at
on seeds 0-19 of each kind); ``--first-seed 1000`` gives held-out ones. ``--floor-reference``:
``locate`` knows the floor's height in the base frame, as a calibrated cell does
(``LocateConfig.floor_z``, off by ``bm_bags.FLOOR_CALIBRATION_STD``), and removes each frame's
depth offset on it; its files are tagged ``_floor``.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from datetime import UTC, datetime
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

KINDS = ("sacks", "cartons", "mixed")


def _one(kind: str, scenes: int, first: int, sensor: str, floor_reference: bool) -> dict:
    import torch

    torch.set_num_threads(1)
    import bm_bags

    row = bm_bags.run("icp", scenes, True, first, kind, sensor, "pallet", floor_reference)
    row.pop("per_bag", None)
    return row


def _union(rows: list[dict]) -> dict:
    """Totals over the kinds: visible packages, located, matched, within 5 mm and 2 deg."""
    vis = sum(r["visible_bags"] for r in rows)
    found = sum(round(r["recall_visible"] * r["visible_bags"]) for r in rows)
    within = sum(round(r["visible_within_5mm_2deg"] * r["visible_bags"]) for r in rows)
    located = sum(r["located"] for r in rows)
    matched = sum(round(r["precision"] * r["located"]) for r in rows)
    return {
        "visible": vis,
        "recall": found / max(vis, 1),
        "precision": matched / max(located, 1),
        "wrong": sum(r["confidently_wrong"] for r in rows),
        "within": within / max(vis, 1),
    }


def _distance_table(rows: list[dict]) -> list[str]:
    """Markdown lines: recall and within 5 mm and 2 deg of the visible packages (all kinds)
    by the camera's distance to them (``bm_bags.DISTANCE_BINS``)."""
    bins: dict[str, list[int]] = {}
    for r in rows:
        for b, counts in r.get("by_distance", {}).items():
            bins[b] = [a + c for a, c in zip(bins.get(b, [0, 0, 0]), counts, strict=True)]
    if not bins:
        return []
    out = [
        "",
        "By the camera's distance to the package (all kinds):",
        "",
        "| distance (m) | visible | recall | within 5 mm & 2 deg (of visible) |",
        "|---|---|---|---|",
    ]
    for b, (v, f, w) in bins.items():
        rec, wit = ("-", "-") if not v else (f"{f / v:.3f}", f"{w / v:.3f}")
        out.append(f"| {b} | {v} | {rec} | {wit} |")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="60,60,60", help="scenes of sacks, cartons, mixed")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--sensor", default="stereo")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--floor-reference",
        action="store_true",
        help="give locate the floor's calibrated height (floor_z): the depth offset removed",
    )
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results_realistic")
    args = ap.parse_args()
    from bagreg.provenance import git_revision

    try:
        counts = [int(v) for v in args.scenes.split(",")]
    except ValueError:
        counts = []
    if len(counts) != len(KINDS) or min(counts) < 0 or sum(counts) == 0:
        ap.error(f"--scenes {args.scenes!r}: give three scene counts >= 0, e.g. 60,60,60")
    stamp = {"date": datetime.now(UTC).isoformat(timespec="seconds"), "git": git_revision()}
    with ProcessPoolExecutor(args.jobs) as pool:
        # a kind given 0 scenes is left out of the report
        futs = [
            pool.submit(_one, k, n, args.first_seed, args.sensor, args.floor_reference)
            for k, n in zip(KINDS, counts, strict=True)
            if n > 0
        ]
        rows = [f.result() for f in futs]
    args.out.mkdir(parents=True, exist_ok=True)
    tag = f"{args.sensor}_{args.first_seed}" + ("_floor" if args.floor_reference else "")
    for r in rows:
        (args.out / f"{r['kind']}_{tag}.json").write_text(json.dumps({**r, **stamp}, indent=2))
    u = _union(rows)
    lines = [
        f"# Realistic scenes: {args.sensor} sensor, pallet world, seeds from {args.first_seed}"
        + (", floor reference" if args.floor_reference else ""),
        "",
        f"{stamp['date']}, git {stamp['git']}, {args.jobs} processes at once (times inflated by "
        "the sharing). ICP, default `locate`; each scene's templates in one call."
        + (
            " `locate` given the floor's height in the base frame (`floor_z`, off by a 1 mm "
            "std calibration error): each frame's depth offset removed on it."
            if args.floor_reference
            else ""
        ),
        "",
        "| scenes | visible | recall | precision | confidently wrong | pos. median / p95 (mm) "
        "| rot. median / p95 (deg) | within 5 mm & 2 deg (of visible) | misses | ms/scene |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:

        def f(key: str, spec: str, r=r) -> str:
            return "-" if r.get(key) is None else format(r[key], spec)

        miss = ", ".join(f"{k} {v}" for k, v in sorted(r["misses"].items(), key=lambda kv: -kv[1]))
        lines.append(
            f"| {r['scenes']} {r['kind']} | {r['visible_bags']} | {r['recall_visible']:.3f} | "
            f"{r['precision']:.3f} | {r['confidently_wrong']} | "
            f"{f('position_mm_median', '.1f')} / {f('position_mm_p95', '.1f')} | "
            f"{f('rotation_deg_median', '.2f')} / {f('rotation_deg_p95', '.2f')} | "
            f"{r['visible_within_5mm_2deg']:.3f} | {miss or 'none'} | "
            f"{r['time_ms_median']['total']:.0f} |"
        )
    lines.append(
        f"| all {sum(counts)} | {u['visible']} | {u['recall']:.3f} | {u['precision']:.3f} | "
        f"{u['wrong']} | | | {u['within']:.3f} | | |"
    )
    lines += _distance_table(rows)
    text = "\n".join(lines) + "\n"
    (args.out / f"report_{tag}.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
