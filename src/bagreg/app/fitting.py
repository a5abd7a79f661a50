"""The fits of one frame's bags, over a ``FitContext`` that they share.

Per instance: its observed points, split into the bags it seems to hold (``instance_jobs``);
per bag, a coarse fit of its hypotheses (``coarse_fit``: the initial poses of the plane and
the bag's axes, or a global method's pose); the points of touching bags shared out among
their coarse fits (``instance_parts``); per bag, the final fit and its checks
(``final_fit``: a sack's own surface model, or fine ICP for other templates); where a fit
fails only for its confidence, a second bag in its points (``claim``). Every ICP runs
through the ``RegistrationMethod`` interface on the template prepared once
(``PreparedTemplate``: its normals and KD-tree).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from bagreg.app.checks import CHECKS, DepthIndex, Measures, first_failure, measure
from bagreg.app.config import CLEAR_FIT, COARSE_POINTS, FIT_POINTS, SACK_FIT_POINTS, LocateConfig
from bagreg.app.instances import footprint_area, initial_poses, plane_coords, split_touching
from bagreg.app.instances_search import CUT_IN_VIEW
from bagreg.app.results import Candidate, Rejected
from bagreg.app.sack_fit import fit_sack
from bagreg.data.bags import SackShape
from bagreg.geometry import inverse
from bagreg.methods import PreparedTemplate, RegistrationMethod
from bagreg.preprocess.pipeline import SceneSegmentation


@dataclass(frozen=True)
class FitContext:
    """What the fits of one frame share."""

    cfg: LocateConfig
    #: the template: its points, KD-tree and ICP target (normals), built once per template
    template: PreparedTemplate
    #: the shape of a named sack template, whose final fit models its fill, sag and twist
    #: (``LocateConfig.fit_shape``); ``None``: the final fit is rigid ICP
    sack: SackShape | None
    #: the frame's instances and support plane
    segmentation: SceneSegmentation
    #: each instance's full-resolution points (``instances.full_resolution``)
    full: list[np.ndarray]
    #: the nearest depth the camera saw per direction, for the free-space check
    depth_index: DepthIndex
    #: ICP of the coarse fits, and of the final fits of templates that are not sacks
    coarse: RegistrationMethod
    final: RegistrationMethod
    #: a method whose pose starts the coarse fit in place of the plane/axes hypotheses
    #: (a global method, or DCDNet-Att from the first hypothesis); ``None`` for ICP alone
    initial: RegistrationMethod | None
    #: the template's footprint area (m^2) and height (m), for splitting instances
    footprint: float
    height: float
    #: the depth noise measured on the support plane (metres; the sack fit's dent scale)
    depth_noise: float


class BagJob(NamedTuple):
    """A coarse fit to make: one bag's observed points, the instance points its initial
    poses come from, and the seed of its subsample."""

    obs: np.ndarray
    prior_points: np.ndarray
    seed: int


class InstanceJobs(NamedTuple):
    """An instance's observed points (at most ``FIT_POINTS``) and a job per bag it holds."""

    obs: np.ndarray
    jobs: list[BagJob]


class Part(NamedTuple):
    """One bag to fit finally: its instance, its observed points and its coarse fit."""

    instance: int
    obs: np.ndarray
    T_bag_camera: np.ndarray


def _subsample(points: np.ndarray, n: int, seed: int) -> np.ndarray:
    """At most ``n`` of ``points``, drawn without replacement with ``seed``."""
    if len(points) <= n:
        return points
    return points[np.random.default_rng(seed).choice(len(points), n, replace=False)]


def instance_jobs(ctx: FitContext, i: int, seam: bool = True) -> InstanceJobs:
    """The observed points of instance ``i``, and a coarse-fit job per bag it seems to hold
    (``seam``: touching bags are split only where a seam shows, ``split_touching``)."""
    from scipy.spatial import cKDTree

    seg = ctx.segmentation
    inst = seg.instances[i]
    full = ctx.full
    obs = full[i] if i < len(full) and len(full[i]) >= len(inst.points) else inst.points
    obs = _subsample(obs, FIT_POINTS, i)  # ICP cost grows with the points; 8000 is plenty
    masks = [np.ones(len(inst.points), dtype=bool)]
    if ctx.cfg.split:
        masks = split_touching(
            inst.points,
            seg.plane.normal,
            seg.plane.offset,
            ctx.footprint,
            ctx.height,
            ctx.cfg.split_ratio,
            i,
            seam,
        )
    if len(masks) == 1:
        return InstanceJobs(obs, [BagJob(obs, inst.points, i)])
    _, near = cKDTree(inst.points).query(obs)  # the masks are over the instance's points
    jobs = [BagJob(obs[m[near]], inst.points[m], 100 * i + j) for j, m in enumerate(masks)]
    return InstanceJobs(obs, [job for job in jobs if len(job.obs) >= 3])


