"""Writing a segmentation to disk: one PLY per stage, a JSON summary and a picture."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bagreg.preprocess.pipeline import LABEL_NAMES, SceneSegmentation

STAGE_COLOURS = {
    "plane": (0.55, 0.6, 0.9),
    "below plane": (0.7, 0.7, 0.7),
    "outlier": (1.0, 0.0, 0.0),
    "clutter": (0.4, 0.4, 0.4),
}


def _instance_colour(i: int) -> tuple[float, float, float]:
    import matplotlib

    return tuple(matplotlib.colormaps["tab10"](i % 10)[:3])  # type: ignore[return-value]


def label_colours(labels: np.ndarray) -> np.ndarray:
    """``(P, 3)`` RGB in [0, 1] per point: stage colours, a distinct colour per instance."""
    out = np.zeros((len(labels), 3))
    for lab, name in LABEL_NAMES.items():
        out[labels == lab] = STAGE_COLOURS[name]
    for i in np.unique(labels[labels >= 0]):
        out[labels == i] = _instance_colour(int(i))
    return out


def summary(seg: SceneSegmentation) -> dict:
    """A JSON-ready description of the segmentation."""
    counts = {name: int((seg.labels == lab).sum()) for lab, name in LABEL_NAMES.items()}
    plane = None
    if seg.plane is not None:
        plane = {
            "normal": seg.plane.normal.tolist(),
            "offset": seg.plane.offset,
            "inlier_fraction": seg.plane.inlier_fraction,
        }
    return {
        "points": len(seg.points),
        "removed": counts,
        "plane": plane,
        "instances": [
            {
                "id": i,
                "num_points": len(inst.points),
                "height_m": inst.height,
                "centroid": inst.centroid.tolist(),
                "extent_m": np.ptp(inst.points, axis=0).tolist(),
            }
            for i, inst in enumerate(seg.instances)
        ],
        "timings_ms": seg.timings_ms,
        "warnings": seg.warnings,
    }


def plot_segmentation(seg: SceneSegmentation, path: Path, max_points: int = 60000) -> Path:
    """PNG of the processed cloud seen along the camera axis, coloured by label."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts, cols = seg.points, label_colours(seg.labels)
    if len(pts) > max_points:
        keep = np.random.default_rng(0).choice(len(pts), max_points, replace=False)
        pts, cols = pts[keep], cols[keep]
    fig, ax = plt.subplots(figsize=(8, 6.4))
    order = np.argsort(-pts[:, 2])  # far points first, so near objects are drawn on top
    ax.scatter(pts[order, 0], pts[order, 1], c=cols[order], s=0.6, linewidths=0)
    ax.set_aspect("equal")
    ax.invert_yaxis()  # camera y points down
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    handles = [
        plt.Line2D([], [], ls="", marker="o", color=c, label=n) for n, c in STAGE_COLOURS.items()
    ]
    handles += [
        plt.Line2D(
            [],
            [],
            ls="",
            marker="o",
            color=_instance_colour(i),
            label=f"instance {i} ({len(inst.points)} pts, {inst.height:.3f} m)",
        )
        for i, inst in enumerate(seg.instances)
    ]
    ax.legend(handles=handles, fontsize=7, loc="upper right")
    ax.set_title(f"{len(seg.instances)} instance(s), {seg.timings_ms.get('total', 0):.0f} ms")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_segmentation(seg: SceneSegmentation, out_dir: Path, config: dict) -> list[Path]:
    """Writes stage PLYs, per-instance PLYs (full and sampled), summary.json (with the
    resolved config) and segmentation.png into ``out_dir``. Returns the files written."""
    from bagreg.io import write_ply

    out_dir.mkdir(parents=True, exist_ok=True)
    files = []
    for lab, name in LABEL_NAMES.items():
        sel = seg.labels == lab
        if sel.any():
            files.append(
                write_ply(
                    out_dir / f"{name.replace(' ', '_')}.ply", seg.points[sel], overwrite=True
                )
            )
    for i, inst in enumerate(seg.instances):
        files.append(write_ply(out_dir / f"instance_{i:02d}.ply", inst.points, overwrite=True))
        files.append(
            write_ply(out_dir / f"instance_{i:02d}_sampled.ply", inst.sampled, overwrite=True)
        )
    files.append(
        write_ply(
            out_dir / "labelled.ply", seg.points, colors=label_colours(seg.labels), overwrite=True
        )
    )
    s = summary(seg)
    s["config"] = config
    (out_dir / "summary.json").write_text(json.dumps(s, indent=2) + "\n")
    files.append(out_dir / "summary.json")
    files.append(plot_segmentation(seg, out_dir / "segmentation.png"))
    return files
