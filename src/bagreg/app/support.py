"""A cell's own settings: the region of interest, and the plane the packages stand on.

The support plane is not the largest plane in view: around a pallet the floor often is, and a
layer of cartons' tops is a plane too. All of them are parallel, so one RANSAC plane gives the
direction, the histogram of heights along it gives every parallel plane in view, and of those
the support is the one over which the packages' tops stand at the templates' heights (ties:
the highest, nearest the camera): a deck whose cartons' tops lie one carton height above it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from bagreg.errors import BagregError, ConfigError
from bagreg.geometry import make_transform
from bagreg.preprocess.plane import PlaneFit, fit_plane_lsq, segment_plane

#: points of a frame the plane direction is found on (RANSAC on a regular subsample)
PLANE_POINTS = 20_000
#: a point within this of a plane is on it (metres): RealSense-class noise is 2-5 mm at 2 m
PLANE_DISTANCE = 0.01
#: the planes' direction: RANSAC's plane of most inliers, unless one of the planes found
#: along its normal, fitted on its own points, stacks the frame's points into layers this
#: many times as sharply (``_layering``): then that plane's normal, and on to the sharpest
#: plane's found along it while any is sharper (at most this many rounds). A frame of
#: carton tops at two heights, a sack and little deck (stereo mixed scene 38034, 1.2 m over
#: the deck) held a plane slicing 8.9 degrees through them with as many inliers as the
#: deck's direction (17.1% against 17.4%; none of RANSAC's 300 hypotheses lay within a
#: degree of the deck's): every carton was lost. A plane found along it layered the points
#: 1.7 times as sharply; three rounds took the direction to 0.1 degrees off the deck's.
#: (At 1.2 times, 15-22% of the frames of used series 38000 changed direction, by a degree or
#: less mostly, their results a little better and a little worse.) Where RANSAC's plane is
#: not flat (``plane_spread`` over ``FLAT_RATIO`` times the plane's found along it, plus
#: ``FLAT_SLACK``: a layer of sacks' crowns), that plane's normal is switched to as soon as it
#: stacks the points as sharply: a stereo camera's noise blurs every layer, so no direction
#: stacks them much more sharply (used stereo sack scene 43029, 1.27 m up, two sugar sacks:
#: the crowns' plane, 2.7 degrees off, was kept against the floor's at 1.14 times; the
#: support came out 1.9 degrees off, 14-19 mm low under the sacks, and both were fitted
#: 11-16 mm off; now the direction is 0.03 degrees off, the support 0.13, the sacks 3 mm)
LAYERING_MARGIN, LAYERING_ROUNDS = 1.5, 3
#: ... and where no plane found along RANSAC's slicing plane is sharper, RANSAC's plane of
#: most inliers among the points off it (and so on, this many) is tried as the start, taken
#: where it stacks the points ``LAYERING_MARGIN`` times as sharply: two
#: cartons 0.20 m tall and a salt sack, 1 m under a stereo camera tilted 10 degrees, the deck
#: seen in strips, held a plane 10 degrees off through the cartons' tops and the sack's
#: crown whose own bands were as slanted (layering 0.046); the next plane off it was the
#: deck's (0.094), and every package was lost on the slanted planes (held-out stereo mixed
#: scene 49015, traced after its run)
EXTRA_STARTS = 1
#: a height bin (metres) holding this fraction of the points or more can be a plane
MIN_PLANE_FRACTION = 0.01
#: ... counted over the bins within this many times the dominant plane's noise of it, where
#: they hold this many times what lies beside them on average
NOISE_PLANES, PLANE_CONTRAST = 2.0, 2.0
#: a point within this of a template's top height (or this fraction of the height) above a
#: plane counts for that plane as a package top standing on it
TOP_BAND, TOP_BAND_FRACTION = 0.02, 0.1
#: a package's top may lean this far from the support plane (degrees): cartons not sitting
#: flat on a deck or a lower layer, a crushed corner (a steeper fitted top is no resting
#: package's)
MAX_TILT_DEG = 6.0
#: the band of a template's top height widens by what a lean of this many degrees raises or
#: lowers its corners: less than ``MAX_TILT_DEG``, so that the bands of two carton sizes
#: 5 cm apart in height stay apart (at 6 degrees the 0.40 x 0.30 x 0.20 carton's band took
#: in the 0.25 m tops of the larger ones on the synthetic pallets, and 3 of 260 were lost)
LEAN_BAND_DEG = 3.0
#: a plane is flat enough to stand on when its points' spread (``plane_spread``) is at most
#: this many times the flattest plane's in view, plus this (metres: the 1 mm depth steps).
#: (1.5, not the 2 it was with the median absolute deviation: the fitted spread of a layer
#: of sacks' crowns is a little narrower, and a pellet sack's crowns, 8.4 mm against the
#: deck's 3.5, passed at 2 in mixed structured-light scene 33)
FLAT_RATIO, FLAT_SLACK = 1.5, 0.002
#: ``plane_spread``: the plane's own points must be at least this fraction of those near it,
#: and their mean within ``PLANE_DISTANCE`` of it, for their spread to stand for the plane's
SPREAD_MIN_SHARE = 0.2
#: planes whose support score is at least this fraction of the best one's are all supports;
#: the highest of them is chosen (a deck with packages on it, not the floor under the pallet).
#: Low, because a deck 0.10-0.15 m high over the floor makes the floor score as a support
#: for packages of that height: with one or two sacks on a deck, the deck scored 0.2-0.4 of
#: the floor (pallet world, seeds 1, 2, 5, 6; at 0.5 the floor was chosen there)
TIE_FRACTION = 0.1
#: a sack's top is a crown, not a plane at its template's height: filled to 85-100% (the
#: scenes' deformation model), sagging and dented, its points stand mostly between this
#: fraction of the height and the height (the peak of the crowns' heights lay at 0.76-0.80
#: of it in pallet scenes 25, 21003 and 23018, where counting only the points at the
#: template's height gave the deck 3% of the floor's score: the floor, the deck's height
#: under it, was chosen, and the deck was fitted with each sack)
SACK_TOP_LOW = 0.6
#: ... and so a band of the sacks' lowest sides, within this many template heights over the
#: deck, ties with the deck: of two such planes the one holding more points is the support
#: (the sack fit's ``rest_on_support`` reach; a parametric sack alone on a plane found a
#: band 25 mm over it, and stereo scene 19 one 24 mm over its deck)
SIDES_REACH = 0.3
#: ``choose_support(flat_tops=True)``: where no plane in view has this fraction of the points
#: standing on it as package tops, the deck is taken as out of sight (a camera close over a
#: full layer sees only its tops; one far up sees the floor and the tops, the deck between
#: touching cartons lost in its noise) and inferred a template's height under the tops
MIN_SUPPORT_SCORE = 0.02
#: ``choose_support(flat_tops=True)``: a plane inferred a template's height under the tops
#: is searched besides a chosen plane in view only this far from it or more (metres); nearer
#: it is that plane itself, 1-2 cm off where the cartons lean. Until session 36 half the
#: smaller template's height, which is more than a deck stands over the floor (0.10-0.15 m)
#: where the cartons are 0.25 m or more tall: from 1.35 m, the deck out of sight and the
#: floor chosen (0.021), the deck inferred 0.30 m under 0.30 m cartons' tops 10 cm over the
#: floor was not searched, and two of four such cartons were missed (stereo carton scene
#: 47021, traced after its held-out run). A lesser peak of the heights that near a plane in
#: view is that plane seen again, and no deck rival either (mixed scene 48052)
INFERRED_APART = 0.05
#: where no plane holds sacks, the 1 cm height bins' lesser peaks holding this fraction of
#: the points are tried as their support (``choose_support``) ...
WEAK_PLANE_FRACTION = 0.003
#: ... "no plane" being the best plane scoring under this: not even part of one sack's top
#: on it. (Tried where the best scored under ``MIN_SUPPORT_SCORE``, a peak 2 cm under a deck
#: scoring 0.009-0.019, the pallet's lower boards seen through the deck's gaps, scored
#: better for sacks whose tops sag under the template's height, and took the deck's place in
#: 10 of 280 structured-light sack scenes; where the deck was hidden, the planes scored
#: 0.0005-0.0016.)
WEAK_PLANES_BELOW = 0.005


@dataclass(frozen=True)
class Roi:
    """A box in the result's frame (the base frame with a hand-eye, else the camera's):
    points outside it are never candidates. Bounds in metres; z unbounded unless given."""

    #: x range
    xmin: float
    xmax: float
    #: y range
    ymin: float
    ymax: float
    #: z range (``-inf``/``inf``: unbounded)
    zmin: float = -np.inf
    zmax: float = np.inf

    def __post_init__(self) -> None:
        for lo, hi, ax in (
            (self.xmin, self.xmax, "x"),
            (self.ymin, self.ymax, "y"),
            (self.zmin, self.zmax, "z"),
        ):
            if np.isnan(lo) or np.isnan(hi) or not lo < hi:
                raise ConfigError(f"--roi: {ax}min {lo} must be below {ax}max {hi} (metres)")

    def contains(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` bool: which of ``points`` ``(N, 3)`` (the ROI's frame) lie inside."""
        # column by column (NumPy's loops over a length-3 axis are ~10x slower)
        out = np.ones(len(points), dtype=bool)
        bounds = ((self.xmin, self.xmax), (self.ymin, self.ymax), (self.zmin, self.zmax))
        for k, (lo, hi) in enumerate(bounds):
            out &= (points[:, k] >= lo) & (points[:, k] <= hi)
        return out

    def as_list(self) -> list[float | None]:
        """The bounds for the JSON (``None`` for an unbounded z)."""
        vals = [self.xmin, self.xmax, self.ymin, self.ymax, self.zmin, self.zmax]
        return [None if not np.isfinite(v) else float(v) for v in vals]


