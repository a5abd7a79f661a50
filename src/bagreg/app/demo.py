"""``bagreg demo``: the whole job on a built-in synthetic scene, measured against its truth.

A depth camera about 2 m above a pallet sees four 25 kg cement sacks (deformed, touching,
one end of some hidden). The demo renders that frame, runs ``locate`` with the scene's
hand-eye calibration, prints each sack's pose in the robot base frame in pick order with its
grasp and confidence, compares them with the ground truth, and writes a picture, an
interactive 3D view and the JSON result. No file, data set or network is needed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bagreg.app.locate import LocateConfig, LocateResult, locate, resolve_template
from bagreg.data.bags import SACK_SYMMETRIES
from bagreg.data.scenes import Scene, SceneConfig, render_scene
from bagreg.errors import BagregError
from bagreg.eval.metrics import object_symmetric_err_r

MARKER = ".bagreg-demo"  # marks a folder as the demo's own output, safe to rewrite
TEMPLATE = "cement_25kg"
DEMO_SCENE = SceneConfig(
    bags=(4, 4), second_layer_probability=0.0, deformation=0.5, templates=(TEMPLATE,)
)


@dataclass(frozen=True)
class BagError:
    """How far a located bag is from the nearest true bag: position (mm; and its horizontal
    and vertical parts in the base frame), rotation (degrees, up to the sack's half-turn
    symmetry). A deformed sack's true frame is that of the undeformed sack it was made from: an
    under-filled sack's top lies lower, which shows as a vertical error of the fit."""

    truth_id: int
    position_mm: float
    rotation_deg: float
    horizontal_mm: float = 0.0
    vertical_mm: float = 0.0


@dataclass(frozen=True)
class DemoOutcome:
    result: LocateResult
    errors: list[BagError]
    scene: Scene
    files: tuple[Path, ...]


def measure(result: LocateResult, scene: Scene) -> list[BagError]:
    """Each located bag against the nearest true bag (base frame)."""
    truths = [scene.T_base_world @ b.T_world_bag for b in scene.bags]
    out = []
    for b in result.bags:
        d = [np.linalg.norm(b.T_frame_bag[:3, 3] - T[:3, 3]) for T in truths]
        j = int(np.argmin(d))
        rot = float(
            object_symmetric_err_r(b.T_frame_bag[:3, :3], truths[j][:3, :3], SACK_SYMMETRIES)
        )
        delta = (b.T_frame_bag[:3, 3] - truths[j][:3, 3]) * 1000.0
        out.append(
            BagError(
                j, float(d[j]) * 1000.0, rot, float(np.linalg.norm(delta[:2])), float(delta[2])
            )
        )
    return out


def run_demo(out_dir: Path, method: str = "icp", seed: int = 0) -> DemoOutcome:
    """Runs the demo and writes demo.png, demo.html, result.json and scene.ply into ``out_dir``."""
    from bagreg.app.pictures import locate_html, plot_locate_png
    from bagreg.io import depth_to_points, write_ply

    out_dir = Path(out_dir)
    names = ("demo.png", "demo.html", "result.json", "scene.ply")
    if out_dir.exists() and not (out_dir / MARKER).exists():
        clash = [n for n in names if (out_dir / n).exists()]
        if clash:
            raise BagregError(
                f"{out_dir} already holds {', '.join(clash)} that the demo did not "
                "write; choose another --out"
            )
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / MARKER).touch()

    scene = render_scene(seed, DEMO_SCENE)
    cloud = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    cloud = cloud[np.isfinite(cloud).all(axis=1)]
    result = locate(cloud, TEMPLATE, scene.T_base_camera, LocateConfig(method=method))
    errors = measure(result, scene)

    files = tuple(out_dir / n for n in names)
    _, template, _ = resolve_template(TEMPLATE)
    plot_locate_png(cloud, template, result, files[0], scene.T_base_camera)
    locate_html(cloud, template, result, files[1], scene.T_base_camera)
    body = result.to_json()
    body["demo"] = {
        "seed": seed,
        "template": TEMPLATE,
        "true_bags": len(scene.bags),
        "errors_vs_truth": [e.__dict__ for e in errors],
        "T_base_camera": scene.T_base_camera.tolist(),
    }
    files[2].write_text(json.dumps(body, indent=2) + "\n")
    write_ply(files[3], cloud, overwrite=True)
    return DemoOutcome(result, errors, scene, files)
