"""Installs the committed training results as the package's default weights.

    .venv/bin/python scripts/ship_weights.py

Each learned method's default (`src/bagreg/weights/<method>_cpu_clean.pt`, used when
`--weights` is not given) is a copy of a `training/<run>/best.pt` with, where it was chosen
on validation, the iteration count the method then uses. This file is the record of which
run became which default and why.
"""

from __future__ import annotations

import os
from pathlib import Path

from bagreg.train.checkpoint import ship_weights

ROOT = Path(__file__).resolve().parents[1]
WEIGHTS = ROOT / "src" / "bagreg" / "weights"

SHIPPED = {
    "dcdnet": (
        "training/dcdnet_cpu_clean/best.pt",
        2,
        "2 of 1..8 iterations had the lowest Error(R) on 300 validation pairs "
        "(benchmarks/results/dcdnet_val_iterations/iterations.md)",
    ),
    "pointnetlk": ("training/pointnetlk_cpu_clean/best.pt", None, "the method's 10 iterations"),
    "fmr": ("training/fmr_cpu_clean/best.pt", None, "the method's 10 iterations"),
    "dcp": ("training/dcp_cpu_clean/best.pt", None, "one pass, as DCP"),
    "deepgmr": ("training/deepgmr_cpu_clean/best.pt", None, "one pass, as DeepGMR"),
}


def main() -> None:
    os.chdir(ROOT)  # the weights record the repository-relative path they came from
    for method, (src, iterations, note) in SHIPPED.items():
        if not (ROOT / src).is_file():
            print(f"{method}: {src} is missing; not shipped")
            continue
        dst = WEIGHTS / f"{method}_cpu_clean.pt"
        ship_weights(src, dst, iterations, note)
        print(f"{method}: {src} -> {dst.relative_to(ROOT)} ({note})")


if __name__ == "__main__":
    main()
