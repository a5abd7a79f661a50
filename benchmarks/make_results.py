"""Rebuilds benchmarks/RESULTS.md, its plots, and the README's headline table from the
committed result folders of benchmarks/experiments/*.yaml.

    .venv/bin/python benchmarks/make_results.py [--check]

Nothing here computes a metric: every number is read from a result folder (summary.json,
provenance.json, per-pair CSVs, iterations.json) that `benchmarks/experiments/run.py`
wrote, or from benchmarks/paper_values.yaml (the paper's printed values, labelled as such).
``--check`` writes nothing and exits 1 when RESULTS.md or the README is out of date (the test
suite runs the same comparison).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "benchmarks" / "experiments"
RESULTS = ROOT / "benchmarks" / "RESULTS.md"
README = ROOT / "README.md"
HEAD_START, HEAD_END = "<!-- results:headline -->", "<!-- /results:headline -->"
#: the experiment whose table the README shows
HEADLINE = "table5_clean"

NAMES = {
    "icp": "ICP (Open3D, coarse-to-fine)",
    "icp_plane": "ICP point-to-plane (Open3D)",
    "goicp": "Go-ICP (py-goicp)",
    "fgr": "FGR (Open3D, FPFH)",
    "ransac": "RANSAC (Open3D, FPFH)",
    "pointnetlk": "PointNetLK",
    "fmr": "FMR",
    "dcp": "DCP-v2",
    "deepgmr": "DeepGMR",
    "dcdnet": "DCDNet-Att",
}
COLS = ("mae_r", "rmse_r", "err_r", "mae_t", "rmse_t", "err_t")
#: the paper's names for its rows
PAPER_NAMES = {
    "icp": "ICP",
    "goicp": "Go-ICP",
    "fgr": "FGR",
    "pointnetlk": "PointNetLK",
    "dcp": "DCP",
    "fmr": "FMR",
    "deepgmr": "DeepGMR",
    "dcdnet": "DCDNet-Att",
}
#: the order of the sections: the paper's tables first, then what goes beyond it
ORDER = (
    "table5_clean",
    "table6_noise",
    "table2_unseen",
    "table34_iterations",
    "table1_attention",
    "beyond_crop",
    "beyond_partial",
    "beyond_resampled",
)


def _name(spec: str, labels: dict[str, str] | None = None) -> str:
    """A row's name: the experiment's label of an instance (``dcdnet@noise``), else the
    method's name with the instance label in brackets; `` + ICP`` for refined rows."""
    instance, _, refine = spec.partition("+")
    base, _, label = instance.partition("@")
    name = (labels or {}).get(instance) or (
        NAMES.get(base, base) + (f" ({label})" if label else "")
    )
    return name + (" + ICP" if refine else "")


def _pairs_csv(folder: Path, spec: str) -> Path:
    return folder / f"pairs_{spec.replace('+', '_').replace('@', '-')}.csv"


def _fmt(values: list[float]) -> str:
    return " | ".join(f"{v:.3f}" if i < 3 else f"{v:.4f}" for i, v in enumerate(values))


def experiments() -> list[tuple[str, dict[str, Any]]]:
    """(name, experiment) of every file in benchmarks/experiments/, in ORDER, others after."""
    paths = sorted(EXPERIMENTS.glob("*.yaml"))
    rank = {k: i for i, k in enumerate(ORDER)}
    paths.sort(key=lambda p: (rank.get(p.stem, len(ORDER)), p.stem))
    return [(p.stem, yaml.safe_load(p.read_text())) for p in paths]


def _wall_time(weights_file: str, step: Any) -> str:
    """Training wall time up to the weights' step, from the run's val_log.csv beside them."""
    log = ROOT / Path(weights_file).parent / "val_log.csv"
    if not log.exists():
        return ""
    with open(log) as f:
        rows = [r for r in csv.DictReader(f) if r["step"] == str(step)]
    return f", {float(rows[-1]['elapsed_s']) / 60:.0f} min of training" if rows else ""


def _budget(w: dict[str, Any] | None) -> str:
    if not w:
        return ""
    cfg = w.get("training_config") or {}
    env = w.get("training_env") or {}
    epochs = w.get("trained_epochs")
    shipped = w.get("shipped") or {}
    origin = f", a copy of `{shipped['from']}` ({shipped['note']})" if shipped else ""
    return (
        f"`{w['file']}` (sha256 {w['sha256'][:12]}{origin}): `{cfg.get('name', '?')}`, "
        f"{cfg.get('model_type', 'dcdnet')} `{cfg.get('preset', '?')}` preset, "
        f"{'last weights' if w.get('final') else 'best validation'} after {epochs} epochs "
        f"({w.get('trained_steps')} steps of "
        f"{(cfg.get('optim') or {}).get('batch_size', '?')} pairs"
        f"{_wall_time((w.get('shipped') or {}).get('from', w['file']), w.get('trained_steps'))}"
        f", CPU {env.get('machine', '')} "
        f"with {cfg.get('threads') or 'default'} threads, git {env.get('git', '?')})"
    )


