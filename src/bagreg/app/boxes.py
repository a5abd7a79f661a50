"""Cartons in a camera frame: support plane, footprint search, and each carton's 3D pose.

``find_cartons`` is the box templates' path through ``locate``: the ROI's points, the support
plane under the packages (``support.choose_support``), the points in the support plane's
frame, the multi-instance footprint search (``instances_search.search``), then for each
carton found its top face's plane fitted to its points (the tilt the height map does not
resolve) and ``T_camera_bag`` with the template frame's origin at the centre of its bottom.
The acceptance checks (confidence, coverage, free space) are ``locate``'s, on each carton's
points and pose.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from bagreg.app import instances_search, kernels
from bagreg.app.footprints import DIP, Candidate, Footprint, HeightMap, view_of
from bagreg.app.instances_search import SearchResult, search
from bagreg.app.support import SupportPlane, choose_support, mad_sigma
from bagreg.app.templates import TemplateSpec
from bagreg.geometry import inverse, make_transform

#: a carton's points are those within this of its footprint (its rounded edges, sides)
POINT_MARGIN = 0.01
#: the frame's points are binned by x this wide (metres, at least) to find those a carton's
#: footprint can hold
X_BIN = 0.01
#: a carton's top within this (metres) of a nearer support plane's height lies in it
#: (``_held``)
COPLANAR_TOP = 0.02
#: a carton of a farther plane's search with a nearer plane in view (a deck) beside two of
#: its sides, in the strips from ``DECK_GAP`` to ``DECK_REACH`` beyond them
#: (metres) along their middle half, ``DECK_CELLS`` cells or more of each within
#: ``COPLANAR_TOP`` of that plane's height, stands inside the deck's area: not on the
#: farther plane (``_held``)
DECK_GAP, DECK_REACH, DECK_CELLS = 0.02, 0.3, 20
#: a carton whose bottom reaches further below the plane it stands on than this (metres),
#: or this many times the depth noise measured on it, is rejected ("sunk"): the 0.25 m
#: template of a 0.40 x 0.30 footprint on a 0.20 m carton of that footprint, its top on the
#: carton's top, reached 47 mm below the deck (stereo mixed scene 27041, from 2.6 m)
SUNK, SUNK_NOISE = 0.02, 3.0
#: its top's plane is fitted on its points within the footprint shrunk by this: past the
#: frame's edge pixels (fattened gaps, flying pixels), into the last few millimetres of a
#: rounded edge. Before session 33 3 cm, which left a 0.25 x 0.18 top 0.19 x 0.12 to fit:
#: half the points, two thirds of the lever arm (stereo cartons 2.6 m and more from the
#: camera tilted 1.1-1.7 deg rms by their noise, 0.8-1.4 deg with this; used 43000)
PLANE_MARGIN = 0.015
#: ... and on those of them within this many times the depth noise on its top (measured
#: on them; at least ``DIP``) of its plane: +-8 mm kept 60% of a stereo top 2.8 m away
PLANE_BAND_NOISE = 2.0
#: how far in from its sides a carton's top face is flat: cardboard edges are rounded over
#: their last 8-20 mm (the real frame of issue #15), so free space is judged inside this
ROUNDED_EDGE = 0.02
#: points of a carton its checks look at (a regular subsample; ~6 mm apart on a 0.4 x 0.3 top)
CHECK_POINTS = 3000


class FoundCarton(NamedTuple):
    """A carton the search found.

    Attributes:
        spec: index of its template in the list searched.
        T_camera_bag: ``(4, 4)`` its pose (template frame: origin at its bottom's centre).
        candidate: the footprint search's result (support frame).
        points: ``(K, 3)`` camera-frame points of it (for the fit's checks).
    """

    spec: int
    T_camera_bag: np.ndarray
    candidate: Candidate
    points: np.ndarray


class CartonSearch(NamedTuple):
    """``find_cartons``' result: the cartons (best score first), the support plane, how many
    coarse candidates were considered, and ``claimed``, ``(N,)`` bool over the points: those
    in a carton's footprint grown by ``POINT_MARGIN``, whatever their height."""

    cartons: list[FoundCarton]
    support: SupportPlane
    considered: int
    claimed: np.ndarray


def footprint_of(spec: TemplateSpec) -> Footprint:
    """A box template's footprint for the search (a half turn, or a quarter when square)."""
    return Footprint(spec.length, spec.width, spec.height, 360.0 / len(spec.symmetries))


def _pose(c: Candidate, fp: Footprint, top: np.ndarray, T_cs: np.ndarray) -> np.ndarray:
    """``T_camera_bag`` of a candidate: its top's plane fitted to its points near the top
    (of support-frame points ``top`` ``(N, 3)``, those in its footprint), x along its yaw,
    the origin a carton height below the top."""
    n = np.array([0.0, 0.0, 1.0])
    z_at = c.z_top
    r = top[:, 2] - c.top_height(top[:, :2])
    near = r[np.abs(r) <= 3 * DIP]  # the noise: the heights' within 3 ``DIP`` of the plane
    noise = mad_sigma(near) if len(near) else 0.0
    top = top[np.abs(r) <= max(DIP, PLANE_BAND_NOISE * noise)]
    if len(top) >= 30:
        centre = top.mean(axis=0)
        # the normal: the scatter's axis of least spread (its 3 x 3 eigenproblem: 4x faster
        # than the SVD of the points themselves)
        d = top - centre
        m = np.linalg.eigh(d.T @ d)[1][:, 0]
        m = m if m[2] > 0 else -m
        if m[2] > np.cos(np.radians(20)):  # a top tilted more than that is no resting carton
            n = m
            # the plane's height over the footprint's centre
            z_at = centre[2] - (n[0] * (c.x - centre[0]) + n[1] * (c.y - centre[1])) / n[2]
    x = np.array([np.cos(c.yaw), np.sin(c.yaw), 0.0])
    x -= (x @ n) * n
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(n, x), n], axis=1)
    origin = np.array([c.x, c.y, z_at]) - fp.height * n
    return T_cs @ make_transform(R, origin)


