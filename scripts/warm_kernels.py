"""Compiles the carton search's kernels (``bagreg.app.kernels``) into Numba's cache by
locating the cartons of one synthetic pallet: the first ``locate`` after an install then
loads them (about a second) instead of compiling them (about a minute). ``make`` runs it once
after installing; running it again costs only the loading."""

import time

from bagreg.app.locate import LocateConfig, locate
from bagreg.data.carton_pallet import render
from bagreg.io import depth_to_points


def main() -> None:
    t = time.perf_counter()
    scene = render(0)
    points = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    config = LocateConfig(roi=(-0.02, 1.75, -0.02, 1.45))
    res = locate(points, "box:0.4x0.3x0.2,box:0.6x0.4x0.25", scene.T_base_camera, config)
    if len(res.bags) != len(scene.cartons):
        raise SystemExit(
            f"warm_kernels: found {len(res.bags)} of the pallet's {len(scene.cartons)} cartons"
        )
    print(f"warm_kernels: ready ({time.perf_counter() - t:.0f} s)")


if __name__ == "__main__":
    main()
