"""The ``bagreg`` command line: parsing and validation only; the work lives in the library.

Heavy modules (torch, Open3D) are imported inside the commands so that ``--help`` is instant.
Problems a user can fix end with exit code 2 and one line on stderr.
"""

from __future__ import annotations

import json
import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from bagreg import __version__
from bagreg.errors import BagregError

app = typer.Typer(
    name="bagreg",
    help="Packaging-bag positioning for robot grasping by point cloud registration.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


class Refine(StrEnum):
    icp = "icp"
    none = "none"


def _version(value: bool) -> None:
    if value:
        typer.echo(f"bagreg {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
) -> None:
    """Packaging-bag positioning for robot grasping by point cloud registration."""


@app.command("methods")
def methods_cmd(
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
) -> None:
    """List the registration methods and whether each is usable here."""
    from bagreg.methods import list_methods
    from bagreg.stdio import json_output

    with json_output(as_json):
        rows = list_methods()
    if as_json:
        typer.echo(json.dumps([r._asdict() for r in rows], indent=2))
        return
    width = max(len(r.name) for r in rows)
    for r in rows:
        state = (
            ("usable" if r.reason == "ok" else f"usable ({r.reason})")
            if r.available
            else (f"unavailable: {r.reason}")
        )
        typer.echo(f"{r.name:<{width}}  {state:<10}  {r.description}")
    from bagreg.methods import METHODS, LearnedMethod

    extra = [
        p.stem
        for cls in METHODS.values()
        if issubclass(cls, LearnedMethod)
        for p in cls.shipped_weights()
        if p != cls.default_weights()
    ]
    if extra:
        typer.echo(
            "\nalso shipped (pass by name, e.g. --weights " + extra[0] + "): " + ", ".join(extra)
        )


@app.command("register")
def register_cmd(
    source: Annotated[Path, typer.Argument(help="Cloud to register (PLY, PCD, XYZ, NPY, OFF).")],
    template: Annotated[Path, typer.Argument(help="Template cloud it is registered to.")],
    method: Annotated[
        str, typer.Option(help="Registration method (see `bagreg methods`).")
    ] = "icp",
    weights: Annotated[Path | None, typer.Option(help="Weights file, for learned methods.")] = None,
    iterations: Annotated[
        int | None, typer.Option(min=1, help="Network iterations, for learned methods.")
    ] = None,
    refine: Annotated[
        Refine, typer.Option(help="Refine the method's result with ICP.")
    ] = Refine.none,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Register SOURCE to TEMPLATE and print T_template_source (maps source into template)."""
    from bagreg.io import read_point_cloud
    from bagreg.methods import METHODS, get_method, refine_with_icp

    if method not in METHODS:
        raise BagregError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    options = {}
    for flag, value, field in (
        ("--weights", weights, "weights"),
        ("--iterations", iterations, "iterations"),
    ):
        if value is None:
            continue
        if field not in getattr(METHODS[method], "__dataclass_fields__", {}):
            raise BagregError(f"{flag} does not apply to method {method} (it is not learned)")
        options[field] = str(value) if isinstance(value, Path) else value
    from bagreg.stdio import json_output

    with json_output(as_json, quiet_open3d=True):  # stdout: the JSON alone
        src = read_point_cloud(source)
        tmpl = read_point_cloud(template)
        result = get_method(method, **options).register(src.points, tmpl.points)
        if refine is Refine.icp:
            result = refine_with_icp(result, src.points, tmpl.points)
    if as_json:
        typer.echo(json.dumps(result.to_json()))
        return
    T = result.T_template_source
    out = result.to_json()
    typer.echo(f"method      {result.method}")
    typer.echo("T_template_source")
    for row in T:
        typer.echo("  " + "  ".join(f"{v: .6f}" for v in row))
    typer.echo(f"quaternion  (w, x, y, z) {', '.join(f'{v:.6f}' for v in out['quaternion_wxyz'])}")
    typer.echo(f"translation {', '.join(f'{v:.6f}' for v in out['translation'])}")
    typer.echo(f"fitness     {result.fitness:.3f} (within {result.inlier_distance:.4g})")
    typer.echo(f"rmse        {result.rmse:.6g}")
    typer.echo(f"time        {result.time_ms:.1f} ms")
    if result.warning:
        typer.echo(f"warning: {result.warning}", err=True)


@app.command("demo")
def demo_cmd(
    out: Annotated[Path, typer.Option(help="Folder for the pictures and results.")] = Path(
        "bagreg-demo"
    ),
    method: Annotated[str, typer.Option(help="Registration: icp, ransac, fgr, dcdnet.")] = "icp",
    seed: Annotated[int, typer.Option(help="Seed of the synthetic scene.")] = 0,
) -> None:
    """Locate the sacks of a built-in synthetic pallet scene; poses in the robot base frame."""
    from bagreg.app.demo import run_demo

    o = run_demo(out, method=method, seed=seed)
    r = o.result
    typer.echo(
        f"bagreg demo: {len(o.scene.bags)} cement sacks on a pallet, a depth camera "
        f"{o.scene.T_world_camera[2, 3]:.2f} m above; {len(r.bags)} located, "
        f"{len(r.rejected)} rejected, {r.timing_ms['total']:.0f} ms"
    )
    for b, e in zip(r.bags, o.errors, strict=True):
        body = r.to_json()["bags"][b.id]
        typer.echo(
            f"  pick {b.id + 1}: position [{', '.join(f'{v:.3f}' for v in body['position'])}]"
            f" m, q_wxyz [{', '.join(f'{v:.3f}' for v in body['quaternion_wxyz'])}], "
            f"confidence {b.confidence:.2f}"
        )
        typer.echo(
            f"          grasp at [{', '.join(f'{v:.3f}' for v in b.grasp_point)}] m, "
            f"approach [{', '.join(f'{v:.2f}' for v in b.approach)}]; vs truth: "
            f"{e.position_mm:.1f} mm, {e.rotation_deg:.2f} deg"
        )
    for rj in r.rejected:
        typer.echo(f"  rejected instance {rj.instance}: {rj.reason}")
    typer.echo(f"  wrote {', '.join(str(f) for f in o.files)}")


RosTopicOpt = Annotated[
    str | None, typer.Option("--topic", help="ROS recording: the topic (default: the only one).")
]
RosFrameOpt = Annotated[
    int | None, typer.Option("--frame", help="ROS recording: message N of the topic (0 first).")
]
RosAllOpt = Annotated[bool, typer.Option("--all", help="ROS recording: every message of it.")]


@app.command("preprocess")
def preprocess_cmd(
    scene: Annotated[Path, typer.Argument(help="Camera frame (PLY, PCD, XYZ, NPY; or depth PNG).")],
    out: Annotated[Path, typer.Option(help="Folder for the stage clouds, summary and picture.")],
    config: Annotated[
        Path | None, typer.Option(help="YAML overriding the preprocessing defaults.")
    ] = None,
    intrinsics: Annotated[
        Path | None, typer.Option(help="Intrinsics JSON, when SCENE is a depth PNG.")
    ] = None,
    force: Annotated[bool, typer.Option(help="Write into a folder that is not empty.")] = False,
    topic: RosTopicOpt = None,
    frame: RosFrameOpt = None,
    every: RosAllOpt = False,
) -> None:
    """Remove the background plane and outliers, cluster the objects, sample each one.

    SCENE may be a ROS recording (.bag, .mcap, a ROS 2 bag folder): a PointCloud2 or a depth
    Image with its CameraInfo; with --all each message goes into OUT/frame_NNNN/."""
    from bagreg.config import load_yaml, to_dict
    from bagreg.preprocess import PreprocessConfig, preprocess
    from bagreg.preprocess.report import write_segmentation

    cfg = load_yaml(PreprocessConfig, config)
    if out.exists() and any(out.iterdir()) and not force:
        raise BagregError(f"{out} is not empty; choose another --out or pass --force")
    from bagreg.io.rosbag import read_scene_frames

    for f in read_scene_frames(scene, intrinsics, topic, frame, every):
        cloud = f.cloud
        where = out if not every else out / f"frame_{f.source['index']:04d}"
        label = (
            str(scene) if f.source is None else f"{scene} {f.source['topic']}#{f.source['index']}"
        )
        seg = preprocess(cloud.points, cfg)
        write_segmentation(seg, where, to_dict(cfg))
        plane = seg.plane
        typer.echo(
            f"{label}: {len(cloud)} points ({cloud.num_dropped} non-finite dropped), "
            f"{len(seg.points)} after crop/voxel"
        )
        if plane is not None:
            typer.echo(
                f"  plane       normal [{', '.join(f'{v:.3f}' for v in plane.normal)}], "
                f"{plane.offset:.3f} m from the camera, {plane.inlier_fraction:.1%} of points"
            )
        for i, inst in enumerate(seg.instances):
            typer.echo(
                f"  instance {i:<2} {len(inst.points):>6} points, top {inst.height:.3f} m "
                f"above the plane, centre [{', '.join(f'{v:.3f}' for v in inst.centroid)}]"
            )
        typer.echo(
            "  time        " + ", ".join(f"{k} {v:.0f} ms" for k, v in seg.timings_ms.items())
        )
        for w in seg.warnings:
            typer.echo(f"  warning: {w}", err=True)
        typer.echo(f"  wrote       {where}/ (stage PLYs, summary.json, segmentation.png)")


class Device(StrEnum):
    cpu = "cpu"
    cuda = "cuda"


@app.command("train")
def train_cmd(
    config: Annotated[Path, typer.Option(help="Training config (YAML, see configs/).")],
    resume: Annotated[Path | None, typer.Option(help="Checkpoint to continue from.")] = None,
    device: Annotated[Device, typer.Option(help="cpu, or cuda for a GPU.")] = Device.cpu,
    max_minutes: Annotated[
        float | None,
        typer.Option(help="Stop after this many minutes (validation and checkpoint first)."),
    ] = None,
    data_root: Annotated[Path | None, typer.Option(help="Data root (else BAGREG_DATA).")] = None,
) -> None:
    """Train DCDNet-Att or a learned baseline (the config's model_type); several processes:
    torchrun --nproc_per_node N -m bagreg.cli train ..."""
    import os
    from dataclasses import replace

    from bagreg.config import load_yaml
    from bagreg.train.config import TrainConfig
    from bagreg.train.loop import train

    cfg = load_yaml(TrainConfig, config)
    if max_minutes is not None:
        cfg = replace(cfg, max_minutes=max_minutes)
    if resume is not None and not resume.is_file():
        raise BagregError(f"--resume {resume}: no such checkpoint")
    os.environ["BAGREG_DEVICE"] = device.value
    run = train(
        cfg,
        resume=resume,
        device=device.value,
        data_root=None if data_root is None else str(data_root),
    )
    typer.echo(f"run folder: {run}")


def _weights_options(specs: list[str]) -> dict[str, dict[str, str]]:
    """``["dcp=w.pt", "d.pt", "dcdnet@b=b.pt"]`` -> ``{"dcp": {"weights": "w.pt"}, "dcdnet":
    {...}, "dcdnet@b": {...}}`` (an ``@label`` instance of ``--methods``)."""
    from bagreg.eval.bench import method_name
    from bagreg.methods import METHODS, LearnedMethod

    options: dict[str, dict[str, str]] = {}
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep:
            name, path = "dcdnet", spec
        cls = METHODS.get(method_name(name))
        if cls is None or not issubclass(cls, LearnedMethod):
            learned = [n for n, c in METHODS.items() if issubclass(c, LearnedMethod)]
            raise BagregError(
                f"--weights {spec}: {name!r} is not a learned method; use METHOD=FILE with "
                f"one of {', '.join(learned)}"
            )
        options[name] = {"weights": path}
    return options


@app.command("bench")
def bench_cmd(
    protocol: Annotated[str, typer.Option(help="Pair protocol: clean, noise, partial, crop, ...")],
    methods: Annotated[
        str,
        typer.Option(
            help="Comma-separated methods, e.g. icp,dcdnet+icp; dcdnet@a,dcdnet@b are two "
            "instances of one method (give each its --weights)."
        ),
    ],
    split: Annotated[
        str,
        typer.Option(
            help="ModelNet40 split: paper, official, unseen; or heldout_shapes (the procedural "
            "shape families no model trained on)."
        ),
    ] = "paper",
    limit: Annotated[int | None, typer.Option(min=1, help="Only the first N test pairs.")] = None,
    out: Annotated[Path | None, typer.Option(help="Results folder.")] = None,
    weights: Annotated[
        list[str] | None,
        typer.Option(
            help="Weights of a learned method: METHOD=FILE (repeat for several; METHOD may "
            "be an instance such as dcdnet@mine of --methods); a bare FILE is for dcdnet. "
            "Without it, each method's shipped weights."
        ),
    ] = None,
    data_root: Annotated[Path | None, typer.Option(help="Data root (else BAGREG_DATA).")] = None,
) -> None:
    """Run methods on the same deterministic test pairs; write per-pair CSVs and a summary."""
    from bagreg.eval.bench import run_benchmark

    names = [m.strip() for m in methods.split(",") if m.strip()]
    out = out or Path("bench") / f"{protocol}_{split}"
    options = _weights_options(weights or [])
    run_benchmark(
        protocol,
        names,
        out,
        split=split,
        limit=limit,
        options=options,
        data_root=None if data_root is None else str(data_root),
    )
    typer.echo((out / "summary.md").read_text())
    typer.echo(f"wrote {out}/ (pairs_*.csv, summary.json, summary.md, provenance.json)")


@app.command("synth")
def synth_cmd(
    out: Annotated[Path, typer.Option(help="Folder for the scenes.")],
    scenes: Annotated[int, typer.Option(min=1, help="Number of scenes.")] = 10,
    seed: Annotated[int, typer.Option(help="Seed of the first scene.")] = 0,
    ros: Annotated[
        Path | None,
        typer.Option(
            help="Also a ROS recording of the scenes (X.bag: ROS 1, X.mcap: MCAP, else a "
            "ROS 2 bag folder): depth Image + CameraInfo and the organised PointCloud2."
        ),
    ] = None,
    calibration: Annotated[
        str | None,
        typer.Option(
            help="Also a hand-eye calibration set (eye-to-hand or eye-in-hand) in "
            "OUT/calibration/: board images, robot poses, intrinsics, board and truth."
        ),
    ] = None,
    kind: Annotated[str, typer.Option(help="sacks, cartons or mixed.")] = "sacks",
    sensor: Annotated[
        str, typer.Option(help="structured_light (as before) or stereo (RealSense-class).")
    ] = "structured_light",
    world: Annotated[
        str, typer.Option(help="plane or pallet (default: plane for sacks, else pallet).")
    ] = "",
) -> None:
    """Synthetic package scenes (cloud, depth PNG, intrinsics, ground truth, hand-eye)."""
    from bagreg.data.scenes import SceneConfig, synth
    from bagreg.data.sensor import get_sensor

    cfg = SceneConfig(kind=kind, world=world)
    files = synth(out, scenes, seed, cfg, get_sensor(sensor))
    typer.echo(
        f"wrote {scenes} {kind} scene(s) ({cfg.resolved_world}, {sensor} sensor), "
        f"{len(files)} files, into {out}/"
    )
    if ros is not None:
        from bagreg.io.rosbag_write import write_scenes_recording

        write_scenes_recording(ros, [out / f"scene_{seed + i:04d}" for i in range(scenes)])
        typer.echo(
            f"wrote {ros}: /camera/depth/image_raw (16UC1) + camera_info and "
            f"/camera/depth/points (PointCloud2), {scenes} message(s) each"
        )
    if calibration is not None:
        from bagreg.data.boards import write_scene_calibration_set

        write_scene_calibration_set(out, seed, calibration)
        typer.echo(
            f"wrote {out}/calibration/: board images, poses.json, intrinsics.json, board.json, "
            f"truth.json ({calibration}"
            + (f", the camera of scene_{seed:04d})" if calibration == "eye-to-hand" else ")")
        )


@app.command("locate")
def locate_cmd(
    scene: Annotated[Path, typer.Argument(help="Camera frame: PLY/PCD/XYZ/NPY or depth PNG.")],
    template: Annotated[
        str,
        typer.Option(
            help="Template name, box:LxWxH, sack:LxWxH (metres) or point cloud / mesh file; "
            "comma-separated for a mixed pallet."
        ),
    ],
    intrinsics: Annotated[Path | None, typer.Option(help="Intrinsics JSON for a PNG.")] = None,
    hand_eye: Annotated[
        Path | None, typer.Option(help="T_base_camera (JSON/YAML); poses in the base frame.")
    ] = None,
    pose_format: Annotated[str, typer.Option(help="json, ros, abb, kuka or ur.")] = "json",
    method: Annotated[str, typer.Option(help="icp, ransac, fgr or dcdnet (then ICP).")] = "icp",
    weights: Annotated[
        Path | None,
        typer.Option(help="Weights for --method dcdnet (default: the shipped bag model)."),
    ] = None,
    tool_yaw: Annotated[float, typer.Option(help="Current tool yaw, degrees (base frame).")] = 0.0,
    roi: Annotated[
        str | None,
        typer.Option(
            help="Region of interest xmin,xmax,ymin,ymax[,zmin,zmax], metres, base frame "
            "with --hand-eye (else the camera's): only its points are candidates."
        ),
    ] = None,
    floor_z: Annotated[
        float | None,
        typer.Option(
            help="The floor's height in the base frame, metres (measured at calibration; "
            "needs --hand-eye): each frame's depth offset is measured on the floor and removed."
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    out: Annotated[
        Path | None,
        typer.Option(
            help="Also write there result.json, locate.png (top view), locate.html (3D view) "
            "and segmentation.png."
        ),
    ] = None,
    topic: RosTopicOpt = None,
    frame: RosFrameOpt = None,
    every: RosAllOpt = False,
    record: Annotated[
        Path | None,
        typer.Option(help="Also log every frame and result to a rerun recording (FILE.rrd)."),
    ] = None,
    flange_pose: Annotated[
        Path | None,
        typer.Option(help="T_base_flange of the frame, for an eye-in-hand --hand-eye file."),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(
            help="A cell's settings (YAML): locate and preprocess sections "
            "(docs/usage.md); flags given on the command line win."
        ),
    ] = None,
) -> None:
    """Find the bags in a camera frame; poses (base frame with --hand-eye) and grasps.

    SCENE may be a ROS recording (.bag, .mcap, a ROS 2 bag folder); with --all, every
    message of the topic is located and --json prints {"frames": [result, ...]}."""
    from bagreg.app.locate import locate
    from bagreg.io.poses import POSE_FORMATS, read_hand_eye, read_robot_pose
    from bagreg.io.rosbag import read_scene_frames

    if pose_format not in POSE_FORMATS:
        raise BagregError(f"--pose-format {pose_format!r}: choose one of {', '.join(POSE_FORMATS)}")
    from bagreg.stdio import json_output

    if record is not None:
        from bagreg.app.record import LocateRecording

        recording = LocateRecording(record)  # fails now, not after the work, without rerun
    if flange_pose is not None and hand_eye is None:
        raise BagregError("--flange-pose goes with an eye-in-hand --hand-eye file")
    T_bf = read_robot_pose(flange_pose) if flange_pose is not None else None
    T_bc = read_hand_eye(hand_eye, T_bf) if hand_eye is not None else None
    from bagreg.app.config import load_cell_config
    from bagreg.app.support import parse_roi

    flags = {
        k: v
        for k, v, default in (
            ("method", method, "icp"),
            ("weights", None if weights is None else str(weights), None),
            ("tool_yaw_deg", tool_yaw, 0.0),
            ("roi", None if roi is None else parse_roi(roi).as_list(), None),
            ("floor_z", floor_z, None),
        )
        if v != default  # given on the command line: over the file's
    }
    if flags.get("roi") is not None:  # an unbounded z is left out
        flags["roi"] = [v for v in flags["roi"] if v is not None]
    cfg, pre_cfg = load_cell_config(None if config is None else str(config), flags)
    if cfg.roi is not None:
        parse_roi(",".join(str(v) for v in cfg.roi))  # the file's ROI checked as the flag's
    bodies = []
    with json_output(as_json, quiet_open3d=True):  # stdout: the JSON alone
        frames = read_scene_frames(scene, intrinsics, topic, frame, every)
        for i, f in enumerate(frames):
            res = locate(f.cloud.points, template, T_bc, cfg, pre_cfg)
            body = res.to_json(pose_format)
            if config is not None:
                body["settings"]["config"] = config.name
            if f.source is not None:
                body["input"] = f.source
            bodies.append(body)
            if record is not None:
                recording.add(i, f.cloud.points, template, res, T_bc)
            if not as_json:
                _print_locate(res, body, f.source)
    if record is not None:
        recording.close()
    doc = bodies[0] if not every else {"frames": bodies}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "result.json").write_text(json.dumps(doc, indent=2) + "\n")
        with json_output(as_json, quiet_open3d=True):
            written = _locate_pictures(out, frames, bodies, template, T_bc, res if frames else None)
        if not as_json:
            typer.echo(f"  wrote {', '.join(str(p) for p in written)}")
    if as_json:
        typer.echo(json.dumps(doc))


def _locate_pictures(out: Path, frames, bodies, template: str, T_bc, last) -> list[Path]:
    """What `demo` writes, for the frame of a `locate --out DIR` (the last one with --all):
    the top view (PNG), the interactive 3D view (HTML), and the segmentation the bag cell's
    preprocessing finds (PNG), so that a user sees what was found and why each rejection
    happened."""
    from bagreg.app.locate import BAG_CELL
    from bagreg.app.pictures import locate_html, plot_locate_png
    from bagreg.app.templates import parse_templates
    from bagreg.preprocess import preprocess
    from bagreg.preprocess.report import plot_segmentation

    if last is None:
        return []
    points = frames[-1].cloud.points
    clouds = {spec.name: spec.points for spec in parse_templates(template)}
    files = [out / "locate.png", out / "locate.html", out / "segmentation.png"]
    plot_locate_png(points, clouds, last, files[0], T_bc)
    locate_html(points, clouds, last, files[1], T_bc)
    plot_segmentation(preprocess(points, BAG_CELL), files[2])
    return files


def _print_locate(res, body: dict, source: dict | None) -> None:
    where = "" if source is None else f"{source['topic']}#{source['index']}: "
    typer.echo(f"{where}{len(res.bags)} bag(s) in the {res.frame} frame, pick order:")
    for b in body["bags"]:
        typer.echo(
            f"  bag {b['id']}: position [{', '.join(f'{v:.4f}' for v in b['position'])}] m, "
            f"q_wxyz [{', '.join(f'{v:.4f}' for v in b['quaternion_wxyz'])}], confidence "
            f"{b['confidence']:.2f}, fill {b['fill']:.2f}, grasp at "
            f"[{', '.join(f'{v:.4f}' for v in b['grasp']['point'])}]"
        )
    for r in res.rejected:
        typer.echo(f"  rejected instance {r.instance} ({r.num_points} points): {r.reason}")
    for w in res.warnings:
        typer.echo(f"  warning: {w}", err=True)
    typer.echo(f"  time {res.timing_ms['total']:.0f} ms")


def _board_spec(board: str, size: str, square: float, marker: float, dictionary: str):
    """The board of ``calibrate``'s options: a board JSON, or a kind and its dimensions."""
    from bagreg.config import from_dict
    from bagreg.io.board import BoardSpec

    if board.endswith(".json"):
        try:
            return from_dict(BoardSpec, json.loads(Path(board).read_text()), board)
        except (OSError, json.JSONDecodeError) as e:
            raise BagregError(f"--board {board}: cannot read the board ({e})") from None
    cols, sep, rows = size.lower().partition("x")
    if not (sep and cols.isdigit() and rows.isdigit()):
        raise BagregError(f"--board-size {size!r}: write COLSxROWS, e.g. 9x6")
    return BoardSpec(board, int(cols), int(rows), square, marker, dictionary)


@app.command("calibrate")
def calibrate_cmd(
    poses: Annotated[
        Path,
        typer.Argument(
            help="Robot poses (JSON/YAML): {pose_format, poses: [{image, T_base_flange or pose}]}."
        ),
    ],
    intrinsics: Annotated[
        Path, typer.Option(help="Camera intrinsics JSON (optional 'distortion': k1 k2 p1 p2 k3).")
    ],
    out: Annotated[Path, typer.Option(help="Calibration file to write (.json, .yaml).")],
    mode: Annotated[
        str, typer.Option(help="eye-to-hand (camera fixed) or eye-in-hand (camera on the arm).")
    ] = "eye-to-hand",
    board: Annotated[
        str, typer.Option(help="chessboard, charuco, or a board JSON (kind, cols, rows, ...).")
    ] = "chessboard",
    board_size: Annotated[
        str, typer.Option(help="Chessboard inner corners (charuco: squares), COLSxROWS.")
    ] = "9x6",
    square: Annotated[float, typer.Option(help="Square side, metres.")] = 0.03,
    marker: Annotated[float, typer.Option(help="ChArUco marker side, metres.")] = 0.022,
    dictionary: Annotated[str, typer.Option(help="ChArUco ArUco dictionary.")] = "DICT_5X5_100",
    method: Annotated[
        str, typer.Option(help="tsai, park, horaud, andreff, daniilidis, shah or li.")
    ] = "park",
    refine: Annotated[
        bool, typer.Option(help="Refine by reprojection error (robot poses taken as exact).")
    ] = False,
    images: Annotated[
        Path | None, typer.Option(help="Folder of the images (default: the poses file's).")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the calibration as JSON.")] = False,
) -> None:
    """Hand-eye calibration: T_base_camera (eye-to-hand) or T_flange_camera (eye-in-hand)
    from robot poses and images of a chessboard or ChArUco board; residuals per pose."""
    from bagreg.app.calibrate import CalibrateConfig, calibrate, observe, write_calibration
    from bagreg.io import read_intrinsics

    cfg = CalibrateConfig(mode=mode, method=method, refine=refine)
    spec = _board_spec(board, board_size, square, marker, dictionary)
    K = read_intrinsics(intrinsics)
    dist = json.loads(intrinsics.read_text()).get("distortion")
    obs, skipped = observe(poses, spec, K, dist, images)
    cal = calibrate(obs, K, cfg, dist, skipped)
    write_calibration(cal, out)
    body = cal.to_dict()
    if as_json:
        typer.echo(json.dumps(body))
        return
    c = body["calibration"]
    typer.echo(f"{cal.mode} calibration ({cal.method}) from {len(obs)} poses:")
    typer.echo(f"  pose  {'image':<24} {'mm':>7} {'deg':>7} {'px':>6}")
    for r in cal.residuals:
        typer.echo(
            f"  {r.index:>4}  {r.image:<24} {r.translation_mm:7.2f} {r.rotation_deg:7.3f} "
            f"{r.reprojection_px:6.2f}"
        )
    typer.echo(
        f"  rms   {'':<24} {c['rms_translation_mm']:7.2f} {c['rms_rotation_deg']:7.3f} "
        f"{c['rms_reprojection_px']:6.2f}"
    )
    for name in skipped:
        typer.echo(f"  skipped {name}: no board found", err=True)
    typer.echo(cal.names[0])
    for row in cal.T_camera_mount:
        typer.echo("  " + "  ".join(f"{v: .6f}" for v in row))
    typer.echo(f"  wrote {out}")


@app.command("serve")
def serve_cmd(
    host: Annotated[
        str | None, typer.Option(help="Address to bind (default: the config's, else loopback).")
    ] = None,
    port: Annotated[
        int | None, typer.Option(min=1, max=65535, help="Port (default: the config's, else 8000).")
    ] = None,
    config: Annotated[
        Path | None, typer.Option(help="YAML with service settings (limits, hand-eyes, ...).")
    ] = None,
    token: Annotated[str | None, typer.Option(help="API token required from clients.")] = None,
    rosbridge: Annotated[
        str | None,
        typer.Option(help="Publish each locate result to ROS through rosbridge, ws://HOST:9090."),
    ] = None,
    ros_poses_topic: Annotated[
        str | None, typer.Option(help="rosbridge: the PoseArray topic (/bagreg/poses).")
    ] = None,
    ros_result_topic: Annotated[
        str | None, typer.Option(help="rosbridge: the result JSON topic (/bagreg/result).")
    ] = None,
    ros_base_frame: Annotated[
        str | None, typer.Option(help="rosbridge: frame_id of the base frame (base_link).")
    ] = None,
    ros_version: Annotated[
        int | None, typer.Option(help="rosbridge: 1 or 2, the graph's ROS version (2).")
    ] = None,
) -> None:
    """Serve the HTTP API (/v1/locate, /v1/register, ...) with the models loaded once.

    With --rosbridge (or a `rosbridge:` section in the YAML) every locate result is also
    published to ROS: a geometry_msgs/PoseArray and a std_msgs/String with the JSON."""
    from bagreg.service.app import serve
    from bagreg.service.rosbridge import RosbridgePublisher, service_configs

    ros_options = {
        "url": rosbridge,
        "poses_topic": ros_poses_topic,
        "result_topic": ros_result_topic,
        "base_frame": ros_base_frame,
        "ros_version": ros_version,
    }
    flags = {"host": host, "port": port, "token": token}  # only those given override the YAML
    cfg, ros_cfg = service_configs(
        config, {k: v for k, v in flags.items() if v is not None}, ros_options
    )
    publisher = RosbridgePublisher(ros_cfg) if ros_cfg is not None else None
    typer.echo(f"bagreg serve: http://{cfg.host}:{cfg.port} (OpenAPI at /docs)", err=True)
    if publisher is not None:
        typer.echo(
            f"  publishing to rosbridge {ros_cfg.url}: {ros_cfg.poses_topic} (PoseArray), "
            f"{ros_cfg.result_topic} (String)",
            err=True,
        )
    try:
        serve(cfg, None if publisher is None else publisher.publish)
    finally:
        if publisher is not None:
            publisher.close()


def main() -> None:
    """Console entry point: user errors become one line on stderr and exit code 2."""
    try:
        app()
    except BagregError as e:
        typer.echo(f"bagreg: error: {e}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        typer.echo("bagreg: interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":
    main()
