"""Tunes the FPFH voxel size of FGR and RANSAC once, on the validation split (never on test).

    .venv/bin/python benchmarks/experiments/tune_fpfh.py [--pairs 50] [--out benchmarks/results]

For each voxel factor (voxel = factor x the template's RMS radius) and each of the `clean`
and `noise` protocols, both methods register the first ``--pairs`` validation pairs of the
paper split (seed 4321, the training loop's validation seed) and the mean and median
isotropic rotation errors are recorded. The factor with the lowest mean of the two protocols'
median errors is the one to make the default (chosen per method); the table is written to
``tune_fpfh.md`` / ``tune_fpfh.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

FACTORS = (0.03, 0.05, 0.08, 0.12)
VAL_SEED = 4321


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=50)
    ap.add_argument("--out", type=Path, default=Path(__file__).parents[1] / "results")
    args = ap.parse_args()

    from bagreg.data import get_protocol, split_shapes
    from bagreg.data.protocols import test_pair
    from bagreg.eval.metrics import pair_metrics
    from bagreg.methods import get_method

    shapes, _ = split_shapes("paper", "val")
    rows = []
    for method in ("fgr", "ransac"):
        for factor in FACTORS:
            m = get_method(method, voxel_factor=factor)
            row = {"method": method, "voxel_factor": factor}
            for protocol in ("clean", "noise"):
                proto = get_protocol(protocol)
                errs = []
                for i in range(args.pairs):
                    p = test_pair(shapes, proto, i, VAL_SEED)
                    r = m.register(p.source.astype(np.float64), p.template.astype(np.float64))
                    errs.append(pair_metrics(r.T_template_source, p.T_template_source).err_r)
                row[f"{protocol}_mean"] = float(np.mean(errs))
                row[f"{protocol}_median"] = float(np.median(errs))
            row["score"] = (row["clean_median"] + row["noise_median"]) / 2
            rows.append(row)
            print(json.dumps(row), flush=True)
    best = {
        m: min((r for r in rows if r["method"] == m), key=lambda r: r["score"])["voxel_factor"]
        for m in ("fgr", "ransac")
    }
    lines = [
        f"# FPFH voxel size of FGR and RANSAC, tuned on {args.pairs} validation pairs",
        "",
        "Paper split, validation part, seed 4321 (not the test pairs). Isotropic rotation "
        "error in degrees. Produced by `benchmarks/experiments/tune_fpfh.py`.",
        "",
        "| method | voxel factor | clean mean | clean median | noise mean | noise median |",
        "|---|---:|---:|---:|---:|---:|",
        *(
            f"| {r['method']} | {r['voxel_factor']:g} | {r['clean_mean']:.3f} | "
            f"{r['clean_median']:.3f} | {r['noise_mean']:.3f} | {r['noise_median']:.3f} |"
            for r in rows
        ),
        "",
        "Chosen (lowest mean of the two medians): "
        + ", ".join(f"{m} {f:g}" for m, f in best.items()),
        "",
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "tune_fpfh.md").write_text("\n".join(lines))
    (args.out / "tune_fpfh.json").write_text(json.dumps({"rows": rows, "best": best}, indent=2))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
