"""``bagreg locate``: bag poses in the robot's frame, with grasps, confidence and pick order.

scene (camera frame) -> preprocess (plane, outliers, instances) -> per instance: the full
resolution points of the instance, split into the bags it holds (``instances``), an initial
pose from the support plane and the bag's principal axes, registration to the template (ICP,
or a global method, or DCDNet-Att, then ICP; ``fitting``) -> the final fit (a sack's surface
model) and its checks (``checks``) -> symmetry-aware pose choice ->
``T_base_bag = T_base_camera @ T_camera_bag`` -> grasp -> pick order (``grasp``).
This module reads the raw frame, builds the context the fits share, and runs them.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import NamedTuple

import numpy as np

from bagreg.app.checks import DepthIndex, duplicates
from bagreg.app.config import (
    BAG_CELL,
    COARSE_ICP,
    FINAL_ICP,
    RAW_POINTS,
    LocateConfig,
)
from bagreg.app.fitting import (
    FitContext,
    Fitted,
    claim,
    coarse_fit,
    final_fit,
    instance_jobs,
    instance_parts,
)
from bagreg.app.grasp import pick_order, to_located
from bagreg.app.instances import footprint_area, full_resolution, plane_coords, split_touching
from bagreg.app.results import Candidate, LocatedBag, LocateResult, Rejected
from bagreg.data.bags import SACK_SYMMETRIES, TEMPLATES, SackShape, get_template, template_cloud
from bagreg.errors import BagregError
from bagreg.io.types import finite_rows
from bagreg.methods import PreparedTemplate, RegistrationMethod, get_method
from bagreg.methods.learned import WEIGHTS_DIR
from bagreg.preprocess import PreprocessConfig, preprocess
from bagreg.preprocess.pipeline import SceneSegmentation

__all__ = [
    "BAG_CELL",
    "BAG_WEIGHTS",
    "DepthIndex",
    "LocateConfig",
    "LocateResult",
    "LocatedBag",
    "Rejected",
    "Template",
    "footprint_area",
    "locate",
    "resolve_template",
    "split_touching",
]

#: DCDNet-Att trained on template-vs-observed sack pairs (configs/dcdnet_cpu_bags.yaml)
BAG_WEIGHTS = WEIGHTS_DIR / "dcdnet_cpu_bags.pt"


class Template(NamedTuple):
    """A template to locate: its name, points ``(M, 3)`` in its own frame, and the
    rotations ``(S, 3, 3)`` that map it onto itself (its symmetries)."""

    name: str
    points: np.ndarray
    symmetries: np.ndarray


_TEMPLATE_CLOUDS: dict[str, np.ndarray] = {}
_PREPARED: dict[str, PreparedTemplate] = {}


def resolve_template(template: str) -> Template:
    """The template of a template name or file (a point cloud or mesh in metres, whose frame
    is used as it is)."""
    from pathlib import Path

    if template.startswith("sack:"):  # the parametric sack at a size of the user's
        from bagreg.app.templates import parse_template

        return Template(template, parse_template(template).points.copy(), SACK_SYMMETRIES)
    if template in TEMPLATES:
        if template not in _TEMPLATE_CLOUDS:  # sampled once per process (~10 ms)
            _TEMPLATE_CLOUDS[template] = template_cloud(template)
        return Template(template, _TEMPLATE_CLOUDS[template].copy(), SACK_SYMMETRIES)
    path = Path(template)
    if not path.exists():
        raise BagregError(
            f"template {template!r} is neither a template name ({', '.join(TEMPLATES)}) nor a file"
        )
    from bagreg.app.templates import file_spec  # one reader of template files

    return Template(path.stem, file_spec(path).points, np.eye(3)[None])


def _prepared(template: str, points: np.ndarray) -> PreparedTemplate:
    """The template prepared for the fits' ICP: made once per process for one of our named
    templates (its normals take ~15 ms); a template file's is made afresh, since the file
    may change."""
    if template not in TEMPLATES and not template.startswith("sack:"):
        return COARSE_ICP.prepare(points)
    if template not in _PREPARED:
        _PREPARED[template] = COARSE_ICP.prepare(points)
    return _PREPARED[template]


def _initial_method(cfg: LocateConfig, warnings: list[str]) -> RegistrationMethod | None:
    """The method whose pose starts each coarse fit (``None``: ICP from the hypotheses)."""
    if cfg.method in ("ransac", "fgr"):
        return get_method(cfg.method)
    if cfg.method == "dcdnet":
        weights = cfg.weights
        if weights is None and BAG_WEIGHTS.is_file():
            weights = str(BAG_WEIGHTS)
        elif weights is None:
            warnings.append(
                "no bag-trained DCDNet-Att weights are installed; using the ModelNet40 ones"
            )
        return get_method("dcdnet", weights=weights)
    if cfg.method != "icp":
        raise BagregError(f"locate --method {cfg.method!r}: choose icp, ransac, fgr or dcdnet")
    return None


def _raw_sample(points: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """The finite points of a regular subsample of at most ~``RAW_POINTS`` of a frame, and a
    warning when non-finite ones were dropped. In a 640x480 frame with four sacks that leaves
    each sack ~7000, more than its final fit uses, and still ~5 per 1 cm voxel."""
    pts = np.asarray(points, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise BagregError(f"expected an (N, 3) cloud, got shape {pts.shape}")
    stride = max(1, len(pts) // RAW_POINTS)
    sample = pts[::stride]
    sample = sample[finite_rows(sample)]
    if stride > 1 and len(sample) < len(pts[::stride]):
        bad = len(pts[::stride]) - len(sample)
        return sample, [f"about {bad * stride} non-finite points were dropped"]
    return sample, []


def _context(
    cfg: LocateConfig,
    template: str,
    tmpl: Template,
    sample: np.ndarray,
    seg: SceneSegmentation,  # with a support plane
    voxel: float,
    warnings: list[str],
    depth_noise: float,
) -> FitContext:
    """What the fits of this frame share: the instances' full-resolution points, the free
    space seen (directions about a voxel wide at the scene's typical depth), the prepared
    template and the methods."""
    depth_cell = voxel / max(float(np.median(np.abs(sample[:, 2]))), 1e-3)
    sack = _sack_shape(template, tmpl)
    return FitContext(
        cfg=cfg,
        template=_prepared(template, tmpl.points),
        sack=sack if cfg.fit_shape else None,
        segmentation=seg,
        full=full_resolution(sample, seg, voxel),
        depth_index=DepthIndex(sample, depth_cell),
        coarse=COARSE_ICP,
        final=FINAL_ICP,
        initial=_initial_method(cfg, warnings),
        footprint=footprint_area(tmpl.points[:, :2]),
        height=float(np.ptp(tmpl.points[:, 2])),
        depth_noise=depth_noise,
    )


def _sack_shape(template: str, tmpl: Template) -> SackShape | None:
    """The sack shape of one of our sack templates or a parametric ``sack:LxWxH``; ``None``
    for a template file (a file may share a template's name)."""
    if template.startswith("sack:"):  # the parametric sack at a size of the user's
        from bagreg.app.templates import parse_template

        return parse_template(template).sack
    return get_template(tmpl.name) if template in TEMPLATES else None


class _Fits(NamedTuple):
    """The final fits of a frame's bags, and when each stage ended (``perf_counter``)."""

    finals: list[Candidate | Rejected]
    t_split: float
    t_coarse: float
    t_final: float


def _fit_bags(ctx: FitContext, run: Callable[[Callable, Iterable], Iterable]) -> _Fits:
    """Every instance split into bags, each bag's coarse and final fits; ``run`` maps a
    function over items (in order; on threads or not)."""
    n = len(ctx.segmentation.instances)
    split = list(run(lambda i: instance_jobs(ctx, i), range(n)))
    t_split = time.perf_counter()
    fitted, t_coarse = _fit_split(ctx, run, split)
    # second chance: an instance of several bags' area left whole (or in fewer parts) because
    # no seam showed between them (sacks pressed together, a far camera's blur), whose every
    # fit was rejected, is split all the same; its parts' fits replace it where one holds
    retry = [
        i
        for i, inst in enumerate(split)
        if ctx.cfg.split
        and all(isinstance(f.result, Rejected) for f in fitted if f.part.instance == i)
        and _area_ratio(ctx, i) >= ctx.cfg.split_ratio
    ]
    if retry:
        again = [instance_jobs(ctx, i, seam=False) for i in retry]
        again = [
            (i, inst)
            for i, inst in zip(retry, again, strict=True)
            if len(inst.jobs) > len(split[i].jobs)
        ]
        if again:
            fits, _ = _fit_split(ctx, run, [inst for _, inst in again], [i for i, _ in again])
            for i, _ in again:
                mine = [f for f in fits if f.part.instance == i]
                if any(isinstance(f.result, Candidate) for f in mine):
                    fitted = [f for f in fitted if f.part.instance != i] + mine
    # third: a fit rejected for its confidence alone whose points hold a second bag (one
    # beside it that the split did not tell apart) becomes two (``fitting.claim``)
    low = [k for k, f in enumerate(fitted) if getattr(f.result, "check", "") == "confidence"]
    pairs = dict(zip(low, run(lambda k: claim(ctx, fitted[k]), low), strict=True))
    finals: list[Candidate | Rejected] = []
    for k, f in enumerate(fitted):
        pair = pairs.get(k)
        finals += [f.result] if pair is None else list(pair)
    return _Fits(finals, t_split, t_coarse, time.perf_counter())


def _area_ratio(ctx: FitContext, i: int) -> float:
    """Instance ``i``'s footprint on the support plane over the template's."""
    pts = ctx.segmentation.instances[i].points
    xy = plane_coords(pts, ctx.segmentation.plane.normal)
    return footprint_area(xy) / max(ctx.footprint, 1e-9)


def _fit_split(
    ctx: FitContext,
    run: Callable[[Callable, Iterable], Iterable],
    split: list,
    ids: list[int] | None = None,
) -> tuple[list[Fitted], float]:
    """The coarse and final fits of the bags of split instances (``instance_jobs``; ``ids``:
    their instance numbers, ``0..`` by default), and when the coarse fits ended."""
    ids = list(range(len(split))) if ids is None else ids
    jobs = [job for inst in split for job in inst.jobs]
    fits = iter(list(run(lambda job: coarse_fit(ctx, job), jobs)))
    parts = []
    for i, inst in zip(ids, split, strict=True):
        parts += instance_parts(ctx, i, inst, [next(fits) for _ in inst.jobs])
    t_coarse = time.perf_counter()
    return list(run(lambda part: final_fit(ctx, part), parts)), t_coarse


def _fit_on_threads(ctx: FitContext) -> _Fits:
    """``_fit_bags`` on ``cfg.workers`` threads (Open3D's ICP and NumPy's array work run
    outside the GIL), in a fixed order; on one for DCDNet-Att (torch has its own threads)."""
    workers = 1 if ctx.cfg.method == "dcdnet" else max(1, ctx.cfg.workers)
    if workers == 1 or not ctx.segmentation.instances:
        return _fit_bags(ctx, map)
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(workers, thread_name_prefix="bagreg-locate") as pool:
        return _fit_bags(ctx, pool.map)


def locate(
    points: np.ndarray,
    template: str,
    T_base_camera: np.ndarray | None = None,
    cfg: LocateConfig | None = None,
    preprocess_cfg: PreprocessConfig | None = None,
    support: tuple[np.ndarray, float] | None = None,
) -> LocateResult:
    """Finds the bags of ``template`` in a camera-frame cloud ``(N, 3)`` (metres).
    ``support``: the plane the packages stand on, camera frame ``(normal, offset)``, where it
    is known already (a mixed pallet's, found with its cartons, whose tops are planes);
    otherwise, with ``cfg.support = "packages"``, chosen among the planes in view."""
    cfg = cfg or LocateConfig()
    from bagreg.app.templates import parse_templates

    specs = parse_templates(template)
    _check_sizes(points, specs)
    if cfg.floor_z is not None:
        return _located_without_depth_bias(
            points, template, T_base_camera, cfg, preprocess_cfg, support
        )
    if len(specs) > 1 or specs[0].kind == "box" or cfg.roi is not None:
        from bagreg.app.mixed import locate_packages  # cartons, mixed pallets, an ROI
        from bagreg.app.support import Roi

        roi = None if cfg.roi is None else Roi(*cfg.roi)
        return locate_packages(points, specs, T_base_camera, cfg, preprocess_cfg, roi)
    preprocess_cfg = preprocess_cfg or BAG_CELL
    t0 = time.perf_counter()
    tmpl = resolve_template(template)
    sample, warnings = _raw_sample(points)
    if cfg.support not in ("packages", "largest"):
        raise BagregError(f"locate support {cfg.support!r}: choose packages or largest")
    if not preprocess_cfg.plane.enabled:
        support = None
    elif support is None and cfg.support == "packages" and len(sample) >= 3:
        from bagreg.app.support import SACK_TOP_LOW, choose_support

        low = SACK_TOP_LOW if _sack_shape(template, tmpl) is not None else 1.0
        sp = choose_support(sample, [float(np.ptp(tmpl.points[:, 2]))], low=low)
        support = (sp.normal, sp.offset)
    seg = preprocess(sample, preprocess_cfg, given_plane=support)
    settings = {}
    if seg.plane is not None:
        cfg, settings = _noise_settings(cfg, sample, seg.plane.normal, seg.plane.offset)
    timing = {f"preprocess_{k}": v for k, v in seg.timings_ms.items()}
    warnings += seg.warnings
    if seg.plane is None:
        raise BagregError("locate needs the support plane (pallet/conveyor); it is disabled")
    t1 = time.perf_counter()
    noise = settings["depth_noise_m"]  # seg.plane is set: _noise_settings measured it
    ctx = _context(cfg, template, tmpl, sample, seg, preprocess_cfg.voxel.size, warnings, noise)
    t_inst = time.perf_counter()
    fits = _fit_on_threads(ctx)
    rejected = [f for f in fits.finals if isinstance(f, Rejected)]
    candidates = [f for f in fits.finals if not isinstance(f, Rejected)]
    located, twice = duplicates(candidates, 0.3 * np.sqrt(ctx.footprint))
    rejected += twice
    t2 = time.perf_counter()

    frame = "camera" if T_base_camera is None else "base"
    T_fc = np.eye(4) if T_base_camera is None else np.asarray(T_base_camera, np.float64)
    rejected = [
        r if r.T_frame_bag is None else r._replace(T_frame_bag=T_fc @ r.T_frame_bag)
        for r in rejected
    ]
    bags = [
        to_located(c, T_fc, tmpl.points, tmpl.symmetries, tmpl.name, cfg.tool_yaw_deg)
        for c in located
    ]
    bags = pick_order(bags, frame)
    if not bags:
        warnings.append(
            "no bag was located" + (f"; {len(rejected)} instance(s) rejected" if rejected else "")
        )
    timing["register_instances"] = (t_inst - t1) * 1000.0  # raw points, free space, template
    timing["register_split"] = (fits.t_split - t_inst) * 1000.0
    timing["register_coarse"] = (fits.t_coarse - fits.t_split) * 1000.0
    timing["register_final"] = (fits.t_final - fits.t_coarse) * 1000.0  # sack fits and checks
    timing["register"] = (t2 - t1) * 1000.0
    timing["total"] = (time.perf_counter() - t0) * 1000.0
    return LocateResult(frame, bags, rejected, timing, warnings, settings)


def _located_without_depth_bias(
    points: np.ndarray,
    template: str,
    T_base_camera: np.ndarray | None,
    cfg: LocateConfig,
    preprocess_cfg: PreprocessConfig | None,
    support: tuple[np.ndarray, float] | None,
) -> LocateResult:
    """``locate`` on the frame with its depth offset, measured on the floor at
    ``cfg.floor_z``, removed (``app.depth_bias``); the measurement in the settings."""
    from dataclasses import replace

    from bagreg.app.depth_bias import corrected_frame

    t0 = time.perf_counter()
    pts = np.asarray(points, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise BagregError(f"expected an (N, 3) cloud, got shape {pts.shape}")
    pts, bias, warnings = corrected_frame(pts, T_base_camera, float(cfg.floor_z))
    ms = (time.perf_counter() - t0) * 1000.0
    res = locate(pts, template, T_base_camera, replace(cfg, floor_z=None), preprocess_cfg, support)
    timing = {"depth_bias": ms, **res.timing_ms}
    timing["total"] = timing.get("total", 0.0) + ms
    settings = {**(res.settings or {}), "depth_bias": bias.as_dict(float(cfg.floor_z))}
    return res._replace(timing_ms=timing, warnings=warnings + res.warnings, settings=settings)


def _check_sizes(points: np.ndarray, specs: list) -> None:
    """A template larger than everything the frame shows (its shorter side longer than the
    frame's widest extent) is a wrong template or wrong units: refused, not searched for."""
    pts = np.asarray(points, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        return  # the paths refuse the shape with their own message
    pts = pts[:: max(1, len(pts) // 20000)]
    pts = pts[finite_rows(pts)]
    if len(pts) < 3:
        return
    extent = float(np.ptp(pts[:, :2], axis=0).max())
    for s in specs:
        if min(s.length, s.width) > extent:
            raise BagregError(
                f"template {s.name} ({s.length:g} x {s.width:g} m) is larger than the whole "
                f"frame ({extent:.2f} m across): check the template and its units (metres)"
            )


def _noise_settings(
    cfg: LocateConfig, sample: np.ndarray, normal: np.ndarray, offset: float
) -> tuple[LocateConfig, dict]:
    """``cfg`` with the inlier distance of its checks widened to ``NOISE_INLIERS`` times the
    depth noise measured on the support plane (never below the configured one), and the
    settings echoed in the result: the support plane, the noise and the distance used."""
    from dataclasses import replace

    from bagreg.app.support import NOISE_INLIERS, plane_noise

    noise = plane_noise(sample, normal, offset)
    used = max(cfg.inlier_distance, NOISE_INLIERS * noise)
    settings = {
        "support_plane": {"normal_camera": np.asarray(normal).tolist(), "offset_camera": offset},
        "depth_noise_m": noise,
        "inlier_distance_m": used,
    }
    return replace(cfg, inlier_distance=used), settings


#: the templates and region of interest of ``warm_up_cartons``' pallet (``bm_cartons``')
WARM_UP_CARTONS = "box:0.4x0.3x0.2,box:0.6x0.4x0.25"
WARM_UP_ROI = (-0.02, 1.75, -0.02, 1.45)


def warm_up_cartons() -> int:
    """Locates the cartons of one synthetic pallet (``data.carton_pallet``, seed 0): the first
    call after an install compiles the carton search's kernels (``app.kernels``, about 45 s)
    into Numba's cache, and later processes load them (about a second) before their first
    frame instead of during it. Returns how many of its cartons were located."""
    from bagreg.data.carton_pallet import render
    from bagreg.io import depth_to_points

    scene = render(0)
    points = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    res = locate(points, WARM_UP_CARTONS, scene.T_base_camera, LocateConfig(roi=WARM_UP_ROI))
    return len(res.bags)
