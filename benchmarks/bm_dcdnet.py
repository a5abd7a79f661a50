"""DCDNet-Att speed on this machine, next to the machine's own matmul peak.

    .venv/bin/python benchmarks/bm_dcdnet.py [--out benchmarks/results] [--presets cpu,paper]
                                             [--modes infer_bf16,infer_fp32,train_bf16,train_fp32]

For the ``cpu`` and ``paper`` presets at 1024 points: one-pair inference latency with 6
iterations (bf16 autocast, and fp32; ``register``: the shipped ``dcdnet`` weights, a ``cpu``
preset, through ``DCDNet().register`` on two 1024-point clouds, normalising and sampling
included, as #16's 80 ms target is stated), training throughput (pairs/s, 2 iterations with
gradients, batch 16 for cpu and 4 for paper; bf16 autocast, and fp32), peak resident memory
of each measurement (each runs in its own process), and the achieved fraction of the bf16 and
fp32 matmul peak measured in the same run (FLOPs counted by torch's FlopCounterMode). The
header names the CPU and whether it multiplies bf16 natively (``models.precision``): where it
does not, bf16 is emulated and far slower, and training runs fp32 (``use_bf16``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch

from bagreg.models.precision import cpu_has_bf16
from bagreg.provenance import git_revision

MODES = ("infer_bf16", "infer_fp32", "register", "train_bf16", "train_fp32")


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or the platform's processor string."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def matmul_peak(dtype: torch.dtype, n: int = 2048, repeats: int = 10) -> float:
    """GFLOP/s of an n x n matmul in ``dtype``: the best of ``repeats`` (a peak; on a shared
    machine the median can catch a slow spell and put measurements above 100% of it)."""
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    a @ b
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - t)
    return 2 * n**3 / min(times) / 1e9


def count_flops(fn) -> float:
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as fc:
        fn()
    return float(fc.get_total_flops())


def _latency(run) -> dict:
    """``run``'s median wall time over 7 calls after a warm-up, its FLOPs and their rate."""
    run()
    times = []
    for _ in range(7):
        t = time.perf_counter()
        run()
        times.append(time.perf_counter() - t)
    ms = statistics.median(times) * 1000
    gflop = count_flops(run) / 1e9
    return {"latency_ms": ms, "gflop": gflop, "gflop_per_s": gflop / (ms / 1000)}


