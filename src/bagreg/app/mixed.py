"""Mixed pallets and a cell's own settings: several templates, cartons, a region of interest.

``locate`` hands a call here when it names cartons (``box:``), several templates, or an ROI:

1. the ROI's points (``support.Roi``, in the result's frame) are the only candidates;
2. the box templates' cartons are found together by their footprints (``boxes``), each with
   the template whose footprint explains it best, and their points claimed;
3. each other template (a sack, a file) is located by ``locate``'s own path on the points
   left, on the cartons' support plane where cartons were found on it (the same deck), and
   where two templates fitted the same package, the better-supported fit (inlier fraction
   times coverage) is kept and the other reported as a duplicate; a fit that would pass
   through a located carton is rejected (``overlap``), and of a carton and another package
   standing on one spot of one layer (``SAME_SPOT``), the better-supported is kept;
4. the pick order is ``locate``'s (top layer first, then nearest the base), and the settings
   used (templates, ROI, support plane) are echoed in the result.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from bagreg.app.support import Roi, roi_mask
from bagreg.app.templates import TemplateSpec
from bagreg.errors import BagregError
from bagreg.io.types import finite_rows

#: two packages of different templates closer than this fraction of the smaller one's
#: footprint diagonal are one package fitted twice
SAME_PACKAGE = 0.3
#: a sack and a carton both located are two packages only where less than ``MAX_OVERLAP`` of
#: the sack template's points lie ``OVERLAP_DEPTH`` or more inside the carton: two packages
#: cannot pass through each other (held-out stereo mixed scene 31058, 3.1 m up: a 2 x 2
#: block of cartons missed in 16 mm of noise, two pellet sacks fitted across them, each 5-6%
#: inside a carton located beside the block; first seen in used 27036, 6.6%)
OVERLAP_DEPTH = 0.01
MAX_OVERLAP = 0.01
#: raw points the free-space index of the cartons' checks is built from (a regular subsample)
FREE_SPACE_POINTS = 100_000
#: a carton and a sack (or a file's package) standing on one layer (bottoms within half the
#: lower one's height) are one package where this fraction of the carton's footprint or
#: more lies inside the other's, shrunk by ``FOOTPRINT_SHRINK`` (metres: a sack's outline
#: is rounded inside its template's extents), and the better-supported is kept (confidence
#: times coverage): the sack's surface over a carton's footprint would be the carton's top,
#: the carton inside the sack. (A rice sack's flat crown, 0.15 m over the deck, held a
#: "0.30 x 0.20 x 0.15 carton" reported inside the sack's footprint beside the sack itself:
#: held-out stereo mixed scene 50027, traced after its run.)
SAME_SPOT, FOOTPRINT_SHRINK = 0.5, 0.05


def _better_supported(bags: list, clash: Any, check: str) -> tuple[list, list]:
    """``(kept, rejected)``: ``bags`` taken by confidence times coverage, the larger first,
    each kept unless ``clash(b, k)`` gives a reason against a bag ``k`` kept before it (then
    rejected with that reason and ``check``)."""
    from bagreg.app.results import Rejected

    kept, out = [], []
    for b in sorted(bags, key=lambda b: -b.confidence * b.coverage):
        reason = next((r for k in kept if (r := clash(b, k))), None)
        if reason is None:
            kept.append(b)
        else:
            out.append(Rejected(b.id, b.num_points, b.confidence, reason, check, b.T_frame_bag))
    return kept, out


def _dedupe(bags: list, specs: dict[str, TemplateSpec]) -> tuple[list, list]:
    """``(kept, duplicates)``: of packages of different templates fitted at the same place,
    the one with the larger confidence times coverage is kept."""

    def clash(b: Any, k: Any) -> str | None:
        s, t = specs[b.template], specs[k.template]
        near = SAME_PACKAGE * min(np.hypot(s.length, s.width), np.hypot(t.length, t.width))
        if np.linalg.norm(b.T_frame_bag[:3, 3] - k.T_frame_bag[:3, 3]) < near:
            return f"a second fit of a package explained better by {k.template}"
        return None

    return _better_supported(bags, clash, "duplicate")


def _inside(points: np.ndarray, carton: Any, spec: TemplateSpec) -> np.ndarray:
    """Which frame ``points`` lie ``OVERLAP_DEPTH`` or more inside a located carton's box."""
    T = carton.T_frame_bag  # the box's bottom face's centre, x along its length
    q = (points - T[:3, 3]) @ T[:3, :3]
    m = OVERLAP_DEPTH
    inside = (np.abs(q[:, 0]) < spec.length / 2 - m) & (np.abs(q[:, 1]) < spec.width / 2 - m)
    return inside & (q[:, 2] > m) & (q[:, 2] < spec.height - m)


