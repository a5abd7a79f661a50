"""Settings of ``bagreg locate``: the preprocessing of a bag cell, the fits' budgets, and
``LocateConfig`` (what a caller chooses)."""

from __future__ import annotations

from dataclasses import dataclass

from bagreg.methods.classical import ICPPointToPlane
from bagreg.preprocess import PreprocessConfig
from bagreg.preprocess.config import ClusterConfig, OutlierConfig, SamplingConfig, VoxelConfig

#: a cell over a pallet: 1 cm voxels, 10-neighbour statistical filter, 3 cm linking distance;
#: no farthest point sampling (the fits use the full-resolution points of each instance, and
#: a network method samples its own input)
BAG_CELL = PreprocessConfig(
    voxel=VoxelConfig(size=0.01, min_points=60000, backend="numpy"),  # it tells each point's voxel
    outliers=OutlierConfig(k=10),
    cluster=ClusterConfig(eps=0.03, min_size=150),
    sampling=SamplingConfig(num_points=0),
)
#: point-to-plane ICP of the coarse fits (of each hypothesis, on ``COARSE_POINTS``) and of the
#: final fits of templates that are not sacks: stages in template radii, and convergence
#: (relative fitness, relative RMSE, iterations): on 8 synthetic scenes these gave the
#: accuracy of (1e-7, 1e-7, 40) in ~60% of the time
COARSE_ICP = ICPPointToPlane(
    stages=(0.15, 0.05), max_iterations=15, relative_fitness=1e-4, relative_rmse=1e-4
)
FINAL_ICP = ICPPointToPlane(
    stages=(0.02,), max_iterations=20, relative_fitness=1e-5, relative_rmse=1e-5
)
#: points of an instance used for its final fit, and for the coarse fits of its hypotheses
FIT_POINTS, COARSE_POINTS = 8000, 1000
#: points of a sack for the fit of its shape and pose (on 30 scenes 3000 were as good as 8000)
SACK_FIT_POINTS = 2000
#: a coarse fit with this inlier fraction ends the search of hypotheses (a sack's footprint
#: is at least 1.4 times longer than wide: turned 90 degrees it explains ~60% of it)
CLEAR_FIT = 0.9
#: raw points of a frame looked at (a regular subsample), for the instances and free space
RAW_POINTS = 100_000


