"""Runs one experiment of benchmarks/experiments/ (one table of RESULTS.md).

    .venv/bin/python benchmarks/experiments/run.py benchmarks/experiments/table5_clean.yaml
        [--limit N]   (fewer pairs, for a quick look; the committed results use the file's)

An experiment file names its kind (``bench``: methods on the same test pairs through the
benchmark runner; ``iterations``: one DCDNet-Att weights file after 1..N iterations), the
protocol, split, pairs, methods (with per-method pair limits for slow ones), the weights of
each learned method and the output folder. Reruns resume (pairs already done are kept);
delete the output folder to start over. Then `benchmarks/make_results.py` rebuilds
benchmarks/RESULTS.md and the README's headline table from every output folder.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[2]
KINDS = ("bench", "iterations")


def load_experiment(path: Path) -> dict[str, Any]:
    exp = yaml.safe_load(Path(path).read_text())
    if not isinstance(exp, dict) or exp.get("kind") not in KINDS:
        raise SystemExit(f"{path}: not an experiment file (kind must be one of {KINDS})")
    return exp


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("experiment", type=Path)
    ap.add_argument("--limit", type=int, default=None)
    args = ap.parse_args()
    exp = load_experiment(args.experiment)
    os.chdir(ROOT)  # paths in experiment files (and so in provenance) are repository-relative
    out = Path(exp["out"])
    limit = args.limit or exp["limit"]
    weights = {k: str(v) for k, v in (exp.get("weights") or {}).items()}
    if exp["kind"] == "iterations":
        sys.path.insert(0, str(Path(__file__).parent))
        from iterations import run_iterations

        print(
            run_iterations(
                Path(weights["dcdnet"]),
                exp["protocol"],
                exp["split"],
                exp["iterations"],
                limit,
                out,
            )
        )
        return
    from bagreg.eval.bench import method_name, parse_method, run_benchmark

    options: dict[str, dict[str, Any]] = {}
    exp_options = exp.get("options") or {}
    for spec in exp["methods"]:
        name, _ = parse_method(spec)  # an instance: "dcdnet" or "dcdnet@att_none"
        opts = {**exp_options.get(method_name(name), {}), **exp_options.get(name, {})}
        if name in weights:
            opts["weights"] = weights[name]
        options[name] = opts
    run_benchmark(
        exp["protocol"],
        exp["methods"],
        out,
        split=exp["split"],
        limit=limit,
        options=options,
        limits=exp.get("limits"),
    )
    print((out / "summary.md").read_text())


if __name__ == "__main__":
    main()