def _through_cartons(
    bags: list, spec: TemplateSpec, cartons: list, specs: dict[str, TemplateSpec]
) -> tuple[list, list]:
    """``(kept, rejected)``: of the packages ``bags`` of template ``spec`` (a sack, a file),
    those that pass through none of the located ``cartons`` (``MAX_OVERLAP``), and the
    others."""
    from bagreg.app.results import Rejected

    kept, through = [], []
    for b in bags:
        P = spec.points @ b.T_frame_bag[:3, :3].T + b.T_frame_bag[:3, 3]
        frac = [(float(_inside(P, c, specs[c.template]).mean()), c) for c in cartons]
        worst, c = max(frac, key=lambda f: f[0], default=(0.0, None))
        if worst < MAX_OVERLAP:
            kept.append(b)
            continue
        x, y, z = c.T_frame_bag[:3, 3]
        reason = (
            f"it would pass through the {c.template} carton located at ({x:.3f}, {y:.3f}, "
            f"{z:.3f}): {worst:.0%} of it inside"
        )
        through.append(Rejected(b.id, b.num_points, b.confidence, reason, "overlap", b.T_frame_bag))
    return kept, through


def _footprint_inside(carton: Any, spec: TemplateSpec, other: Any, ospec: TemplateSpec) -> float:
    """The fraction of a located carton's footprint (a 9 x 9 grid over its bottom face) that
    lies inside the footprint of package ``other`` (template ``ospec``), that one shrunk by
    ``FOOTPRINT_SHRINK``, where both stand on one layer; 0 where they do not."""
    Tc, To = carton.T_frame_bag, other.T_frame_bag
    # one layer: the other's bottom within half the lower one's height of the carton's plane
    if abs(float(Tc[:3, 2] @ (To[:3, 3] - Tc[:3, 3]))) > 0.5 * min(spec.height, ospec.height):
        return 0.0
    u, v = np.meshgrid(
        np.linspace(-0.5, 0.5, 9) * spec.length, np.linspace(-0.5, 0.5, 9) * spec.width
    )
    grid = np.column_stack([u.ravel(), v.ravel(), np.zeros(u.size)])
    q = (grid @ Tc[:3, :3].T + Tc[:3, 3] - To[:3, 3]) @ To[:3, :3]  # in the other's frame
    half = np.array([ospec.length, ospec.width]) / 2 - FOOTPRINT_SHRINK
    return float((np.abs(q[:, :2]) < half).all(axis=1).mean())


def _one_spot(bags: list, specs: dict[str, TemplateSpec]) -> tuple[list, list]:
    """``(kept, rejected)``: of a carton and a package of another kind located on one spot
    (``SAME_SPOT`` of the carton's footprint inside the other's, on one layer), the one with
    the larger confidence times coverage is kept."""

    def clash(b: Any, k: Any) -> str | None:
        s, t = specs[b.template], specs[k.template]
        if (s.kind == "box") == (t.kind == "box"):
            return None
        carton, cs, other, os_ = (b, s, k, t) if s.kind == "box" else (k, t, b, s)
        if _footprint_inside(carton, cs, other, os_) < SAME_SPOT:
            return None
        x, y, z = k.T_frame_bag[:3, 3]
        return (
            f"it stands on the spot of the {k.template} located at ({x:.3f}, {y:.3f}, "
            f"{z:.3f}), which the points support better"
        )

    kept, out = _better_supported(bags, clash, "overlap")
    return [b for b in bags if any(b is k for k in kept)], out


