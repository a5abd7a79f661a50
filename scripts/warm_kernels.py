"""Compiles the carton search's kernels (``bagreg.app.kernels``) into Numba's cache by
locating the cartons of one synthetic pallet (``bagreg.app.locate.warm_up_cartons``), and the
farthest point sampling of every point (``bagreg.preprocess.sampling``): the
first ``locate`` after an install then loads them (about a second) instead of compiling them
(about a minute). ``make`` runs it once after installing; running it again costs only the
loading."""

import time

import numpy as np

from bagreg.app.locate import warm_up_cartons
from bagreg.data.carton_pallet import render
from bagreg.preprocess.sampling import farthest_point_sampling


def main() -> None:
    t = time.perf_counter()
    farthest_point_sampling(np.random.default_rng(0).normal(size=(16, 3)), 16)
    found, cartons = warm_up_cartons(), len(render(0).cartons)
    if found != cartons:
        raise SystemExit(f"warm_kernels: found {found} of the pallet's {cartons} cartons")
    print(f"warm_kernels: ready ({time.perf_counter() - t:.0f} s)")


if __name__ == "__main__":
    main()
