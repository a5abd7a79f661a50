"""``bagreg demo``: register an observed sack to its template on a built-in synthetic scene.

The scene is made here, so the demo needs no files: a 25 kg sack template (0.80 x 0.50 x
0.12 m top surface), and what a camera 1.8 m above it sees: a different sampling of the top
surface, partly hidden (a neighbouring bag covers one side), with 1.5 mm depth noise, in the
camera frame at a known pose. Registration recovers that pose; the error is measured against
the truth, up to the sack's half-turn symmetry. The only prior is that the camera looks
down at the pallet; the bag's yaw, tilt and position are found by registration.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bagreg.data.bags import SACK_SYMMETRIES, SackShape, sample_sack_top
from bagreg.errors import BagregError
from bagreg.eval.metrics import err_t, symmetric_err_r
from bagreg.geometry import euler_to_matrix, inverse, make_transform
from bagreg.methods import RegistrationResult, get_method

MARKER = ".bagreg-demo"  # marks a folder as the demo's own output, safe to rewrite


@dataclass(frozen=True)
class DemoOutcome:
    result: RegistrationResult
    T_true: np.ndarray
    rotation_error_deg: float
    position_error_mm: float
    files: tuple[Path, ...]


def demo_scene(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(template ``(4000, 3)`` in the bag frame, observed source ``(N, 3)`` in the camera
    frame, true ``T_template_source`` ``(4, 4)``)."""
    rng = np.random.default_rng(seed)
    shape = SackShape(0.80, 0.50, 0.12)
    template = sample_sack_top(shape, 4000, rng)
    seen = sample_sack_top(shape, 3000, rng)
    seen = seen[seen[:, 0] < 0.25]  # the end beyond x = 0.25 m is hidden by a neighbour
    seen = seen + rng.normal(0.0, 0.0015, seen.shape)
    # The bag as the camera sees it: yawed 25 degrees, slightly tilted, 1.8 m below the lens.
    T_camera_bag = make_transform(
        euler_to_matrix(np.array([25.0, 3.0, 176.0]), "zyx"), np.array([0.12, -0.05, 1.8])
    )
    T_bag_camera = inverse(T_camera_bag)
    source = seen @ T_camera_bag[:3, :3].T + T_camera_bag[:3, 3]
    return template, source, T_bag_camera


def run_demo(out_dir: Path, method: str = "icp", seed: int = 0) -> DemoOutcome:
    """Runs the demo, writes a picture, the clouds and a JSON report into ``out_dir``."""
    from bagreg.eval.plots import plot_registration
    from bagreg.io import write_ply

    out_dir = Path(out_dir)
    names = ("demo.png", "result.json", "source.ply", "template.ply")
    if out_dir.exists() and not (out_dir / MARKER).exists():
        clash = [n for n in names if (out_dir / n).exists()]
        if clash:
            raise BagregError(
                f"{out_dir} already holds {', '.join(clash)} that the demo did not "
                "write; choose another --out"
            )
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / MARKER).touch()

    template, source, T_true = demo_scene(seed)
    # Prior: the camera looks straight down (its z axis along the bag's -z); yaw is unknown.
    R0 = np.diag([1.0, -1.0, -1.0])
    init = make_transform(R0, template.mean(axis=0) - R0 @ source.mean(axis=0))
    result = get_method(method).register(source, template, init=init)
    T = result.T_template_source
    rot_err = float(symmetric_err_r(T[:3, :3], T_true[:3, :3], SACK_SYMMETRIES))
    # The position that matters for grasping: where the bag-frame origin ends up.
    pos_err = float(err_t(inverse(T)[:3, 3], inverse(T_true)[:3, 3])) * 1000.0

    files = [out_dir / n for n in names]
    plot_registration(
        source,
        template,
        T,
        files[0],
        title=f"{method}: rotation error {rot_err:.2f} deg, position error {pos_err:.1f} mm",
    )
    report = {
        "result": result.to_json(),
        "T_template_source_true": T_true.tolist(),
        "rotation_error_deg": rot_err,
        "position_error_mm": pos_err,
        "scene": {"seed": seed, "template_points": len(template), "source_points": len(source)},
    }
    files[1].write_text(json.dumps(report, indent=2) + "\n")
    write_ply(files[2], source, overwrite=True)
    write_ply(files[3], template, overwrite=True)
    return DemoOutcome(result, T_true, rot_err, pos_err, tuple(files))