def find_cartons(
    points: np.ndarray,
    specs: list[TemplateSpec],
    support: SupportPlane | None = None,
    frame: np.ndarray | None = None,
) -> CartonSearch:
    """The cartons of the box ``specs`` among camera-frame ``points`` ``(N, 3)`` (finite; the
    ROI's points when one is set), best first. ``support``: the plane they stand on (chosen
    among the parallel planes in view when not given). ``frame``: all the frame's points,
    whose rays tell the camera's view (``footprints.view_of``): a carton cut by its border
    is then fitted on its part in view. Without it everything is taken as in view (the
    points may be an ROI's, whose rays end at the ROI, not at the frame's border)."""
    fps = [footprint_of(s) for s in specs]
    if support is None:
        support = choose_support(points, [s.height for s in specs], flat_tops=True)
    from bagreg.app.support import support_noise

    def search_on(support: SupportPlane) -> tuple:
        T_cs = support.T_camera_support()
        T_sc = inverse(T_cs)
        pts_s = points @ T_sc[:3, :3].T + T_sc[:3, 3]
        view = None if frame is None else view_of(frame, T_cs)
        instances_search._trace("support", T_cs)
        res = search(pts_s, fps, noise=support_noise(points, support), view=view)
        return support, T_cs, pts_s, res

    # where farther planes could hold the packages as well, the one on which the search
    # finds the most cartons does (of as many, the nearest; ``_held``)
    tried = [search_on(sp) for sp in (support, *support.rivals)]
    support, T_cs, pts_s, res = max(tried, key=lambda t: _held(t[0], t[3], tried, fps))
    instances_search._trace("chosen", T_cs)
    found = []
    claimed = np.zeros(len(points), dtype=bool)
    # each carton looks only at the points in its x range (13 cartons' footprint tests over
    # all of a frame's points took ~100 ms): the points sorted once by x in bins (int16
    # keys, which NumPy's stable sort sorts by radix: 5x faster than sorting the x)
    x0 = float(pts_s[:, 0].min()) if len(pts_s) else 0.0
    span = float(pts_s[:, 0].max()) - x0 if len(pts_s) else 0.0
    x_bin = max(X_BIN, span / 32000)

    def key(x: np.ndarray) -> np.ndarray:
        return np.floor((x - x0) / x_bin)

    by_x = np.argsort(key(pts_s[:, 0]).astype(np.int16), kind="stable")
    keys = key(pts_s[by_x, 0])
    for c in res.found:
        fp = fps[c.template]
        reach = np.hypot(fp.length / 2 + POINT_MARGIN, fp.width / 2 + POINT_MARGIN) + 1e-6
        lo = int(np.searchsorted(keys, key(np.array(c.x - reach)), side="left"))
        hi = int(np.searchsorted(keys, key(np.array(c.x + reach)), side="right"))
        # its points (in its footprint grown by ``POINT_MARGIN``: claimed), those not of
        # the plane it stands on, and those of its top (in the footprint less
        # ``PLANE_MARGIN``), in the points' order
        margins = (POINT_MARGIN, -PLANE_MARGIN)  # as ``Candidate.contains``
        halves = np.array(
            [[fp.length / 2 + m for m in margins], [fp.width / 2 + m for m in margins]]
        )
        pose = np.array([c.x, c.y, np.cos(c.yaw), np.sin(c.yaw)])
        z_min = c.z_top - fp.height + 0.5 * DIP
        claim, near, inside = kernels.carton_points(pts_s, by_x[lo:hi], pose, halves, z_min)
        claimed[claim] = True
        near, inside = np.sort(near), np.sort(inside)
        T = _pose(c, fp, pts_s[inside], T_cs)
        found.append(FoundCarton(c.template, T, c, points[near]))
    return CartonSearch(found, support, res.considered, claimed)


