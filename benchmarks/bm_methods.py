"""Per-pair time and accuracy of every classical method on 100 `clean` and 100 `noise` pairs.

    .venv/bin/python benchmarks/bm_methods.py [--pairs 100] [--out benchmarks/results]

Runs ``bagreg bench`` (the same runner, pairs and metrics as the campaign) for ICP
point-to-point, ICP point-to-plane, FGR, RANSAC and Go-ICP (when installed) on the first
``--pairs`` test pairs of the paper split, seed 1234, and writes
``bm_methods/<protocol>/`` (per-pair CSVs, summary, provenance) and ``bm_methods.md`` /
``bm_methods.json``: the paper's rotation and translation errors, the recall at
(1 deg, 0.01) and the distribution of time per pair (median, 95th percentile, max). Each
method runs with its defaults (the parameters the registry documents), one pair at a time.
Resumable: pairs already in a CSV are not run again.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
from pathlib import Path

import numpy as np

from bagreg.eval.bench import run_benchmark
from bagreg.methods import METHODS, LearnedMethod

PROTOCOLS = ("clean", "noise")


def classical_methods() -> list[str]:
    """Every non-learned method that is usable on this installation."""
    return [
        n for n, c in METHODS.items() if not issubclass(c, LearnedMethod) and c.availability()[0]
    ]


def pair_times(csv_path: Path) -> np.ndarray:
    with open(csv_path) as f:
        return np.array([float(r["time_ms"]) for r in csv.DictReader(f)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=100)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    ap.add_argument("--methods", default=",".join(classical_methods()))
    ap.add_argument("--note", default="", help="a line on the conditions of the run")
    args = ap.parse_args()
    methods = [m for m in args.methods.split(",") if m]
    rows, report = [], {"pairs": args.pairs, "threads": os.cpu_count(), "results": {}}
    for protocol in PROTOCOLS:
        out = args.out / "bm_methods" / protocol
        summaries = run_benchmark(protocol, methods, out, limit=args.pairs)
        for m, s in summaries.items():
            t = pair_times(out / f"pairs_{m}.csv")
            entry = {
                "err_r_deg": s.err_r,
                "mae_r_deg": s.mae_r,
                "err_t": s.err_t,
                "recall_r1_t001": s.recall_r1_t001,
                "time_ms_median": float(np.median(t)),
                "time_ms_p95": float(np.percentile(t, 95)),
                "time_ms_max": float(t.max()),
            }
            report["results"][f"{protocol}/{m}"] = entry
            rows.append(
                f"| {protocol} | {m} | {s.err_r:.3f} | {s.mae_r:.3f} | {s.err_t:.4f} | "
                f"{100 * s.recall_r1_t001:.0f}% | {entry['time_ms_median']:.0f} | "
                f"{entry['time_ms_p95']:.0f} | {entry['time_ms_max']:.0f} |"
            )
    prov = json.loads((args.out / "bm_methods" / "clean" / "provenance.json").read_text())
    md = [
        f"# Classical methods: {args.pairs} `clean` and {args.pairs} `noise` pairs",
        "",
        "ModelNet40 paper split, test part, seed 1234 (PROTOCOL.md); every method with its "
        f"registry defaults, one pair at a time; git {prov['env']['git']}, {prov['date']}, "
        f"{prov['env']['processor'] or prov['env']['machine']}, {os.cpu_count()} CPU threads. "
        "Produced by `benchmarks/bm_methods.py`; per-pair CSVs in `bm_methods/<protocol>/`.",
        *(["", args.note] if args.note else []),
        "",
        "| protocol | method | Error(R) deg | MAE(R) deg | Error(t) | recall (1 deg, 0.01) "
        "| time median ms | p95 ms | max ms |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
        *rows,
        "",
    ]
    (args.out / "bm_methods.md").write_text("\n".join(md))
    (args.out / "bm_methods.json").write_text(json.dumps(report, indent=2) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