def coarse_fit(ctx: FitContext, job: BagJob) -> np.ndarray:
    """``T_bag_camera``: the best of the hypotheses for one bag, fitted on a subsample."""
    tmpl = ctx.template
    inits = [
        inverse(g)
        for g in initial_poses(job.prior_points, ctx.segmentation.plane.normal, tmpl.points)
    ]
    if ctx.initial is not None:
        init = inits[0] if ctx.cfg.method == "dcdnet" else None
        inits = [ctx.initial.register(job.obs, tmpl, init=init).T_template_source]
    sub = _subsample(job.obs, COARSE_POINTS, job.seed)
    coarse, scores = [], []
    for init in inits:  # the major axis first: when it explains the bag, it is the one
        T = ctx.coarse.register(sub, tmpl, init=init).T_template_source
        d = tmpl.tree.query(sub @ T[:3, :3].T + T[:3, 3])[0]
        coarse.append(T)
        scores.append(float((d <= ctx.cfg.inlier_distance).mean()))
        if scores[-1] >= CLEAR_FIT:
            break
    return coarse[int(np.argmax(scores))]


def instance_parts(
    ctx: FitContext, i: int, split: InstanceJobs, fits: list[np.ndarray]
) -> list[Part]:
    """The bags of instance ``i`` from their coarse fits: of touching bags, every point goes
    to the bag whose fitted template explains it best (their final fits use those points)."""
    obs = split.obs
    if len(fits) == 1:
        return [Part(i, obs, fits[0])]
    tree = ctx.template.tree
    dist = np.stack([tree.query(obs @ T[:3, :3].T + T[:3, 3])[0] for T in fits])
    owner = dist.argmin(axis=0)
    return [Part(i, obs[owner == j], T) for j, T in enumerate(fits) if (owner == j).sum() >= 3]


class FinalPose(NamedTuple):
    """A bag's final ``T_bag_camera``, its fill, and its fitted shape: the template's points
    ``(M, 3)`` deformed as fitted (the template itself for a rigid fit) and their KD-tree."""

    T_bag_camera: np.ndarray
    fill: float
    shape_points: np.ndarray
    shape_tree: Any  # scipy.spatial.cKDTree


def final_pose(ctx: FitContext, part: Part) -> FinalPose:
    """The final fit of one bag: the sack's own surface model replaces the final ICP for a
    sack template (``sack_fit``'s docstring); other templates get fine ICP."""
    from scipy.spatial import cKDTree

    tmpl, T = ctx.template, part.T_bag_camera
    if ctx.sack is None:
        T = ctx.final.register(part.obs, tmpl, init=T).T_template_source
        return FinalPose(T, 1.0, tmpl.points, tmpl.tree)
    shape, plane = ctx.sack, ctx.segmentation.plane
    sub = _subsample(part.obs, SACK_FIT_POINTS, part.instance)
    support = None
    origin = -T[:3, :3].T @ T[:3, 3]  # the bag frame's origin, camera frame
    if ctx.cfg.rest_on_support and abs(plane.signed_distance(origin)) < 0.3 * shape.height:
        support = (plane.normal, plane.offset)  # bottom layer: on the pallet
    sf = fit_sack(sub, T, shape, support=support, depth_noise=ctx.depth_noise)
    deformed = sf.deformation().apply(shape, tmpl.points)
    return FinalPose(sf.T_bag_obs, sf.fill, deformed, cKDTree(deformed))


#: ``claim``'s two bags may share at most this fraction of the smaller footprint on the
#: support plane: touching sacks meet at their rims, while a wrong fit between two sacks of a
#: pile and a fit of the rest lie one over the other (plane scene 1033: two second-layer
#: sacks 14 cm apart, claimed as a fit 35 mm off and one 13 mm off, over each other)
MAX_CLAIM_OVERLAP = 0.2


def _feet(ctx: FitContext, T: np.ndarray) -> tuple[np.ndarray, float]:
    """The template's footprint at pose ``T_camera_bag``: its points on the support plane
    ``(M, 2)``, and twice their spacing (how near a point must lie to be on it)."""
    tmpl, normal = ctx.template.points, ctx.segmentation.plane.normal
    feet = plane_coords(tmpl @ T[:3, :3].T + T[:3, 3], normal)
    return feet, 2.0 * np.sqrt(ctx.footprint / len(tmpl))