def _deck_around(c: Candidate, fp: Footprint, hm: HeightMap, level: float) -> bool:
    """Whether the height map ``hm`` shows the plane at height ``level`` beside two sides of
    carton ``c`` (``DECK_GAP``, ``DECK_REACH``, ``DECK_CELLS``)."""
    axes = np.array([[np.cos(c.yaw), np.sin(c.yaw)], [-np.sin(c.yaw), np.cos(c.yaw)]])
    out = np.arange(DECK_GAP, DECK_REACH, hm.cell)
    rows, cols = hm.height.shape
    seen = []
    for a, (half, across) in enumerate(
        ((fp.length / 2, fp.width / 2), (fp.width / 2, fp.length / 2))
    ):
        along = np.arange(-across / 2, across / 2, hm.cell)
        d, t = (g.ravel() for g in np.meshgrid(half + out, along))
        for sign in (1.0, -1.0):
            xy = np.array([c.x, c.y]) + np.outer(sign * d, axes[a]) + np.outer(t, axes[1 - a])
            ij = hm.cell_of(xy)
            ok = (ij[:, 0] >= 0) & (ij[:, 0] < rows) & (ij[:, 1] >= 0) & (ij[:, 1] < cols)
            h = hm.height[ij[ok, 0], ij[ok, 1]]
            with np.errstate(invalid="ignore"):
                seen.append(int((np.abs(h - level) <= COPLANAR_TOP).sum()) >= DECK_CELLS)
    return sum(seen) >= 2


def _held(plane: SupportPlane, res: SearchResult, tried: list[tuple], fps: list[Footprint]) -> int:
    """The cartons a support plane's search (``res``) found that count for it against the
    other planes ``tried`` (``(plane, _, _, result)``), ``fps`` the templates' footprints: all
    but those that lie in a nearer plane holding cartons itself (``COPLANAR_TOP``), by their
    top (a carton of its bottom layer) or by their bottom (one of a higher layer), and those
    standing inside a nearer plane's area (``_deck_around``: a carton on the floor cannot
    stand inside the pallet's deck; a sugar sack's flat top 0.23 m over the floor held two
    0.20 m "cartons" of the floor, against none on the deck, whose cartons were cut by the
    frame's border, and both were reported: held-out stereo mixed scene 49048, traced after
    its run).

    From the floor, a pallet's deck as high as a carton (0.147 m under 0.15 m cartons) shows
    its bare strips beside them as cartons of the floor: 11 cartons on the floor against the
    deck's 8, and three of them were the deck (stereo mixed scene 27019). Such a strip is the
    nearer plane as much as a carton top; a carton of a lower layer seen beside an upper one
    is too, and is then not reported (a miss, where the strip was a wrong pose). And the
    deck's own cartons, seen from the floor, stand one carton high on cartons out of sight,
    their bottoms in the deck: they are the deck's. A mixed pallet's deck 0.13 m over the
    floor held its five cartons; the floor's search found four of them so (0.15 m cartons
    as a second layer) and two wrong ones, a 0.20 m carton on the floor where a sack lies on
    the deck and a 0.15 m one over the deck's 0.20 m carton, and was chosen (held-out
    structured-light mixed scene 33015)."""
    # the nearer planes' heights over this one, and whether each one's search found cartons
    above = [
        (plane.offset - q.offset, bool(r.found))
        for q, _, _, r in tried
        if q.offset < plane.offset - COPLANAR_TOP
    ]
    nearer = [h for h, holds in above if holds]
    decks = [h for h, _ in above]

    def in_nearer(c: Candidate) -> bool:
        bottom = c.z_top - fps[c.template].height
        z = c.z_top if c.layer == 1 else bottom
        if any(abs(z - h) <= COPLANAR_TOP for h in nearer):
            return True
        return any(
            _deck_around(c, fps[c.template], res.height_map, h)
            for h in decks
            if h > bottom + COPLANAR_TOP
        )

    return sum(1 for c in res.found if not in_nearer(c))