def one(preset: str, mode: str) -> dict:
    """One measurement, in this process."""
    from bagreg.models.dcdnet import DCDNetAtt, DCDNetConfig, count_parameters

    torch.manual_seed(0)
    model = DCDNetAtt(DCDNetConfig.preset(preset))
    n = model.cfg.num_points
    out: dict = {"preset": preset, "mode": mode, "parameters": count_parameters(model)}
    if mode == "register":  # the shipped weights, as a user registers one pair
        from bagreg.methods.learned import DCDNet, _load

        method = DCDNet()
        model = _load(method._weights_path(), "cpu", "dcdnet")
        rng = np.random.default_rng(0)
        src = rng.normal(size=(model.cfg.num_points, 3))
        c, s = np.cos(0.4), np.sin(0.4)
        tmpl = src @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + 0.1

        def run():
            method.register(src, tmpl)

        out["parameters"] = count_parameters(model)
        out |= _latency(run)
    elif mode.startswith("infer"):
        bf16 = mode == "infer_bf16"
        model.eval()
        x, y = torch.randn(1, n, 3), torch.randn(1, n, 3)

        def run():
            with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                model(x, y, iterations=6)

        out |= _latency(run)
    else:
        batch = 16 if preset == "cpu" else 4
        model.train()
        opt = torch.optim.Adam(model.parameters(), 1e-4)
        x, y = torch.randn(batch, n, 3), torch.randn(batch, n, 3)

        bf16 = mode == "train_bf16"

        def step():
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                o = model(x, y, iterations=2)
                loss = sum(T.square().mean() for T in o.transforms)
            opt.zero_grad()
            loss.backward()
            opt.step()

        step()
        times = []
        for _ in range(3):
            t = time.perf_counter()
            step()
            times.append(time.perf_counter() - t)
        dt = statistics.median(times)
        out["batch"] = batch
        out["pairs_per_s"] = batch / dt
        out["gflop"] = count_flops(step) / 1e9
        out["gflop_per_s"] = out["gflop"] / dt
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    ap.add_argument("--presets", default="cpu,paper", help="comma-separated: cpu, paper")
    ap.add_argument(
        "--modes",
        default=None,
        help="comma-separated: " + ", ".join(MODES) + " (default: all where the CPU multiplies "
        "bf16 natively, the fp32 ones where it does not: emulated bf16 runs ~100x slower)",
    )
    ap.add_argument("--one", nargs=2, metavar=("PRESET", "MODE"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    native = cpu_has_bf16()
    default = MODES if native else tuple(m for m in MODES if "bf16" not in m)
    presets = args.presets.split(",")
    modes = args.modes.split(",") if args.modes else list(default)
    for bad in [p for p in presets if p not in ("cpu", "paper")] + [
        m for m in modes if m not in MODES
    ]:
        ap.error(f"unknown preset or mode {bad!r}: presets cpu, paper; modes {', '.join(MODES)}")
    if args.one:
        print(json.dumps(one(*args.one)))
        return
    peak = {"fp32_gflop_per_s": matmul_peak(torch.float32), "bf16_gflop_per_s": None}
    # emulated bf16: a smaller product, or it takes minutes
    if any("bf16" in m for m in modes) or ("register" in modes and native):
        peak["bf16_gflop_per_s"] = matmul_peak(torch.bfloat16, 2048 if native else 512, 3)
    git = git_revision()  # before this run writes its results into the tree
    rows = []
    for preset in presets:
        for mode in modes:
            if mode == "register" and preset != "cpu":  # weights are shipped for cpu only
                continue
            r = subprocess.run(
                [sys.executable, __file__, "--one", preset, mode],
                capture_output=True,
                text=True,
                check=True,
            )
            row = json.loads(r.stdout.strip().splitlines()[-1])
            bf16 = "bf16" in mode or (mode == "register" and native)  # register: use_bf16
            ref = peak["bf16_gflop_per_s"] if bf16 else peak["fp32_gflop_per_s"]
            row["fraction_of_matmul_peak"] = row["gflop_per_s"] / ref
            rows.append(row)
            print(json.dumps(row), flush=True)
    meta = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "cpus": os.cpu_count(),
        "threads": torch.get_num_threads(),
        "torch": str(torch.__version__),
        "machine": platform.machine(),
        "git": git,
        "cpu_model": cpu_model(),
        "native_bf16": native,
        "points": 1024,
        "iterations_infer": 6,
        "iterations_train": 2,
        **peak,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bm_dcdnet.json").write_text(
        json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n"
    )
    lines = [
        "# DCDNet-Att speed (1024 points)",
        "",
        f"{meta['date']}, {meta['cpu_model']} ({'native' if meta['native_bf16'] else 'no native'}"
        f" bf16), {meta['cpus']} CPUs, {meta['threads']} threads, torch {meta['torch']}, git "
        f"{meta['git']}. Matmul peak measured in the same run: fp32 "
        f"{peak['fp32_gflop_per_s']:.0f} GFLOP/s, bf16 "
        + (
            f"{peak['bf16_gflop_per_s']:.0f} GFLOP/s."
            if peak["bf16_gflop_per_s"] is not None
            else "not measured (no bf16 mode run)."
        ),
        "",
        "| preset | parameters | measurement | result | GFLOP | achieved GFLOP/s | "
        "fraction of peak | peak RSS (MB) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        what = (
            f"{r['latency_ms']:.0f} ms per pair (6 iterations)"
            if "latency_ms" in r
            else f"{r['pairs_per_s']:.1f} pairs/s (batch {r['batch']}, 2 iterations)"
        )
        lines.append(
            f"| {r['preset']} | {r['parameters']:,} | {r['mode']} | {what} | "
            f"{r['gflop']:.1f} | {r['gflop_per_s']:.0f} | "
            f"{r['fraction_of_matmul_peak']:.1%} | {r['peak_rss_mb']:.0f} |"
        )
    (args.out / "bm_dcdnet.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