def _overlap(ctx: FitContext, a: np.ndarray, b: np.ndarray) -> float:
    """The fraction of the smaller of two fitted bags' footprints (the template at each pose
    ``T_camera_bag``, on the support plane) that lies within the other's."""
    from scipy.spatial import cKDTree

    (fa, reach), (fb, _) = _feet(ctx, a), _feet(ctx, b)
    feet = (fa, fb)
    shared = [
        float((cKDTree(feet[1 - k]).query(feet[k], distance_upper_bound=reach)[0] <= reach).mean())
        for k in (0, 1)
    ]
    return max(shared)


def _under(ctx: FitContext, T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: which camera-frame ``points`` lie, on the support plane, on the
    footprint of the template at ``T_camera_bag``."""
    from scipy.spatial import cKDTree

    feet, reach = _feet(ctx, T)
    xy = plane_coords(points, ctx.segmentation.plane.normal)
    return cKDTree(feet).query(xy, distance_upper_bound=reach)[0] <= reach


class Fitted(NamedTuple):
    """One bag's final fit and its checks: the part fitted, its pose, the candidate or why
    not, and what the checks judged it by."""

    part: Part
    pose: FinalPose
    result: Candidate | Rejected
    measures: Measures


def final_fit(ctx: FitContext, part: Part) -> Fitted:
    """The final fit of one bag and its checks: a candidate, or why not (``checks``)."""
    pose = final_pose(ctx, part)
    m = measure(
        part.obs,
        pose.T_bag_camera,
        ctx.template.points,
        pose.shape_points,
        pose.shape_tree,
        ctx.segmentation.plane,
        ctx.depth_index,
        ctx.cfg.inlier_distance,
    )
    T_camera_bag = inverse(pose.T_bag_camera)
    failure = first_failure(m, ctx.cfg)
    if failure is not None:
        rejected = Rejected(
            part.instance, len(part.obs), m.confidence, failure.reason, failure.check, T_camera_bag
        )
        return Fitted(part, pose, rejected, m)
    candidate = Candidate(
        part.instance,
        T_camera_bag,
        m.confidence,
        m.rmse,
        len(part.obs),
        pose.fill,
        m.coverage,
        m.free_space,
        m.in_view,
    )
    return Fitted(part, pose, candidate, m)


#: ``claim``: the checks that a fit of the rest of a fit's points may fail and still explain
#: them: a bag mostly out of the camera's view, not seen enough to report
UNSEEN_CHECKS = frozenset({"in_view", "coverage"})
#: ... and the rest holds no bag where, on the support plane in cells of ``NO_BAG_CELL``
#: metres (or twice the points' spacing where wider: ``part.obs`` is a subsample, and cells
#: with gaps between them erode away), less than ``NO_BAG_AREA`` of a template's footprint is
#: left of it once eroded by ``NO_BAG_EROSION`` cells (what is narrower than ~5 cm: stretch
#: wrap round the load, seen edge-on, joined to the sack beside it; used stereo mixed scene
#: 40048, the sack fitted 3 mm off at confidence 0.58, 42% of its instance's points the four
#: films round the pallet; used stereo sack scene 43044, one rice sack and the wrap round it
#: 5-10 cm from its sides, 0.58). Until session 32 the rest had also to reach 20 cm beyond
#: the bag, for plane scene 1033, whose wrong fit straddling two sacks left strips read as
#: thin at 1 cm cells; at twice the spacing they are not (its test holds without it)
NO_BAG_CELL, NO_BAG_EROSION, NO_BAG_AREA = 0.01, 2, 0.1


def holds_no_bag(ctx: FitContext, points: np.ndarray, spacing: float = 0.0) -> bool:
    """Whether camera-frame ``points`` ``(N, 3)`` are too thin on the support plane to be
    any part of a bag seen enough to matter (``NO_BAG_AREA``): films and walls. ``spacing``:
    the points' typical distance apart on a surface facing the camera (metres)."""
    from scipy import ndimage

    cell = max(NO_BAG_CELL, 2.0 * spacing)
    xy = plane_coords(points, ctx.segmentation.plane.normal)
    ij = np.floor((xy - xy.min(axis=0)) / cell).astype(np.int64)
    occupied = np.zeros(tuple(ij.max(axis=0) + 1), dtype=bool)
    occupied[ij[:, 0], ij[:, 1]] = True
    core = ndimage.binary_erosion(occupied, iterations=NO_BAG_EROSION)
    return float(core.sum()) * cell**2 < NO_BAG_AREA * ctx.footprint


def claim(
    ctx: FitContext, fitted: Fitted
) -> tuple[Candidate] | tuple[Candidate, Candidate | Rejected] | None:
    """Two bags in place of a fit rejected for its confidence alone, where its points hold
    a second bag: the fit refitted on the points that lie on it (its inliers), and a fit of
    the rest from its own coarse fit. The first must pass every check; the second too, or
    fail only ``UNSEEN_CHECKS`` (it is then reported rejected: a bag mostly out of view);
    together they must explain at least ``min_confidence`` of the points, and each bag
    reported reports that joint fraction as its confidence. ``None`` otherwise. The first
    alone where the rest holds no bag (``holds_no_bag``: stretch wrap round the load joined
    to a sack at its edge). Where the rest's fit explains no bag, the rest less what lies on
    the first bag's footprint is fitted once more, for a bag cut by the image's border.

    Two sacks side by side, one cut by the image border, make an instance of less than
    ``split_ratio`` footprints, which is not split: the sack wholly in view is fitted right
    (1-2 mm) but only half the instance's points lie on it. (Where the one cut by the border
    was mostly out of view, its fit failed ``in_view`` and the sack wholly in view was lost
    with it until session 30: used sack scene 38003, a feed sack fitted 2 mm off, both
    sensors.)"""
    part, pose = fitted.part, fitted.pose
    T = pose.T_bag_camera
    d, _ = pose.shape_tree.query(part.obs @ T[:3, :3].T + T[:3, 3])
    on = d <= ctx.cfg.inlier_distance
    if on.sum() < 3 or (~on).sum() < 3:
        return None
    own = final_fit(ctx, Part(part.instance, part.obs[on], T)).result
    if not isinstance(own, Candidate):
        return None
    normal = ctx.segmentation.plane.normal
    # the points' spacing on the bag's top: its inliers over the area they cover
    spacing = float(np.sqrt(footprint_area(plane_coords(part.obs[on], normal)) / on.sum()))
    if holds_no_bag(ctx, part.obs[~on], spacing):
        return (own,)  # films round the load joined to the bag: it alone
    found = _second_bag(ctx, part, own, on)
    if found is None:
        # the rest less what lies on the first bag's footprint (its rounded edges and sides,
        # off the template by more than the inlier distance), for a bag cut by the image's
        # border: fitted to those points too, a sack 60% in view sank 4 cm and slid into
        # free space, and the sack wholly in view beside it was lost with it (used sack
        # scene 44008, both sensors). Only where the rest as it is explains no bag: those
        # points can hold such a bag's fit in place (sack scene 37). A trimmed rest that
        # holds no bag does not report the first alone (plane scene 1033: its first bag,
        # 46 mm off, was reported so)
        mine = on | _under(ctx, own.T_camera_bag, part.obs)
        if (~mine).sum() >= 3:
            found = _second_bag(ctx, part, own, mine, cut=True)
    return found


def _second_bag(
    ctx: FitContext, part: Part, own: Candidate, mine: np.ndarray, cut: bool = False
) -> tuple[Candidate, Candidate | Rejected] | None:
    """``claim``'s two bags: ``own`` (fitted on the points ``mine`` of ``part``) and a fit
    of the rest, or ``None`` where the rest's fit does not explain a bag (``cut``: or is not
    cut by the image's border, less than ``CUT_IN_VIEW`` of it in view)."""
    rest = part.obs[~mine]
    T_rest = coarse_fit(ctx, BagJob(rest, rest, 1000 + part.instance))
    other_fit = final_fit(ctx, Part(part.instance, rest, T_rest))
    other = other_fit.result
    if cut and other_fit.measures.in_view >= CUT_IN_VIEW:
        return None
    if isinstance(other, Candidate):
        T_other = other.T_camera_bag
    else:  # every check it fails one of a bag mostly out of view
        m = other_fit.measures
        failed = {f.check for f in (check(m, ctx.cfg) for check in CHECKS) if f is not None}
        if not failed <= UNSEEN_CHECKS:
            return None
        T_other = other.T_frame_bag  # (final_fit's: the camera frame, until locate reports it)
    joint = float(own.confidence * mine.sum() + other.confidence * len(rest)) / len(part.obs)
    if joint < ctx.cfg.min_confidence:
        return None
    if _overlap(ctx, own.T_camera_bag, T_other) > MAX_CLAIM_OVERLAP:
        return None
    if isinstance(other, Rejected):
        return own._replace(confidence=joint), other
    return own._replace(confidence=joint), other._replace(confidence=joint)