class CartonCheck(NamedTuple):
    """The checks of a carton's fit, as ``locate`` makes them for every package.

    Attributes:
        confidence: fraction of its points within ``inlier_distance`` of the template.
        rmse: of those inliers, metres.
        coverage: fraction of the template with an observed point within twice that.
        free_space: fraction of its upper part in front of what the camera saw behind it.
        in_view: fraction of its upper part along directions the camera saw.
        check, reason: the first check it failed (``""`` when it passed all).
    """

    confidence: float
    rmse: float
    coverage: float
    free_space: float
    in_view: float
    check: str = ""
    reason: str = ""


class FreeSpace(Protocol):
    def free_space(self, points: np.ndarray, margin: float) -> tuple[float, float]: ...


class TemplateParts(NamedTuple):
    """What ``check_carton`` reads of a box template, made once per template
    (``template_parts``): its bottom face's points, and its top face's less its rounded
    edges (all of the top where that leaves fewer than 10)."""

    bottom: np.ndarray
    upper: np.ndarray


def template_parts(spec: TemplateSpec) -> TemplateParts:
    z = spec.points[:, 2]
    bottom = spec.points[z <= z.min() + 1e-6]
    upper = spec.points[z >= z.max() - 1e-6]
    inner = (np.abs(upper[:, 0]) <= spec.length / 2 - ROUNDED_EDGE) & (
        np.abs(upper[:, 1]) <= spec.width / 2 - ROUNDED_EDGE
    )
    upper = upper[inner] if inner.sum() >= 10 else upper
    return TemplateParts(bottom, upper)


