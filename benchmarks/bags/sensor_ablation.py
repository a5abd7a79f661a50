"""Which of a sensor's effects costs `locate` its accuracy: the realistic report's measure on
the same pallet scenes, rendered once with the whole sensor and once with each effect off.

    .venv/bin/python benchmarks/bags/sensor_ablation.py [--sensor stereo] [--kind sacks]
                                                        [--scenes 30] [--first-seed 22000]
                                                        [--effects full,nonoise,nobias]
                                                        [--floor-reference] [--out FILE.md]

Each effect is a change to the sensor preset (``bagreg.data.sensor.SENSORS``); ``full`` is the
preset itself. The rows are ``bm_bags.run`` (ICP, the default ``locate``, every template of a
scene in one call), so they read as the realistic report's: recall and "within 5 mm and 2 deg"
of the visible packages. The scenes are the same in every row except for what the effect
changes (the ideal view and the noise's draws come from the seed). ``--floor-reference``:
``locate`` is given the floor's height, the frame's depth offset removed on it
(``bm_bags.run(floor_reference=True)``): what the sensor costs once a cell has calibrated its
floor. A diagnosis, not a held-out measurement: the seeds are the caller's.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

#: each effect off: the sensor's fields it changes
EFFECTS = {
    "full": {},
    "nonoise": {"noise_at_1m": 0.0},  # no random depth noise (the bias stays)
    "nobias": {"bias_std": 0.0},  # no per-frame depth bias
    "nofattening": {"fattening_px": 0},  # no edge fattening
    "noedges": {"edge_invalid_px": 0, "flying_fraction": 0.0},  # no invalid or flying edges
    "nocorrelation": {"noise_correlation_px": 0.0},  # white noise of the same sigma
    "noshadow": {"baseline": 0.0},  # no projector / second-view shadow
}


def ablate(
    sensor: str,
    kind: str,
    scenes: int,
    first: int,
    effects: list[str],
    floor_reference: bool = False,
) -> list[tuple[str, dict]]:
    """``(effect, bm_bags row)`` for each effect, in order."""
    import torch

    torch.set_num_threads(1)
    import bm_bags

    from bagreg.data.sensor import SENSORS

    base = SENSORS[sensor]
    rows = []
    for e in effects:
        model = replace(base, **EFFECTS[e])
        row = bm_bags.run("icp", scenes, True, first, kind, model, "pallet", floor_reference)
        rows.append((e, row))
    return rows


def table(rows: list[tuple[str, dict]]) -> list[str]:
    lines = [
        "| effect off | visible | recall | wrong | pos. median / p95 (mm) | |vertical| median"
        " (mm) | rot. median / p95 (deg) | within 5 mm & 2 deg (of visible) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for e, r in rows:
        lines.append(
            f"| {e} | {r['visible_bags']} | {r['recall_visible']:.3f} | "
            f"{r['confidently_wrong']} | {r['position_mm_median']:.1f} / "
            f"{r['position_mm_p95']:.1f} | {r['vertical_abs_mm_median']:.1f} | "
            f"{r['rotation_deg_median']:.2f} / {r['rotation_deg_p95']:.2f} | "
            f"{r['visible_within_5mm_2deg']:.3f} |"
        )
    return lines


def distance_table(rows: list[tuple[str, dict]]) -> list[str]:
    """The fraction of the visible packages within 5 mm and 2 deg, by the camera's distance
    to them (``bm_bags``' bins, metres; visible packages in brackets): which effect costs
    the far packages their accuracy."""
    bins = list(rows[0][1]["by_distance"])
    lines = [
        "| effect off | " + " | ".join(f"{b} m" for b in bins) + " |",
        "|---|" + "---|" * len(bins),
    ]
    for e, r in rows:
        cells = [
            f"{w / v:.3f} ({v})" if v else "- (0)"
            for v, _, w in (r["by_distance"][b] for b in bins)
        ]
        lines.append(f"| {e} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sensor", default="stereo")
    p.add_argument("--kind", default="sacks", choices=("sacks", "cartons", "mixed"))
    p.add_argument("--scenes", type=int, default=30)
    p.add_argument("--first-seed", type=int, default=22000)
    p.add_argument("--effects", default="full,nonoise,nobias")
    p.add_argument("--floor-reference", action="store_true", help="locate given floor_z")
    p.add_argument("--out", type=Path, default=None, help="also write the table here")
    args = p.parse_args(argv)
    effects = [e.strip() for e in args.effects.split(",") if e.strip()]
    unknown = [e for e in effects if e not in EFFECTS]
    if unknown or args.scenes < 1:
        print(
            f"sensor_ablation: unknown effect(s) {unknown}: choose from {', '.join(EFFECTS)}"
            if unknown
            else "sensor_ablation: --scenes must be at least 1",
            file=sys.stderr,
        )
        return 2
    rows = ablate(
        args.sensor, args.kind, args.scenes, args.first_seed, effects, args.floor_reference
    )
    from bagreg.provenance import git_revision

    head = [
        f"# Sensor ablation: {args.kind}, {args.sensor} sensor, pallet world, seeds "
        f"{args.first_seed}-{args.first_seed + args.scenes - 1}"
        + (", floor reference" if args.floor_reference else ""),
        "",
        f"{datetime.now(UTC).isoformat(timespec='seconds')}, git {git_revision()}; "
        "`benchmarks/bags/sensor_ablation.py` (ICP, the default `locate`).",
        "",
    ]
    by_distance = ["", "Within 5 mm and 2 deg of the visible, by the camera's distance:", ""]
    text = "\n".join(head + table(rows) + by_distance + distance_table(rows)) + "\n"
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