@dataclass(frozen=True)
class LocateConfig:
    #: registration of each instance: icp (from the plane/axes prior), ransac, fgr, dcdnet
    method: str = "icp"
    #: weights for dcdnet (default: the shipped bag model, ``BAG_WEIGHTS``)
    weights: str | None = None
    #: a point is an inlier when within this distance of the template surface, metres
    inlier_distance: float = 0.01
    #: bags whose inlier fraction is below this are rejected, not reported. Of the fits that
    #: passed the other checks on scenes 0-199, the two wrong ones (57 and 89 mm off, second
    #: layer) had 0.17 and 0.39; correct ones went down to 0.42, and 19 of them lay in
    #: 0.6-0.7, where points of a neighbour left in their part pull the fraction down (it
    #: was 0.7 until then)
    min_confidence: float = 0.6
    #: ... and bags that cover less than this fraction of the template (a fragment, or a
    #: bag mostly hidden under others): too little evidence for a pose to act on. On scenes
    #: 0-199 a sack 73% hidden under a second-layer one was fitted 11 cm off with 27%
    #: coverage; the lowest coverage of a correct fit was 34%
    min_coverage: float = 0.3
    #: ... and bags whose fitted surface would hide more than this fraction of what the
    #: camera saw behind it (the template placed over visible pallet or other bags: a
    #: fit slid off a partly seen bag)
    max_free_space: float = 0.12
    #: ... and bags whose fitted top lies mostly where the camera saw nothing (beyond the
    #: image border): a fragment at the border fits many poses. Recall counts only bags at
    #: least half in view, so this costs it nothing by definition
    min_in_view: float = 0.5
    #: ... and bags whose own z axis (their thickness) stands more than this many degrees off
    #: the support plane's normal: a palletised sack lies flat on the pallet or on the layer
    #: under it, and one standing on its edge is a fit on the side of something else (held-out
    #: stereo mixed scene 53009: a feed sack fitted 88 degrees up on a vertical surface beside
    #: the pallet, confidence 0.74, coverage 0.39; the scenes' sacks lie within 2 degrees)
    max_tilt_deg: float = 45.0
    #: the tool's current yaw in the base frame, degrees: of a sack's two equivalent poses,
    #: the one whose x axis is closest to it is reported
    tool_yaw_deg: float = 0.0
    #: fit each sack's fill, sag and twist with its pose (``sack_fit.fit_sack``): a rigid
    #: template fit on a deformed sack is pulled off its frame by several millimetres
    fit_shape: bool = True
    #: a sack of the bottom layer (its seam plane within 0.3 template heights of the support
    #: plane after the coarse fit) rests on the support plane: its fit holds the seam plane
    #: there (``fit_sack``'s ``support``)
    rest_on_support: bool = True
    #: points sampled on a named template
    template_points: int = 4096
    #: split instances that hold several touching bags (side by side, or one on others)
    split: bool = True
    #: an instance whose footprint on the support plane is this many times the template's
    #: (or more) is taken for touching bags and split into round(ratio) parts
    split_ratio: float = 1.5
    #: threads that fit instances and bags side by side (the target machine has two cores)
    workers: int = 2
    #: the plane the bags stand on: "packages" (of the planes parallel to the dominant one,
    #: the one over which points stand at the template's height: a pallet's deck, not the
    #: floor around it; ``support.choose_support``) or "largest" (RANSAC's dominant plane)
    support: str = "packages"
    #: region of interest ``(xmin, xmax, ymin, ymax[, zmin, zmax])``, metres, in the result's
    #: frame (the base frame with a hand-eye): only its points are candidates (``app.mixed``)
    roi: tuple[float, ...] | None = None
    #: the floor's height in the base frame (metres, its z axis up), measured once when the
    #: cell is calibrated: each frame's depth offset is measured on the floor beside the pallet
    #: and removed before anything else (``app.depth_bias``); it needs the hand-eye. None: the
    #: frame is used as the camera gave it
    floor_z: float | None = None


def _merged(base: dict, over: dict) -> dict:
    """``base`` with ``over``'s keys on top, mappings merged key by key."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(base[k], v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return out


def load_cell_config(
    path: str | None, overrides: dict | None = None
) -> tuple[LocateConfig, PreprocessConfig]:
    """A cell's ``locate --config FILE``: a YAML mapping with a ``locate`` section
    (``LocateConfig``'s keys) and a ``preprocess`` section (``PreprocessConfig``'s, on top of
    ``BAG_CELL``), both optional and type-checked; ``overrides`` (the command-line flags that
    were given) go on top of the file's ``locate`` keys."""
    from pathlib import Path

    from bagreg.config import from_dict, read_yaml_mapping, to_dict
    from bagreg.errors import ConfigError

    data: dict = {}
    where = "locate --config"
    if path is not None:
        p = Path(path)
        where = p.name
        data = read_yaml_mapping(p)
        unknown = set(data) - {"locate", "preprocess"}
        if unknown:
            raise ConfigError(
                f"{p}: unknown section(s) {', '.join(sorted(unknown))}; valid: locate, preprocess"
            )
    for key in ("locate", "preprocess"):
        if not isinstance(data.get(key) or {}, dict):
            raise ConfigError(f"{where}: {key} must be a mapping of keys to values")
    loc = {**(data.get("locate") or {}), **(overrides or {})}
    cfg = from_dict(LocateConfig, loc, f"{where}: locate")
    pre = _merged(to_dict(BAG_CELL), data.get("preprocess") or {})
    return cfg, from_dict(PreprocessConfig, pre, f"{where}: preprocess")
