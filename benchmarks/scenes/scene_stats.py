"""What the sensor models do to the pallet scenes, against the issue's real frame.

    .venv/bin/python benchmarks/scenes/scene_stats.py [--seeds 10] [--out benchmarks/scenes/results]

For seeds 0..N-1 of each kind on the pallet world: the share of pixels without depth under
each sensor (the real frame: 9%), the packages per scene, the tilt of carton top faces in the
camera frame (the real frame: 4-14 deg), and, on carton scenes, the narrow gaps between
touching cartons (pixels more than 5 cm deeper than a surface within 2 px on both sides of
them along the row): the share of them that keep depth under the stereo sensor and the dip
they show below the tops (the real frame: a ~20 mm dip with valid pixels). Writes
``scene_stats.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
from datetime import UTC, datetime
from pathlib import Path

import numpy as np


def narrow_gaps(ideal: np.ndarray) -> np.ndarray:
    """Pixels ``(H, W)`` of gaps at most ~4 px wide along the rows in an ideal depth image."""
    from scipy.ndimage import minimum_filter

    d = np.where(np.isfinite(ideal), ideal, 9.0)
    left = minimum_filter(d, size=(1, 5), origin=(0, 1))  # the columns at and left of it
    right = minimum_filter(d, size=(1, 5), origin=(0, -1))
    return (d - left > 0.05) & (d - right > 0.05)


def stats(seeds: int) -> dict:
    from scipy.ndimage import minimum_filter

    from bagreg.data.scenes import SceneConfig, render_scene
    from bagreg.data.sensor import SensorModel
    from bagreg.geometry import inverse

    ideal_sensor = SensorModel(name="ideal", noise_at_1m=0.0, quantisation=1e-6, flying_fraction=0)
    out: dict = {}
    for kind in ("cartons", "mixed", "sacks"):
        cfg = SceneConfig(kind=kind, world="pallet")
        row: dict = {"invalid": {}, "packages": [], "top_tilt_deg": []}
        gap_valid, dips = [], []
        for sensor in ("structured_light", "stereo"):
            row["invalid"][sensor] = []
            for seed in range(seeds):
                scene = render_scene(seed, cfg, sensor=sensor)
                row["invalid"][sensor].append(float(np.isnan(scene.depth).mean()))
                if sensor != "stereo":
                    continue
                row["packages"].append(len(scene.bags))
                T_cw = inverse(scene.T_world_camera)
                for b in scene.bags:
                    if b.kind == "carton":
                        z_axis = (T_cw @ b.T_world_bag)[:3, 2]
                        row["top_tilt_deg"].append(
                            float(np.degrees(np.arccos(min(1.0, -z_axis[2]))))
                        )
                if kind == "cartons":
                    ideal = render_scene(seed, cfg, sensor=ideal_sensor).depth
                    gap = narrow_gaps(ideal)
                    if gap.any():
                        gap_valid.append(float(np.isfinite(scene.depth[gap]).mean()))
                        tops = minimum_filter(np.where(np.isfinite(ideal), ideal, 9.0), size=5)
                        ok = gap & np.isfinite(scene.depth)
                        dips += ((scene.depth[ok] - tops[ok]) * 1000).tolist()
        if gap_valid:
            row["narrow_gap_valid"] = gap_valid
            row["narrow_gap_dip_mm_p10_50_90"] = np.percentile(dips, [10, 50, 90]).tolist()
        out[kind] = row
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = ap.parse_args()
    from bagreg.provenance import git_revision

    res = stats(args.seeds)
    meta = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "git": git_revision(),
        "seeds": f"0-{args.seeds - 1}",
        "world": "pallet",
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "scene_stats.json").write_text(
        json.dumps({"meta": meta, "kinds": res}, indent=2) + "\n"
    )

    def rng(v: list[float], pct: bool = True) -> str:
        f = (lambda x: f"{x:.1%}") if pct else (lambda x: f"{x:.1f}")
        return f"{f(min(v))}-{f(max(v))} (median {f(float(np.median(v)))})"

    lines = [
        f"# Pallet scenes, seeds {meta['seeds']} (git {meta['git']}, {meta['date']})",
        "",
        "| kind | no depth: structured_light | no depth: stereo | packages | carton top tilt "
        "p10 / 50 / 90 (deg) |",
        "|---|---|---|---|---|",
    ]
    for kind, r in res.items():
        tilt = (
            " / ".join(f"{t:.1f}" for t in np.percentile(r["top_tilt_deg"], [10, 50, 90]))
            if r["top_tilt_deg"]
            else "-"
        )
        lines.append(
            f"| {kind} | {rng(r['invalid']['structured_light'])} | {rng(r['invalid']['stereo'])} "
            f"| {min(r['packages'])}-{max(r['packages'])} | {tilt} |"
        )
    c = res["cartons"]
    if "narrow_gap_valid" in c:
        p10, p50, p90 = c["narrow_gap_dip_mm_p10_50_90"]
        lines += [
            "",
            f"Narrow gaps between cartons under the stereo sensor: {rng(c['narrow_gap_valid'])} "
            f"of their pixels keep depth (per scene); dip below the tops {p50:.1f} mm "
            f"(p10 {p10:.1f}, p90 {p90:.1f}).",
        ]
    (args.out / "scene_stats.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