def _cartons(pts: np.ndarray, cand: np.ndarray, boxes: list[TemplateSpec], T_fc, cfg: Any):
    """``boxes.locate_cartons`` on the candidate points ``cand`` with ``locate``'s checks, the
    free space seen from all the frame's points ``pts``."""
    from bagreg.app.boxes import CartonLimits, locate_cartons
    from bagreg.app.checks import FREE_SPACE_MARGIN, DepthIndex

    sample = pts[:: max(1, len(pts) // FREE_SPACE_POINTS)]
    voxel = 0.01  # free-space directions about 1 cm wide at the scene's depth, as locate's
    index = DepthIndex(sample, voxel / max(float(np.median(np.abs(sample[:, 2]))), 1e-3))
    limits = CartonLimits(
        cfg.inlier_distance,
        cfg.min_confidence,
        cfg.min_coverage,
        cfg.max_free_space,
        cfg.min_in_view,
        FREE_SPACE_MARGIN,
    )
    return locate_cartons(cand, boxes, T_fc, index, limits, cfg.tool_yaw_deg, pts)


def locate_packages(
    points: np.ndarray,
    specs: list[TemplateSpec],
    T_base_camera: np.ndarray | None,
    cfg: Any,
    preprocess_cfg: Any = None,
    roi: Roi | None = None,
):
    """``locate`` for several templates, cartons and/or an ROI (the module's docstring).
    ``cfg`` is ``locate``'s ``LocateConfig``; the result is its ``LocateResult``."""
    from dataclasses import replace

    from bagreg.app.grasp import pick_order
    from bagreg.app.locate import locate
    from bagreg.app.results import LocateResult

    t0 = time.perf_counter()
    pts = np.asarray(points, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise BagregError(f"expected an (N, 3) cloud, got shape {pts.shape}")
    finite = finite_rows(pts)
    if not finite.all():  # (a frame read from a file holds its finite points only)
        pts = pts[finite]
    frame = "camera" if T_base_camera is None else "base"
    T_fc = np.eye(4) if T_base_camera is None else np.asarray(T_base_camera, np.float64)
    cand = pts[roi_mask(pts, roi, None if T_base_camera is None else T_fc)]
    warnings: list[str] = []
    if len(cand) < 3 and roi is None:
        raise BagregError(
            f"the frame has {len(pts)} finite point(s); a camera frame with the packages in view "
            "is needed"
        )
    if len(cand) < 3:
        raise BagregError(
            f"--roi {roi.as_list()}: no point of the frame lies in it ({frame} frame, metres)"
        )
    bags, rejected, timing = [], [], {}
    settings: dict[str, Any] = {
        "templates": [s.name for s in specs],
        "roi": None if roi is None else roi.as_list(),
        "roi_frame": frame,
    }
    boxes = [s for s in specs if s.kind == "box"]
    by_name = {s.name: s for s in specs}
    deck, cartons = None, []
    if boxes:
        res = _cartons(pts, cand, boxes, T_fc, cfg)
        bags += res.bags
        cartons = list(res.bags)
        rejected += res.rejected
        timing.update(res.timing_ms)
        cand = cand[~res.claimed]
        sp = res.support
        if res.bags and cfg.support == "packages":  # cartons on it
            deck = (sp.normal, sp.offset)
        settings["support_plane"] = {
            "normal_camera": sp.normal.tolist(),
            "offset_camera": sp.offset,
            "candidates_offset_score": [list(c) for c in sp.candidates],
            "inferred_from_tops_offset_camera": sp.inferred_from,
        }
        if sp.inferred_from is not None and res.bags:
            warnings.append(
                "no plane in view holds the cartons (the deck is out of sight): their support "
                f"was taken {sp.offset - sp.inferred_from:.3f} m under their tops' plane"
            )
        settings["depth_noise_m"] = res.depth_noise
        settings["inlier_distance_m"] = res.inlier_distance
    single = replace(cfg, roi=None) if hasattr(cfg, "roi") else cfg
    for s in (s for s in specs if s.kind != "box"):
        if len(cand) < 3:
            warnings.append(f"no points left for {s.name} (the cartons claimed them all)")
            continue
        # on the cartons' support plane: the sacks stand on the same deck, and of the
        # points the cartons left, a sack's crowns or the cartons' rims can look like it
        r = locate(cand, s.source or s.name, T_base_camera, single, preprocess_cfg, deck)
        kept, through = _through_cartons(r.bags, s, cartons, by_name)
        bags += kept
        rejected += r.rejected + through
        warnings += r.warnings
        if r.settings:  # its own support plane, noise and inlier distance
            settings.setdefault("per_template", {})[s.name] = r.settings
        for k, v in r.timing_ms.items():
            timing[f"{s.name}:{k}"] = v
    if len(specs) > 1:
        bags, dup = _dedupe(bags, {s.name: s for s in specs})
        rejected += dup
        bags, spot = _one_spot(bags, by_name)
        rejected += spot
    bags = pick_order(bags, frame)  # locate's
    if not bags:
        warnings.append(
            "no package was located" + (f"; {len(rejected)} rejected" if rejected else "")
        )
    timing["total"] = (time.perf_counter() - t0) * 1000.0
    return LocateResult(frame, bags, rejected, timing, warnings, settings)