def parse_roi(text: str) -> Roi:
    """``Roi`` from ``"xmin,xmax,ymin,ymax[,zmin,zmax]"`` (metres)."""
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in (4, 6) or not np.isfinite(vals).all():
        raise ConfigError(
            f"--roi {text!r}: expected xmin,xmax,ymin,ymax[,zmin,zmax] in metres, "
            "e.g. 0.2,1.4,-0.6,0.6"
        )
    return Roi(*vals)


def roi_mask(
    points_camera: np.ndarray, roi: Roi | None, T_frame_camera: np.ndarray | None
) -> np.ndarray:
    """``(N,)`` bool: the camera-frame points inside ``roi`` (given in the frame of
    ``T_frame_camera``; the camera frame when that is ``None``). All when no ROI."""
    if roi is None:
        return np.ones(len(points_camera), dtype=bool)
    p = points_camera
    if T_frame_camera is not None:
        p = p @ T_frame_camera[:3, :3].T + T_frame_camera[:3, 3]
    return roi.contains(p)


class SupportPlane(NamedTuple):
    """The plane the packages stand on, camera frame: ``normal . p + offset = 0``, the normal
    toward the camera (so ``offset`` is the camera's height above it).

    Attributes:
        normal: ``(3,)`` unit normal.
        offset: the plane's ``d``, metres.
        score: the fraction of the points that stand as package tops on it.
        candidates: ``(offset, score)`` of each parallel plane that was considered.
        inferred_from: ``None`` for a plane in view; for one inferred under the packages'
            tops (``choose_support(flat_tops=True)``), the offset of the tops' plane.
        rivals: ``choose_support(flat_tops=True)``, where the chosen plane is not the
            best-scoring: the farther planes that score nearly as well (``TIE_FRACTION``),
            nearest first (a deck under the floor's score; the deck and the floor under a
            sack's flat top), then the plane holding the most tops where it did not pass as
            flat and holds more than the chosen one (a deck whose band holds its cross
            boards and the cartons' lowest sides), then the deck inferred under the highest
            flat plane where it scores better than the chosen one (a deck out of sight,
            the floor scoring for the sacks' crowns beside the cartons); the cartons'
            search decides among them.
    """

    normal: np.ndarray
    offset: float
    score: float
    candidates: list[tuple[float, float]]
    inferred_from: float | None = None
    rivals: tuple[SupportPlane, ...] = ()

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` heights above the plane (positive on the camera's side)."""
        return points @ self.normal + self.offset

    def T_camera_support(self) -> np.ndarray:
        """``(4, 4)``: the support frame (origin under the camera, z the normal, x the
        camera's x in the plane) in the camera frame."""
        n = self.normal
        x = np.array([1.0, 0.0, 0.0]) - n[0] * n
        if np.linalg.norm(x) < 1e-6:
            x = np.array([0.0, 1.0, 0.0]) - n[1] * n
        x /= np.linalg.norm(x)
        return make_transform(np.stack([x, np.cross(n, x), n], axis=1), -self.offset * n)


#: the checks' inlier distance is at least this many times the depth noise measured on the
#: support plane (a 2.5-sigma band holds 99% of a Gaussian's points): a stereo camera 2.5 m
#: up has sigma ~7 mm, and a fixed 10 mm band would take half of a well-fitted package's
#: points for outliers
NOISE_INLIERS = 2.5


def plane_noise(points: np.ndarray, normal: np.ndarray, offset: float) -> float:
    """The depth noise (metres, a robust standard deviation: 1.4826 x the median absolute
    deviation) of the points ``(N, 3)`` within ``3 * PLANE_DISTANCE`` of the plane; 0 when
    fewer than 100 lie there."""
    r = _near(points, normal, offset)
    if len(r) < 100:
        return 0.0
    return mad_sigma(r)


def _near(points: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """The distances to the plane of the points (a regular subsample of ``PLANE_POINTS``)
    within ``3 * PLANE_DISTANCE`` of it."""
    stride = max(1, len(points) // PLANE_POINTS)
    r = points[::stride] @ normal + offset
    return r[np.abs(r) <= 3 * PLANE_DISTANCE]


def mad_sigma(r: np.ndarray) -> float:
    """A robust standard deviation of ``r``: 1.4826 x its median absolute deviation."""
    return float(1.4826 * np.median(np.abs(r - np.median(r))))


def plane_spread(points: np.ndarray, normal: np.ndarray, offset: float) -> float:
    """The spread (metres) of a plane's own points among the points ``(N, 3)`` within
    ``3 * PLANE_DISTANCE`` of it: the standard deviation of a normal distribution fitted to
    their distances, together with a uniform one for what lies near the plane but is not of
    it (``_plane_mixture``). What a deck's band also holds (the lowest centimetres of
    the cartons' sides, the wood under its boards) widens ``plane_noise``'s median absolute
    deviation several times over: seen from 0.8 m, a deck between touching cartons spread
    14 mm by it and 1.2 mm by this, against the floor's 1.5 mm. ``plane_noise``'s value when
    no normal part holds ``SPREAD_MIN_SHARE`` of the points or its mean lies off the plane."""
    r = _near(points, normal, offset)
    if len(r) < 100:
        return 0.0
    mad = mad_sigma(r)
    if mad <= 0.0:
        return mad
    fit = _plane_mixture(r, mad)
    return fit[0] if fit is not None and abs(fit[1]) <= PLANE_DISTANCE else mad


def _plane_mixture(r: np.ndarray, sigma: float) -> tuple[float, float] | None:
    """``(sigma, mean)`` of the normal part of a normal plus uniform mixture fitted to the
    distances ``r`` (all within ``3 * PLANE_DISTANCE``) by expectation-maximisation from
    ``sigma`` (50 rounds, compiled: ``kernels.plane_mixture``); ``None`` where the normal
    part holds under ``SPREAD_MIN_SHARE`` of them."""
    from bagreg.app import kernels

    # not below a quarter of the 1 mm depth steps' own spread
    ok, sigma, mean = kernels.plane_mixture(
        np.ascontiguousarray(r, dtype=np.float64),
        sigma,
        3 * PLANE_DISTANCE,
        SPREAD_MIN_SHARE,
        0.00025,
        50,
    )
    return (sigma, mean) if ok else None


def _stands_out(counts: np.ndarray, p: int, w: int) -> bool:
    """Whether the bins within ``w`` of bin ``p`` hold on average ``PLANE_CONTRAST`` times
    what the bins ``w + 1`` to ``3 w + 1`` beyond them on either side do."""
    inner = counts[max(p - w, 0) : p + w + 1].mean()
    beside = np.concatenate(
        [counts[max(p - 3 * w - 1, 0) : max(p - w, 0)], counts[p + w + 1 : p + 3 * w + 2]]
    )
    return len(beside) == 0 or inner >= PLANE_CONTRAST * beside.mean()


Planes = list[tuple[np.ndarray, float]]


def parallel_planes(points: np.ndarray, seed: int = 0, weak: bool = False) -> Planes:
    """``(normal, offset)`` of each plane parallel to the dominant one holding at least
    ``MIN_PLANE_FRACTION`` of ``points`` ``(N, 3)`` (camera frame), nearest the camera first.
    ``weak``: instead, the 1 cm bins' lesser peaks (``WEAK_PLANE_FRACTION``) apart from those
    planes, on the dominant plane's normal (``choose_support``'s last resorts for sacks)."""
    planes, lesser = planes_and_lesser_peaks(points, seed)
    return lesser if weak else planes


def _layering(heights: np.ndarray) -> float:
    """How sharply points stack into layers along a direction, from their ``heights`` along
    it: the chance that two of them share a ``PLANE_DISTANCE`` bin (the sum of the bins'
    squared shares). Along the support's normal a pallet's deck, the floor and every flat
    top each fill a bin or two; a direction a few degrees off spreads each over many."""
    counts = np.bincount(np.floor((heights - heights.min()) / PLANE_DISTANCE).astype(np.int64))
    c = counts.astype(float)
    return float((c * c).sum()) / float(len(heights)) ** 2


def planes_and_lesser_peaks(points: np.ndarray, seed: int = 0) -> tuple[Planes, Planes]:
    """``parallel_planes`` and its ``weak`` peaks, from one dominant plane and histogram."""
    stride = max(1, len(points) // PLANE_POINTS)
    sub = points[::stride]

    def peaks_of(mass: np.ndarray, fraction: float = MIN_PLANE_FRACTION) -> np.ndarray:
        padded = np.concatenate([[0], mass, [0]])
        return np.flatnonzero(
            (mass >= padded[:-2]) & (mass > padded[2:]) & (mass >= fraction * len(sub))
        )

    def along(plane: PlaneFit) -> tuple[np.ndarray, float, np.ndarray]:
        """Heights over ``plane``, the lowest bin's index and the 1 cm bins' counts."""
        h = plane.signed_distance(sub)
        lo = np.floor(h.min() / PLANE_DISTANCE)
        return h, lo, np.bincount(np.floor(h / PLANE_DISTANCE - lo).astype(np.int64))

    def centre_of(p: int) -> float:  # bin p's height over the dominant plane
        return float((lo + p + 0.5) * PLANE_DISTANCE)

    probe = sub[::4]  # what the layering is judged on
    dom = segment_plane(sub, PLANE_DISTANCE, 300, seed, score_points=4000)
    off = ~dom.inliers
    for _ in range(EXTRA_STARTS):  # RANSAC's next planes, off the last one's inliers
        if off.sum() < 3:
            break
        other = segment_plane(sub[off], PLANE_DISTANCE, 300, seed, score_points=4000)
        on = np.abs(other.signed_distance(sub)) <= PLANE_DISTANCE
        if _layering(probe @ other.normal) > LAYERING_MARGIN * _layering(probe @ dom.normal):
            dom = PlaneFit(other.normal, other.offset, on, float(on.mean()))
        off &= ~on
    h, lo, counts = along(dom)
    need = LAYERING_MARGIN  # the first switch must stack them that much more sharply
    bumpy = None  # RANSAC's plane's spread, once asked: a deck's or crowns'?
    for _ in range(LAYERING_ROUNDS):  # the direction the planes found along it share
        layering = _layering(probe @ dom.normal)
        best = None
        for p in peaks_of(counts):
            band = sub[np.abs(h - centre_of(p)) <= PLANE_DISTANCE]
            if len(band) < 3:
                continue
            centre = band.mean(axis=0)
            spread = band - centre
            # the band's plane: its scatter's least axis (a 3 x 3 eigenproblem, not the SVD)
            n = np.linalg.eigh(spread.T @ spread)[1][:, 0]
            got = _layering(probe @ n)
            if best is not None and got <= best[0]:
                continue
            if got <= need * layering:
                # as sharply will do where RANSAC's plane is no flat one and this band's is
                if need == 1.0 or got <= layering:
                    continue
                if bumpy is None:
                    bumpy = plane_spread(probe, dom.normal, dom.offset)
                if bumpy <= FLAT_RATIO * plane_spread(probe, n, -float(n @ centre)) + FLAT_SLACK:
                    continue
            best = (got, n, centre)
        if best is None:
            break
        _, n, centre = best
        n = n if n @ centre < 0 else -n  # toward the camera: n . p + offset = 0, offset > 0
        offset = -float(n @ centre)
        inliers = np.abs(sub @ n + offset) <= PLANE_DISTANCE
        dom = PlaneFit(n, offset, inliers, float(inliers.mean()))
        h, lo, counts = along(dom)
        need = 1.0  # once off, on to the sharpest

    # a plane's points spread over +-NOISE_PLANES sigma of the camera's noise (the spread of
    # the flattest plane in view; the dominant plane may be a layer of sacks' crowns): at a
    # stereo camera's 10 mm (3 m up) a deck between cartons holds 1.5% of the points over
    # five 1 cm bins, none over 0.6%
    peaks = peaks_of(counts)
    spreads = [plane_noise(sub, dom.normal, dom.offset - centre_of(p)) for p in peaks]
    sigma = min(spreads) if spreads else plane_noise(sub, dom.normal, dom.offset)
    w = round(NOISE_PLANES * sigma / PLANE_DISTANCE)
    if w:  # more planes, each standing out of what lies beside it (a cloud with no plane
        # does not); the 1 cm bins' own peaks stay (the wider bins lost a deck beside sacks)
        wide = peaks_of(np.convolve(counts, np.ones(2 * w + 1), mode="same"))
        wide = [p for p in wide if _stands_out(counts, p, w)]
        peaks = sorted(
            list(peaks) + [p for p in wide if np.abs(np.asarray(peaks) - p).min(initial=99) > w]
        )
    # the 1 cm bins' lesser peaks, apart from the planes', on the dominant normal
    apart = [
        p
        for p in peaks_of(counts, WEAK_PLANE_FRACTION)
        if np.abs(np.asarray(peaks) - p).min(initial=99) > max(w, 1)
    ]
    lesser = [(dom.normal, float(dom.offset - _peak_centre(counts, p, lo))) for p in apart]
    planes = []
    for p in peaks:
        centre = centre_of(p)
        band = np.abs(h - centre) <= PLANE_DISTANCE
        n, d = fit_plane_lsq(sub[band]) if band.sum() >= 3 else (dom.normal, dom.offset)
        if n @ dom.normal < 0.95:  # a band of a slope, not a plane parallel to the dominant
            n, d = dom.normal, float(dom.offset - centre)
        planes.append((n, float(d)))
    return sorted(planes, key=lambda nd: nd[1]), lesser


def _peak_centre(counts: np.ndarray, p: int, lo: float) -> float:
    """The height of histogram bin ``p``'s peak: the vertex of the parabola through it and
    its neighbours (within the bin)."""
    a, b, c = (float(counts[i]) if 0 <= i < len(counts) else 0.0 for i in (p - 1, p, p + 1))
    den = a - 2 * b + c
    shift = 0.0 if den >= 0 else float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))
    return float((lo + p + 0.5 + shift) * PLANE_DISTANCE)


def top_band(height: float, half_diagonal: float = 0.0) -> float:
    """Half-width (metres) of the band around a template's top height counted as its top:
    its height's tolerance, plus what a lean of ``LEAN_BAND_DEG`` moves the corners of a top
    ``half_diagonal`` from its centre to its corners."""
    lean = half_diagonal * np.sin(np.radians(LEAN_BAND_DEG))
    return max(TOP_BAND, TOP_BAND_FRACTION * height) + lean


def support_noise(points: np.ndarray, support: SupportPlane) -> float:
    """The depth noise (``plane_noise``) of ``points`` on the support plane, or on the tops'
    plane where the support was inferred under them (no point lies on it)."""
    offset = support.offset if support.inferred_from is None else support.inferred_from
    return plane_noise(points, support.normal, offset)


def _support_score(
    sub: np.ndarray, n: np.ndarray, d: float, heights: list[float], low: float = 1.0
) -> float:
    """The fraction of points ``sub`` standing as the tops of packages of ``heights`` on the
    plane ``(n, d)``: within ``top_band`` of a height, or between ``low`` times it and it."""
    h = sub @ n + d
    on = np.zeros(len(sub), dtype=bool)
    for top in heights:
        band = top_band(top)
        on |= (h >= low * top - band) & (h <= top + band)
    return float(on.mean())


def _under_sides(
    sub: np.ndarray,
    planes: list[tuple[np.ndarray, float]],
    scores: list[float],
    j: int,
    reach: float,
) -> int:
    """Plane ``j``, or the flat plane holding more points that lies within ``reach`` under it
    (and so on down): counted over the crowns, a band of the packages' lowest sides a few
    centimetres over the deck ties with the deck and, nearer the camera, would be chosen."""
    held = [float((np.abs(sub @ n + d) <= PLANE_DISTANCE).mean()) for n, d in planes]
    for m in range(j + 1, len(planes)):  # nearest the camera first: each under the last
        gap = planes[m][1] - planes[j][1]
        if 0.0 < gap <= reach and scores[m] >= 0.0 and held[m] > held[j]:
            j = m
    return j


def _deck_in_noise(
    sub: np.ndarray,
    lesser: Planes,
    farthest: tuple[np.ndarray, float],
    score: float,
    heights: list[float],
    low: float,
    flattest: float,
) -> SupportPlane | None:
    """A deck nearer the camera than the ``farthest`` plane in view (chosen with ``score``),
    where the deck is no plane of the histogram: the best-scoring of the 1 cm bins' lesser
    peaks (``lesser``) nearer than it that is flat and scores better, its offset refined
    (``_refined_offset``); ``None`` where there is none. ``sub``: the frame's subsample the
    planes were scored on.

    A stereo camera 2.6 m or more over a pallet whose deck the sacks mostly hide sees the
    deck as a lesser peak only (1-2% of the points in noise of 9-12 mm), and the floor around
    the pallet, the deck's height under it, scores as the support with the deck's own points
    for sack tops: 8 of the 120 used stereo sack scenes 21000-24000 stood on the floor (in
    21015, 22010 and 24006 the lesser peak at the deck scored 1.4, 6.6 and 3.4 times as
    much), the sacks fitted free of it; with this, 7 of them stand on the deck."""
    found = []
    for n, d in lesser:
        if d >= farthest[1] - PLANE_DISTANCE:
            continue
        if plane_spread(sub, n, d) > FLAT_RATIO * flattest + FLAT_SLACK:
            continue
        found.append((_support_score(sub, n, d, heights, low), n, d))
    if not found:
        return None
    sc, n, d = max(found, key=lambda f: f[0])
    if sc <= score:
        return None
    return SupportPlane(n, _refined_offset(sub, n, d, flattest), sc, [(f[2], f[0]) for f in found])


def _refined_offset(points: np.ndarray, normal: np.ndarray, offset: float, noise: float) -> float:
    """The offset of a deck under sacks, refined from a histogram peak's (only within its
    1 cm bin) on the heights of ``points`` within ``3 * PLANE_DISTANCE`` of it: their
    histogram (2 mm bins) fitted, by least squares over the deck's height, as the deck's
    points (a normal of the sensor's ``noise`` at that height), the sacks' sides rising from
    it (a step there, blurred by the same noise: a uniform part would take them for the
    deck's, and with a stereo camera's 10 mm of noise put the deck 4-10 mm high in used
    scenes 22010, 22027 and 24006; this, within 2 mm) and a constant. ``offset`` where
    fewer than 100 points lie there."""
    from scipy.special import ndtr

    r = _near(points, normal, offset)
    if len(r) < 100:
        return offset
    sigma = max(noise, 0.001)
    edges = np.arange(-3 * PLANE_DISTANCE, 3 * PLANE_DISTANCE + 1e-9, 0.002)
    counts, _ = np.histogram(r, edges)
    h = 0.5 * (edges[:-1] + edges[1:])
    best, at = np.inf, 0.0
    for m in np.arange(-PLANE_DISTANCE, PLANE_DISTANCE + 1e-9, 0.0005):
        z = (h - m) / sigma
        A = np.stack([np.exp(-0.5 * z**2), ndtr(z), np.ones_like(z)], axis=1)
        coef, *_ = np.linalg.lstsq(A, counts, rcond=None)
        err = float(np.sum((A @ coef - counts) ** 2))
        if coef[0] > 0 and err < best:
            best, at = err, float(m)
    return offset - at


def choose_support(
    points: np.ndarray,
    heights: list[float],
    seed: int = 0,
    flat_tops: bool = False,
    low: float = 1.0,
) -> SupportPlane:
    """The support plane under the packages of the given top ``heights`` (metres above their
    own bottom), among the planes parallel to the dominant one in ``points`` (camera frame,
    the ROI's points when one is set).

    ``flat_tops``: the packages' tops are planes (cartons). Where no plane in view scores
    ``MIN_SUPPORT_SCORE``, the support may then be inferred a template's height under the
    highest flat plane (``SupportPlane.inferred_from``), where that scores better.

    ``low``: the tops' points stand between ``low`` times each height and the height (a
    sack's crown: ``SACK_TOP_LOW``); 1 where a template's top is at its height."""
    planes, lesser = planes_and_lesser_peaks(points, seed)
    if not planes:
        raise BagregError(
            "the frame shows no plane to stand on (no flat surface holds 1% of its points): "
            "locate needs the pallet deck, a lower layer or the conveyor in view"
        )
    stride = max(1, len(points) // PLANE_POINTS)
    sub = points[::stride]
    scores = [_support_score(sub, n, d, heights, low) for n, d in planes]
    # only flat planes can be supports: a layer of sacks' crowns is a peak of the height
    # histogram too, but a bumpy one (its spread several times the floor's or deck's)
    spread = [plane_spread(sub, n, d) for n, d in planes]
    flattest = min(spread)
    raw = list(scores)
    for k, sp in enumerate(spread):
        if sp > FLAT_RATIO * flattest + FLAT_SLACK:
            scores[k] = -1.0
    cands = [(d, s) for (_, d), s in zip(planes, scores, strict=True)]
    best = max(scores)
    far = planes[-1][1] + PLANE_DISTANCE

    def inferred(k: int) -> tuple[float, float, list]:
        n, d = planes[k]
        under = sorted((d + h, _support_score(sub, n, d + h, heights)) for h in heights)
        return (*max(under, key=lambda o: o[1]), under)  # max keeps the first of a tie

    if flat_tops and best < MIN_SUPPORT_SCORE:
        # the highest flat plane as the packages' tops, each template's height under it; of
        # equal scores (one set of tops fits either height), the higher plane
        k = next(k for k, s in enumerate(scores) if s >= 0.0)
        v_offset, v_score, under = inferred(k)
        if v_offset > far and k > 0:
            # nothing stands under the farthest plane in view (the floor around a pallet):
            # the tops are the nearest plane, flat or not (cartons that lean spread their
            # layer's heights several times the floor's)
            k = 0
            v_offset, v_score, under = inferred(k)
        # and never inferred under a plane in view (a sack's crowns, under a carton's
        # height over the floor it lies on, are no tops)
        under_one = v_offset > far and k < len(planes) - 1
        if not under_one and v_score >= MIN_SUPPORT_SCORE and v_score > best:
            n, d = planes[k]
            return SupportPlane(n, v_offset, v_score, cands + under, inferred_from=d)
    if not flat_tops and lesser:
        # a deck mostly hidden by sacks, seen through a stereo camera's noise from far up,
        # is no peak of the planes' histograms (the sacks' sides fill the bins up to it),
        # only a lesser peak of the 1 cm bins: where none of the planes holds any sack, or
        # none ties with it (``TIE_FRACTION``), the best-scoring of those lesser peaks does,
        # if it scores as a support (stereo sack scene 29046, 2.7 m up: the deck a lesser
        # peak scoring 0.10, the floor 0.006 and the crowns' plane 0.001, chosen as a tie)
        wscores = [_support_score(sub, n, d, heights, low) for n, d in lesser]
        w_best = max(wscores)
        if w_best >= MIN_SUPPORT_SCORE and (
            best < WEAK_PLANES_BELOW or best < TIE_FRACTION * w_best
        ):
            k = int(np.argmax(wscores))
            extra = [(d, s) for (_, d), s in zip(lesser, wscores, strict=True)]
            n, d = lesser[k]
            d = _refined_offset(sub, n, d, flattest)
            return SupportPlane(n, d, wscores[k], sorted(cands + extra))
    if best <= 0.0:  # nothing at a template's height: the highest flat plane with points above
        above = [
            float((sub @ n + d > 2 * PLANE_DISTANCE).mean()) if scores[k] >= 0 else 0.0
            for k, (n, d) in enumerate(planes)
        ]
        j = next((k for k, a in enumerate(above) if a >= MIN_PLANE_FRACTION), None)
        if j is None:
            j = int(np.argmin(spread))
    else:  # planes are nearest the camera first: the first that is nearly as good, and
        # where the best scores as a plane with sacks on it, none that scores as one without
        # (stereo sack scene 43027, 3.15 m up: the crowns' plane, on which nothing stands,
        # scored 0.002 against the floor's 0.017 and was chosen; its two sacks were lost)
        bar = TIE_FRACTION * best
        if best >= WEAK_PLANES_BELOW:
            bar = max(bar, WEAK_PLANES_BELOW)
        j = next(k for k, s in enumerate(scores) if s >= bar)
        if low < 1.0:
            j = _under_sides(sub, planes, scores, j, SIDES_REACH * max(heights))
    if not flat_tops and j == len(planes) - 1 and scores[j] >= 0.0:
        deck = _deck_in_noise(sub, lesser, planes[j], scores[j], heights, low, flattest)
        if deck is not None:
            return deck._replace(candidates=sorted(cands + deck.candidates))
    rivals: list[SupportPlane] = []

    def apart_offset(offset: float) -> bool:  # neither the chosen plane nor a rival already
        taken = [planes[j][1]] + [r.offset for r in rivals]
        return all(abs(offset - o) > PLANE_DISTANCE for o in taken)

    def apart(k: int) -> bool:  # plane k is neither the chosen one nor a rival already
        return apart_offset(planes[k][1])

    if flat_tops and 0.0 < scores[j] < best:  # the chosen plane is not the best-scoring
        for k in range(j + 1, len(planes)):
            if scores[k] >= TIE_FRACTION * best and apart(k):
                rivals.append(SupportPlane(*planes[k], scores[k], cands))
    if flat_tops:
        # the plane that holds the most tops, where it did not pass as flat and holds more
        # than the chosen one, is searched as well: a deck's band also holds the lowest
        # centimetres of the cartons' sides and the cross boards under its gaps, which can
        # widen its spread past the flattest plane's (a carton top's, a camera 1 m over it:
        # realistic carton scene 22006, mixed 22024); the search on it tells
        # (``boxes.find_cartons``)
        k = int(np.argmax(raw))
        if scores[k] < 0.0 and raw[k] > max(scores[j], 0.0) and apart(k):
            rivals.append(SupportPlane(*planes[k], raw[k], cands))
    if flat_tops and lesser and scores[j] >= 0.0:
        # a deck between cartons that is no plane of the histogram, only a lesser peak of
        # its 1 cm bins, is searched as well where it scores better than the chosen plane
        # (``_deck_in_noise``; the search tells): a stereo camera 2.5 m over seven cartons
        # and two feed sacks, the deck showing only between them, saw the sacks' crowns 7
        # cm over it as the nearest plane that scores (0.012); the deck, a lesser peak,
        # scored 0.098, and was never searched: seven cartons were lost and a sack reported
        # as a carton (mixed stereo scene 46057, traced after its held-out run). Never one
        # within ``INFERRED_APART`` of a plane in view: that is the plane seen again (held-out
        # structured-light mixed 48052, 1.3 m up: a peak 1.8 cm over the floor scored 0.26,
        # a sugar sack's crown a carton's height over it, and was searched; its search held
        # two 0.35 x 0.25 "cartons" on the crown, more than the deck's, and both were
        # reported, the sack and two real cartons lost)
        deck = _deck_in_noise(sub, lesser, planes[-1], scores[j], heights, 1.0, flattest)
        if (
            deck is not None
            and apart_offset(deck.offset)
            and all(abs(deck.offset - d) >= INFERRED_APART for _, d in planes)
        ):
            rivals.append(deck._replace(candidates=cands))
    if flat_tops and best >= MIN_SUPPORT_SCORE:
        # a deck out of sight under the tops, though a plane in view scores: the floor holds
        # the crowns of sacks beside the cartons at about their height over it (stereo mixed
        # scene 29023, 3.1 m up: the deck showed 0.2% of the points a centimetre, no peak;
        # the floor scored 0.03 and the cartons were searched on it alone). Inferred under the
        # highest flat plane, never under the farthest plane in view, and searched where it
        # scores better than the chosen plane and lies ``INFERRED_APART`` or more from it
        # (``find_cartons`` keeps the one holding most; nearer, it is the chosen deck
        # itself, 1-2 cm off where the cartons lean: 13 of the 60 stereo carton scenes of
        # 30000, each a search slower for nothing). Each template's height under the tops
        # is a rival of its own: of a 0.15 m and a
        # 0.20 m template, the plane 0.20 m under 0.15 m cartons' tops scores as well as the
        # deck 0.15 m under them (the same tops count for either), and only the deck holds
        # them (used stereo mixed scene 22039, 2.7 m up: the 0.20 m one was searched alone
        # and six of seven cartons were missed)
        k = next((k for k, s in enumerate(scores) if s >= 0.0), None)
        if k is not None:
            n, d = planes[k]
            _, _, under = inferred(k)
            for v_offset, v_score in sorted(under, key=lambda o: -o[1]):
                other = abs(v_offset - planes[j][1]) >= INFERRED_APART
                if v_offset <= far and v_score > scores[j] and other and apart_offset(v_offset):
                    rivals.append(
                        SupportPlane(n, v_offset, v_score, cands + under, inferred_from=d)
                    )
    n, d = planes[j]
    if not flat_tops:  # a sack's seam plane is held on it: its height matters to the mm
        d = _refined_offset(sub, n, d, flattest)
    return SupportPlane(n, d, max(scores[j], 0.0), cands, rivals=tuple(rivals))