def bench_section(key: str, exp: dict[str, Any], paper: dict[str, Any]) -> list[str]:
    folder = ROOT / exp["out"]
    summ = json.loads((folder / "summary.json").read_text())
    prov = json.loads((folder / "provenance.json").read_text())
    first = (folder / "summary.md").read_text().splitlines()[0]
    lines = [
        f"## {exp['title']}",
        "",
        first,
        "",
        f"Command: `.venv/bin/python benchmarks/experiments/run.py "
        f"benchmarks/experiments/{key}.yaml`; per-pair CSVs and provenance in `{exp['out']}/`.",
        "",
        "| method | pairs | MAE(R) | RMSE(R) | Error(R) | MAE(t) | RMSE(t) | Error(t) | "
        "recall (1 deg, 0.01) | ms/pair |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for spec in exp["methods"]:
        if spec not in summ:
            continue
        s = summ[spec]
        lines.append(
            f"| {_name(spec, exp.get('labels'))} | {s['n']} | {_fmt([s[c] for c in COLS])} | "
            f"{100 * s['recall_r1_t001']:.1f}% | {s['time_ms']:.0f} |"
        )
    table = paper.get(exp.get("paper_table"), {})
    if table:
        lines += [
            "",
            f"Reported by the paper ({exp['paper_table'].replace('table', 'Table ')}), "
            "not computed here:",
            "",
            "| method | MAE(R) | RMSE(R) | Error(R) | MAE(t) | RMSE(t) | Error(t) |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        lines += [f"| *{PAPER_NAMES.get(m, m)}* | {_fmt(v)} |" for m, v in table.items()]
    if exp.get("reported"):
        lines += ["", f"*{exp['reported']}*"]
    models = [
        f"- {_name(spec, exp.get('labels'))}: {_budget(meta.get('weights'))}"
        for spec, meta in prov["methods"].items()
        if meta.get("weights") and "+" not in spec
    ]
    if models:
        lines += ["", "The learned rows' weights:", "", *models]
    plots = [p for p in ("cdf.png", "time_vs_error.png") if (folder / p).exists()]
    if plots:
        lines += [
            "",
            " ".join(f"![{p}]({Path(exp['out']).relative_to('benchmarks')}/{p})" for p in plots),
        ]
    return [*lines, ""]


def iterations_section(key: str, exp: dict[str, Any], paper: dict[str, Any]) -> list[str]:
    folder = ROOT / exp["out"]
    data = json.loads((folder / "iterations.json").read_text())
    meta = data["meta"]
    lines = [
        f"## {exp['title']}",
        "",
        f"`{meta['weights']}` (sha256 {meta['sha256'][:12]}), protocol `{meta['protocol']}`, "
        f"`{meta['split']}` split test part, {meta['pairs']} pairs, seed {meta['seed']}, "
        f"{meta['date']}. Command: `.venv/bin/python benchmarks/experiments/run.py "
        f"benchmarks/experiments/{key}.yaml`.",
        "",
        "| iterations | MAE(R) | RMSE(R) | Error(R) | MAE(t) | RMSE(t) | Error(t) | "
        "paper Error(R) | paper Error(t) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    table = paper.get(exp.get("paper_table"), {})
    for r in data["rows"]:
        p = table.get(r["iterations"])
        ref = f"*{p[2]:.3f}* | *{p[5]:.4f}*" if p else " | "
        lines.append(f"| {r['iterations']} | {_fmt([r[c] for c in COLS])} | {ref} |")
    if (folder / "iterations.png").exists():
        rel = Path(exp["out"]).relative_to("benchmarks")
        lines += ["", f"![iterations]({rel}/iterations.png)"]
    return [*lines, ""]


def missing_section(key: str, exp: dict[str, Any]) -> list[str]:
    return [
        f"## {exp['title']}",
        "",
        f"Not run yet: `.venv/bin/python benchmarks/experiments/run.py "
        f"benchmarks/experiments/{key}.yaml` writes `{exp['out']}/`.",
        "",
    ]


def render_results() -> str:
    paper = yaml.safe_load((ROOT / "benchmarks" / "paper_values.yaml").read_text())
    lines = [
        "# Results",
        "",
        "Every table below is read from a committed result folder that committed code wrote on "
        "the shared ModelNet40 data (PROTOCOL.md's protocols, the `paper` split's test part, "
        "seed 1234, this project's two-core CPU machine unless a section says otherwise). The "
        "paper's printed values sit beside ours, labelled; none of ours is copied. This file "
        "is generated by `benchmarks/make_results.py` (a test fails when it is out of date). "
        "Rotation errors in degrees, translation errors in ModelNet40 units (shapes fit the "
        "unit sphere). Error(R) and Error(t) are the paper's eq. 20 and 23 (mean isotropic "
        "rotation error, mean translation distance); RMSE is pooled over pairs and axes as "
        "DCP's code does; see docs/conventions.md.",
        "",
    ]
    for key, exp in experiments():
        folder = ROOT / exp["out"]
        if exp["kind"] == "bench" and (folder / "summary.json").exists():
            lines += bench_section(key, exp, paper)
        elif exp["kind"] == "iterations" and (folder / "iterations.json").exists():
            lines += iterations_section(key, exp, paper)
        else:
            lines += missing_section(key, exp)
    return "\n".join(lines).rstrip() + "\n"


def render_headline() -> str:
    exp = dict(experiments())[HEADLINE]
    folder = ROOT / exp["out"]
    if not (folder / "summary.json").exists():
        return f"{HEAD_START}\n(no results yet: see benchmarks/RESULTS.md)\n{HEAD_END}"
    summ = json.loads((folder / "summary.json").read_text())
    paper = yaml.safe_load((ROOT / "benchmarks" / "paper_values.yaml").read_text())
    lines = [
        HEAD_START,
        f"{exp['title']}, `{exp['protocol']}` protocol, `{exp['split']}` split test part, "
        "seed 1234, this machine's CPU (from `benchmarks/RESULTS.md`, where every table, the "
        "budgets and the plots are):",
        "",
        "| method | pairs | Error(R) deg | Error(t) | recall (1 deg, 0.01) | ms/pair "
        "| paper's Error(R) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    ref = paper.get(exp["paper_table"], {})
    for spec in exp["methods"]:
        if spec not in summ:
            continue
        s = summ[spec]
        p = ref.get(spec)
        lines.append(
            f"| {_name(spec, exp.get('labels'))} | {s['n']} | {s['err_r']:.3f} | "
            f"{s['err_t']:.4f} | {100 * s['recall_r1_t001']:.1f}% | {s['time_ms']:.0f} | "
            f"{f'*{p[2]:.3f}*' if p else ''} |"
        )
    lines.append(HEAD_END)
    return "\n".join(lines)


def readme_with_headline(readme: str) -> str:
    a, b = readme.find(HEAD_START), readme.find(HEAD_END)
    if a < 0 or b < 0:
        raise SystemExit(f"README.md has no {HEAD_START} ... {HEAD_END} block")
    return readme[:a] + render_headline() + readme[b + len(HEAD_END) :]


def plots() -> None:
    """Error CDFs and time vs error for each bench experiment (PNG next to its results)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    for _key, exp in experiments():
        folder = ROOT / exp["out"]
        if exp["kind"] != "bench" or not (folder / "summary.json").exists():
            continue
        summ = json.loads((folder / "summary.json").read_text())
        fig, ax = plt.subplots(figsize=(6, 4))
        for spec in exp["methods"]:
            path = _pairs_csv(folder, spec)
            if spec not in summ or not path.exists():
                continue
            with open(path) as f:
                e = np.sort([float(r["err_r"]) for r in csv.DictReader(f)])
            ax.plot(e, np.arange(1, len(e) + 1) / len(e), label=_name(spec, exp.get("labels")))
        ax.set_xscale("log")
        ax.set_xlabel("isotropic rotation error (deg)")
        ax.set_ylabel("fraction of pairs")
        ax.set_title(exp["title"])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(folder / "cdf.png", dpi=110)
        plt.close(fig)
        fig, ax = plt.subplots(figsize=(6, 4))
        labels = exp.get("labels")
        for spec in exp["methods"]:
            if spec in summ:
                s = summ[spec]
                ax.scatter(s["time_ms"], s["err_r"])
                ax.annotate(_name(spec, labels), (s["time_ms"], s["err_r"]), fontsize=7)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("time per pair (ms)")
        ax.set_ylabel("Error(R) (deg)")
        ax.set_title(exp["title"])
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(folder / "time_vs_error.png", dpi=110)
        plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args()
    results, readme = render_results(), readme_with_headline(README.read_text())
    if args.check:
        stale = [
            p.name
            for p, text in ((RESULTS, results), (README, readme))
            if not p.exists() or p.read_text() != text
        ]
        if stale:
            print(f"out of date: {', '.join(stale)}; run benchmarks/make_results.py")
            sys.exit(1)
        return
    plots()
    results = render_results()  # the plots are referenced once they exist
    RESULTS.write_text(results)
    README.write_text(readme)
    print(f"wrote {RESULTS.relative_to(ROOT)} and the README's headline table")


if __name__ == "__main__":
    main()