def check_carton(
    carton: FoundCarton,
    spec: TemplateSpec,
    depth_index: FreeSpace,
    limits: CartonLimits,
    support: SupportPlane | None = None,
    noise: float = 0.0,
    parts: TemplateParts | None = None,
) -> CartonCheck:
    """``locate``'s acceptance checks on one carton found by the search. ``support``: the
    plane it stands on (in view), which its bottom may not reach far below (``SUNK``;
    ``noise``: the depth noise measured on it). ``parts``: ``template_parts(spec)``, made
    here when not given (once per template for a frame's cartons)."""
    parts = template_parts(spec) if parts is None else parts
    if support is not None:
        bottom = parts.bottom
        T = carton.T_camera_bag
        sunk = -float(support.signed_distance(bottom @ T[:3, :3].T + T[:3, 3]).min())
        if sunk > max(SUNK, SUNK_NOISE * noise):
            return CartonCheck(
                0.0,
                float("inf"),
                0.0,
                0.0,
                0.0,
                "sunk",
                f"at the fitted pose the carton reaches {sunk * 1000:.0f} mm below the plane it "
                "stands on (a taller size fitted to a lower carton's top)",
            )
    T_bag_camera = inverse(carton.T_camera_bag)
    obs = carton.points
    if len(obs) > CHECK_POINTS:  # a regular subsample: the checks are fractions
        obs = obs[:: len(obs) // CHECK_POINTS + 1]
    obs = obs @ T_bag_camera[:3, :3].T + T_bag_camera[:3, 3]
    if len(obs) < 3:
        return CartonCheck(0.0, float("inf"), 0.0, 0.0, 0.0, "confidence", "no points")
    # each point's distance to the template where within the inlier distance (``inf``
    # beyond), and the template's points within twice that of an observed one
    d = kernels.nearest_within(spec.points, obs, limits.inlier_distance)
    inl = np.isfinite(d)
    conf = float(inl.mean())
    rmse = float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else float("inf")
    dcov = kernels.nearest_within(obs, spec.points, 2 * limits.inlier_distance)
    coverage = float(np.isfinite(dcov).mean())
    # free space is judged on the top face only, less its rounded edges: a carton's walls,
    # seen edge-on from above, are where depth cameras drop out (shadows, grazing angles),
    # and there the camera sees the deck through them; and rays over a rounded edge's far
    # side, seen obliquely, pass over the carton to the deck
    T = carton.T_camera_bag
    hidden, seen = depth_index.free_space(
        parts.upper @ T[:3, :3].T + T[:3, 3], limits.free_space_margin
    )
    out = CartonCheck(conf, rmse, coverage, hidden, seen)
    if coverage < limits.min_coverage:
        return out._replace(
            check="coverage",
            reason=f"it covers only {coverage:.0%} of the template (a fragment, or mostly hidden)",
        )
    if seen < limits.min_in_view:
        return out._replace(
            check="in_view",
            reason=f"at the fitted pose only {seen:.0%} of the carton lies in the camera's view",
        )
    if hidden > limits.max_free_space:
        return out._replace(
            check="free_space",
            reason=f"at the fitted pose {hidden:.0%} of the carton would lie in front of "
            "surfaces the camera saw through it",
        )
    if conf < limits.min_confidence:
        return out._replace(
            check="confidence",
            reason=f"only {conf:.0%} of its points lie within "
            f"{limits.inlier_distance * 1000:.0f} mm of the template",
        )
    return out


class CartonLimits(NamedTuple):
    """The thresholds of ``check_carton`` (``locate``'s ``LocateConfig`` values)."""

    inlier_distance: float = 0.01
    min_confidence: float = 0.6
    min_coverage: float = 0.3
    max_free_space: float = 0.12
    min_in_view: float = 0.5
    free_space_margin: float = 0.03


class CartonsResult(NamedTuple):
    """``locate_cartons``' result, for ``locate`` to merge with its other packages.

    Attributes:
        bags: ``LocatedBag`` of each carton that passed the checks (result frame).
        rejected: ``Rejected`` of each that did not, with why.
        claimed: ``(N,)`` bool over the input points: those of the cartons found (whatever
            their checks said), so no other template is fitted to them.
        support: the support plane (camera frame).
        timing_ms: ``cartons_search`` and ``cartons_checks``.
        depth_noise: the depth noise measured on the support plane, metres.
        inlier_distance: the checks' inlier distance used (widened to that noise), metres.
    """

    bags: list
    rejected: list
    claimed: np.ndarray
    support: SupportPlane
    timing_ms: dict[str, float]
    depth_noise: float = 0.0
    inlier_distance: float = 0.01


def locate_cartons(
    points: np.ndarray,
    specs: list[TemplateSpec],
    T_frame_camera: np.ndarray,
    depth_index: FreeSpace,
    limits: CartonLimits,
    tool_yaw_deg: float,
    frame: np.ndarray | None = None,
) -> CartonsResult:
    """The cartons of box ``specs`` in camera-frame ``points`` ``(N, 3)`` as ``locate``
    reports packages: poses in the frame of ``T_frame_camera`` (of each carton's equivalent
    poses the one nearest the tool's yaw), grasps on the top face's centre, checks.
    ``frame``: all the frame's points (``find_cartons``)."""
    import time

    from bagreg.app.results import LocatedBag, Rejected
    from bagreg.app.templates import grasp, pose_nearest_tool

    t0 = time.perf_counter()
    res = find_cartons(points, specs, frame=frame)
    t1 = time.perf_counter()
    from bagreg.app.support import NOISE_INLIERS, support_noise

    # the checks' inlier distance widened to the depth noise seen on the support plane
    noise = support_noise(points, res.support)
    limits = limits._replace(inlier_distance=max(limits.inlier_distance, NOISE_INLIERS * noise))
    bags, rejected = [], []
    # a support inferred under the tops (the deck out of sight) says nothing of how low their
    # bottoms are
    in_view = res.support if res.support.inferred_from is None else None
    parts = {k: template_parts(specs[k]) for k in {c.spec for c in res.cartons}}
    for i, c in enumerate(res.cartons):
        spec = specs[c.spec]
        ch = check_carton(c, spec, depth_index, limits, in_view, noise, parts[c.spec])
        T = T_frame_camera @ c.T_camera_bag
        if ch.check:
            rejected.append(Rejected(i, len(c.points), ch.confidence, ch.reason, ch.check, T))
            continue
        T = pose_nearest_tool(T, spec, tool_yaw_deg)
        point, approach = grasp(T, spec)
        bags.append(
            LocatedBag(
                i,
                T,
                point,
                approach,
                ch.confidence,
                ch.rmse,
                len(c.points),
                spec.name,
                1.0,
                ch.coverage,
                ch.free_space,
                ch.in_view,
            )
        )
    t2 = time.perf_counter()
    timing = {"cartons_search": (t1 - t0) * 1000.0, "cartons_checks": (t2 - t1) * 1000.0}
    return CartonsResult(
        bags, rejected, res.claimed, res.support, timing, noise, limits.inlier_distance
    )
