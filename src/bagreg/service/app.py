"""``bagreg serve``: the HTTP API a robot cell calls, with the templates and model loaded once.

Endpoints: ``POST /v1/locate`` (body: a PLY/PCD/NPY/XYZ cloud or a depth PNG, as raw bytes;
``?format=`` names it, else its first bytes do), ``POST /v1/register`` (JSON with two clouds),
``GET /v1/templates``, ``GET /v1/methods``, ``GET /healthz``, ``GET /readyz``, and the OpenAPI
schema at ``/openapi.json``. With a token configured, every ``/v1`` route needs it
(``require_token``); probes and the schema do not.

Work runs on ``workers`` threads (default two), off the event loop, which stays free for
health checks. Measured with 8 clients on two cores (benchmarks/results/bm_service.json):
one worker 2.6 requests/s, two 2.9 (Open3D and torch each use both cores already, so more
threads mostly queue). A request that times out
is answered 504 at once, but its work still finishes before the worker takes the next one.
Every response carries a request id (the client's ``X-Request-ID`` or a new one) and its
timing, and each request is one JSON log line. Errors are JSON
``{"error": {"code", "message"}, "request_id"}``; a server error never shows a traceback.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import hmac
import ipaddress
import json
import logging
import tempfile
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, NamedTuple

import numpy as np
from fastapi import APIRouter, Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.exceptions import HTTPException as StarletteHTTPException

from bagreg.errors import BagregError, PointCloudFileError
from bagreg.io.types import PointCloud

log = logging.getLogger("bagreg.service")

CLOUD_FORMATS = {"ply": ".ply", "pcd": ".pcd", "npy": ".npy", "xyz": ".xyz", "png": ".png"}


@dataclass(frozen=True)
class ServiceConfig:
    #: address to bind; anything but loopback needs a token
    host: str = "127.0.0.1"
    port: int = 8000
    #: largest request body accepted, megabytes
    max_body_mb: float = 64.0
    #: largest cloud accepted, points
    max_points: int = 3_000_000
    #: a request that takes longer is answered 504
    timeout_s: float = 20.0
    #: bearer token required in ``Authorization`` (None: none, loopback only)
    token: str | None = None
    #: hand-eye calibrations by id: {id: path to a T_base_camera file}
    hand_eye: dict[str, str] = field(default_factory=dict)
    #: registration method of /v1/locate (icp, ransac, fgr, dcdnet) and its weights
    locate_method: str = "icp"
    weights: str | None = None
    #: worker threads doing the registrations (2 measured best on two cores)
    workers: int = 2
    #: the cell's other ``locate`` settings (``LocateConfig``'s keys, as in ``locate --config``'s
    #: ``locate`` section: ``roi``, ``floor_z``, ``min_confidence``, ...), for every request
    locate: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.locate_config()  # a wrong key or type stops the start, naming it
        loopback = self.host in ("localhost",) or _is_loopback(self.host)
        if self.workers < 1:
            raise BagregError(f"workers must be >= 1, got {self.workers}")
        if not loopback and not self.token:
            raise BagregError(
                f"serving on {self.host} (not loopback) needs an API token: pass "
                "--token (clients send 'Authorization: Bearer TOKEN')"
            )

    def locate_config(self) -> Any:
        """The ``LocateConfig`` of every ``/v1/locate``: the ``locate`` section with
        ``locate_method`` and ``weights``."""
        from bagreg.app.config import LocateConfig
        from bagreg.config import from_dict

        for key, instead in (("method", "locate_method"), ("weights", "weights")):
            if key in self.locate:
                raise BagregError(f"service config: locate.{key}: set {instead} instead")
        return from_dict(
            LocateConfig,
            {**self.locate, "method": self.locate_method, "weights": self.weights},
            "service config: locate",
        )


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class ApiError(Exception):
    def __init__(self, status: int, code: str, message: str) -> None:
        super().__init__(message)
        self.status, self.code, self.message = status, code, message


# --- what the handlers share -------------------------------------------------------------


class Service:
    """The state of one app: its config, the hand-eye calibrations (read at start-up, so a
    bad file fails then), the worker threads and whether the warm-up has finished."""

    def __init__(
        self, cfg: ServiceConfig, on_result: Callable[[Any, dict], None] | None = None
    ) -> None:
        from bagreg.io.poses import read_hand_eye

        self.cfg = cfg
        #: called with (locate result, its JSON) after each successful /v1/locate, on the
        #: worker thread (e.g. RosbridgePublisher.publish)
        self.on_result = on_result
        self.hand_eyes = {k: read_hand_eye(v) for k, v in cfg.hand_eye.items()}
        self.locate_cfg = cfg.locate_config()
        self.executor = concurrent.futures.ThreadPoolExecutor(
            max_workers=cfg.workers, thread_name_prefix="bagreg"
        )
        self.ready = False

    async def run(self, fn: Callable[..., Any], *args: Any) -> Any:
        """``fn(*args)`` on a worker thread; 504 after ``timeout_s`` (the work still ends)."""
        fut = asyncio.get_running_loop().run_in_executor(self.executor, fn, *args)
        try:
            return await asyncio.wait_for(asyncio.shield(fut), self.cfg.timeout_s)
        except TimeoutError:
            raise ApiError(
                504, "timeout", f"the request took longer than {self.cfg.timeout_s:g} s"
            ) from None

    async def read_body(self, request: Request) -> bytes:
        """The request body, refused when empty or over ``max_body_mb``."""
        body = await request.body()
        limit = self.cfg.max_body_mb
        if len(body) > limit * 2**20:
            raise ApiError(
                413,
                "body_too_large",
                f"the body is {len(body) / 2**20:.1f} MB; the limit is {limit:g} MB",
            )
        if not body:
            raise ApiError(400, "empty_body", "the request body is empty; send the point cloud")
        return body


def _service(request: Request) -> Service:
    return request.app.state.service


def warm_up(svc: Service) -> None:
    """Pays, before the first request, for what the first request would: imports, the
    templates and their normals, one ``locate`` with the service's own method and weights
    (for dcdnet: the very network ``locate`` loads, not a default one), and one of a carton
    pallet (the carton search's compiled kernels loaded: ~1 s, else on the first request)."""
    from bagreg.app.locate import LocateConfig, locate, resolve_template, warm_up_cartons
    from bagreg.data.bags import TEMPLATES

    for name in TEMPLATES:
        resolve_template(name)
    cfg = LocateConfig(method=svc.cfg.locate_method, weights=svc.cfg.weights)
    locate(warm_up_scene(), WARM_UP_TEMPLATE, None, cfg)
    warm_up_cartons()
    svc.ready = True


def _warm_up_or_log(svc: Service) -> None:  # a failure: /readyz stays 503, the log says why
    try:
        warm_up(svc)
    except Exception:
        log.exception("warm-up failed; /readyz stays 'not ready'")


#: the template of the warm-up scene: one sack of it, seen by a 320 x 240 camera
WARM_UP_TEMPLATE = "cement_25kg"


def warm_up_scene() -> np.ndarray:
    """The camera-frame points ``(H*W, 3)`` (NaN: no depth) of a small rendered scene with
    one undeformed sack, for the warm-up ``locate``."""
    from bagreg.data.scenes import CameraModel, SceneConfig, render_scene
    from bagreg.io import depth_to_points

    one_sack = SceneConfig(
        bags=(1, 1), second_layer_probability=0.0, deformation=0.0, templates=(WARM_UP_TEMPLATE,)
    )
    scene = render_scene(0, one_sack, CameraModel(width=320, height=240))
    return depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)


# --- authentication, envelope, errors ------------------------------------------------------

_bearer = HTTPBearer(
    auto_error=False, description="the service's API token (`bagreg serve --token`)"
)


def token_matches(given: str | None, token: str) -> bool:
    """Whether the client's bearer token is the service's (in constant time)."""
    return given is not None and hmac.compare_digest(given.encode(), token.encode())


def require_token(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
) -> None:
    """The dependency of every ``/v1`` route: 401 unless ``Authorization: Bearer TOKEN``
    carries the configured token (no check when none is configured)."""
    token = _service(request).cfg.token
    if token and not token_matches(credentials and credentials.credentials, token):
        raise ApiError(
            401, "unauthorized", "missing or wrong API token (send 'Authorization: Bearer TOKEN')"
        )


async def envelope(request: Request, call_next):
    """Every request: an id, the body-size limit, a JSON 500 for bugs, timing and a log line."""
    rid = request.headers.get("x-request-id") or uuid.uuid4().hex
    request.state.rid = rid
    t0 = time.perf_counter()
    limit = _service(request).cfg.max_body_mb
    length = request.headers.get("content-length")
    if length is not None and length.isdigit() and int(length) > limit * 2**20:
        resp = _error(
            413,
            "body_too_large",
            f"the body is {int(length) / 2**20:.1f} MB; the limit is {limit:g} MB",
            rid,
        )
        return _finish(request, resp, rid, t0)
    try:
        resp = await call_next(request)
    except Exception:  # a bug: log it with its traceback, tell the client nothing more
        log.exception("internal error in %s %s (request %s)", request.method, request.url.path, rid)
        resp = _error(
            500,
            "internal_error",
            f"internal error; the server log has the details under request id {rid}",
            rid,
        )
    return _finish(request, resp, rid, t0)


def _finish(request: Request, resp, rid: str, t0: float):
    ms = (time.perf_counter() - t0) * 1000.0
    resp.headers["X-Request-ID"] = rid
    resp.headers["X-Time-Ms"] = f"{ms:.1f}"
    line = {
        "request_id": rid,
        "method": request.method,
        "path": request.url.path,
        "status": resp.status_code,
        "time_ms": round(ms, 1),
    }
    log.info(json.dumps(line))
    return resp


async def _api_error(request: Request, exc: ApiError):
    return _error(exc.status, exc.code, exc.message, request.state.rid)


async def _user_error(request: Request, exc: BagregError):
    return _error(400, "bad_input", str(exc), request.state.rid)


async def _validation_error(request: Request, exc: RequestValidationError):
    what = "; ".join(
        f"{'.'.join(str(p) for p in e.get('loc', ()))}: {e.get('msg')}" for e in exc.errors()
    )
    return _error(400, "bad_request", what, request.state.rid)


async def _http_error(request: Request, exc: StarletteHTTPException):
    return _error(exc.status_code, "http_error", str(exc.detail), request.state.rid)


def _error(status: int, code: str, message: str, rid: str) -> JSONResponse:
    return JSONResponse(
        status_code=status, content={"error": {"code": code, "message": message}, "request_id": rid}
    )


# --- request bodies ------------------------------------------------------------------------


def sniff_format(body: bytes) -> str:
    """The cloud format of a request body from its first bytes: ``ply``, ``pcd`` (``# .PCD``
    or a ``VERSION``/``FIELDS`` line first), ``npy``, ``png``, else ``xyz`` text."""
    if body.startswith(b"ply"):
        return "ply"
    if body.startswith(b"\x93NUMPY"):
        return "npy"
    if body.startswith(b"\x89PNG\r\n\x1a\n"):
        return "png"
    for line in body[:4096].splitlines():
        line = line.strip()
        if line.upper().startswith(b"# .PCD"):
            return "pcd"
        if not line or line.startswith(b"#"):
            continue
        return "pcd" if line.split()[0].upper() in (b"VERSION", b"FIELDS") else "xyz"
    return "xyz"


class DepthQuery(NamedTuple):
    """The query parameters a depth PNG needs (pixels; ``depth_scale`` units per metre)."""

    fx: float | None
    fy: float | None
    cx: float | None
    cy: float | None
    depth_scale: float


def read_body_cloud(body: bytes, fmt: str, depth: DepthQuery) -> PointCloud:
    """The cloud in a request body of format ``fmt`` (a key of ``CLOUD_FORMATS``). A bad
    body is a 400 that speaks of "the request body", never of the server's files."""
    from bagreg.io import read_point_cloud

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"upload{CLOUD_FORMATS[fmt]}"
        path.write_bytes(body)
        try:
            return _read_depth_body(path, depth) if fmt == "png" else read_point_cloud(path)
        except PointCloudFileError as e:
            problem = e.problem.replace(str(path), "the request body")
            raise ApiError(400, "bad_input", f"the request body ({fmt}): {problem}") from None


def _read_depth_body(path: Path, depth: DepthQuery) -> PointCloud:
    from PIL import Image

    from bagreg.io import CameraIntrinsics, read_depth_image

    if None in (depth.fx, depth.fy, depth.cx, depth.cy):
        raise ApiError(
            400,
            "missing_intrinsics",
            "a depth PNG needs fx, fy, cx and cy (and depth_scale) as query parameters",
        )
    try:
        with Image.open(path) as im:
            w, h = im.size
    except OSError:
        raise ApiError(400, "bad_image", "the request body is not a PNG image") from None
    K = CameraIntrinsics(w, h, depth.fx, depth.fy, depth.cx, depth.cy, depth.depth_scale)
    return read_depth_image(path, K)


class RegisterRequest(NamedTuple):
    """A ``/v1/register`` body: two ``(N, 3)`` clouds, the method and its refinement."""

    source: np.ndarray
    template: np.ndarray
    method: str
    refine: str


def parse_register_body(body: bytes, max_points: int) -> RegisterRequest:
    """Parses and checks a ``/v1/register`` JSON body; ``ApiError`` 400/413 when it is bad."""
    usage = "expected source and template as lists of [x, y, z]"
    try:
        data = json.loads(body)
        src = np.asarray(data["source"], dtype=np.float64)
        tmpl = np.asarray(data["template"], dtype=np.float64)
    except RecursionError:
        raise ApiError(400, "bad_json", f"the JSON is nested too deeply; {usage}") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise ApiError(400, "bad_json", f"{usage} ({type(e).__name__}: {e})") from None
    for what, arr in (("source", src), ("template", tmpl)):
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise ApiError(
                400, "bad_points", f"{what}: expected (N, 3) points, got shape {arr.shape}"
            )
        if len(arr) > max_points:
            raise ApiError(
                413, "too_many_points", f"{what} has {len(arr)} points; the limit is {max_points}"
            )
    method, refine = str(data.get("method", "icp")), str(data.get("refine", "none"))
    return RegisterRequest(src, tmpl, method, refine)


# --- handlers ------------------------------------------------------------------------------


async def healthz() -> dict:
    return {"status": "ok"}


async def readyz(request: Request):
    svc = _service(request)
    if not svc.ready:
        return _error(503, "not_ready", "still loading templates and models", request.state.rid)
    return {"ready": True, "locate_method": svc.cfg.locate_method}


async def templates(request: Request) -> dict:
    from bagreg.data.bags import TEMPLATES

    return {
        "templates": [
            {"name": n, "length_m": s.length, "width_m": s.width, "height_m": s.height}
            for n, s in TEMPLATES.items()
        ],
        "request_id": request.state.rid,
    }


async def methods(request: Request) -> dict:
    from bagreg.methods import list_methods

    return {"methods": [m._asdict() for m in list_methods()], "request_id": request.state.rid}


async def register(request: Request) -> dict:
    """``POST /v1/register``: JSON ``{"source", "template", "method", "refine"}``."""
    if "application/json" not in request.headers.get("content-type", ""):
        raise ApiError(
            415,
            "unsupported_media_type",
            'send JSON: {"source": [[x, y, z], ...], "template": [[x, y, z], ...], '
            '"method": "icp"}',
        )
    svc = _service(request)
    req = parse_register_body(await svc.read_body(request), svc.cfg.max_points)
    out = await svc.run(register_work, req)
    return {**out, "request_id": request.state.rid}


def register_work(req: RegisterRequest) -> dict:
    from bagreg.methods import get_method, refine_with_icp

    res = get_method(req.method).register(req.source, req.template)
    if req.refine == "icp":
        res = refine_with_icp(res, req.source, req.template)
    return res.to_json()


class LocateQuery(NamedTuple):
    """The checked query of a ``/v1/locate`` request (``format`` None: sniffed)."""

    template: str
    format: str | None
    pose_format: str
    hand_eye: str | None
    depth: DepthQuery


def check_locate_query(q: LocateQuery, hand_eyes: dict[str, np.ndarray]) -> None:
    """``ApiError`` 4xx for an unknown format, pose format, template or hand-eye."""
    from bagreg.data.bags import TEMPLATES
    from bagreg.io.poses import POSE_FORMATS

    if q.format is not None and q.format not in CLOUD_FORMATS:
        raise ApiError(
            415,
            "unsupported_format",
            f"format {q.format!r}: send one of {', '.join(CLOUD_FORMATS)} (or leave it out: "
            "the body's first bytes tell)",
        )
    if q.pose_format not in POSE_FORMATS:
        raise ApiError(
            400,
            "bad_pose_format",
            f"pose_format {q.pose_format!r}: choose one of {', '.join(POSE_FORMATS)}",
        )
    for item in q.template.split(","):  # names, box:/sack: sizes; never a server file
        item = item.strip()
        if item in TEMPLATES:
            continue
        if not item.startswith(("box:", "sack:")):
            raise ApiError(
                404,
                "unknown_template",
                f"unknown template {item!r}; GET /v1/templates lists them, or give "
                "box:LxWxH / sack:LxWxH (metres), comma-separated for a mixed pallet",
            )
        from bagreg.app.templates import parse_templates
        from bagreg.errors import ConfigError

        try:
            parse_templates(item)
        except ConfigError as e:
            raise ApiError(400, "bad_template", str(e)) from None
    if q.hand_eye is not None and q.hand_eye not in hand_eyes:
        raise ApiError(
            404,
            "unknown_hand_eye",
            f"no hand-eye calibration {q.hand_eye!r}; configured: {', '.join(hand_eyes) or 'none'}",
        )


async def locate_endpoint(
    request: Request,
    template: str,
    format: str | None = None,
    pose_format: str = "json",
    hand_eye: str | None = None,
    fx: float | None = None,
    fy: float | None = None,
    cx: float | None = None,
    cy: float | None = None,
    depth_scale: float = 1000.0,
) -> dict:
    """``POST /v1/locate``: the body is a PLY, PCD, NPY or XYZ cloud or a depth PNG (raw
    bytes; ``format`` names it, else its first bytes do)."""
    svc = _service(request)
    q = LocateQuery(
        template, format, pose_format, hand_eye, DepthQuery(fx, fy, cx, cy, depth_scale)
    )
    check_locate_query(q, svc.hand_eyes)
    body = await svc.read_body(request)
    out = await svc.run(locate_work, svc, q, body)
    return {**out, "request_id": request.state.rid}


def locate_work(svc: Service, q: LocateQuery, body: bytes) -> dict:
    from bagreg.app.locate import locate

    cloud = read_body_cloud(body, q.format or sniff_format(body), q.depth)
    if len(cloud) > svc.cfg.max_points:
        raise ApiError(
            413,
            "too_many_points",
            f"the cloud has {len(cloud)} points; the limit is {svc.cfg.max_points}",
        )
    res = locate(
        cloud.points,
        q.template,
        svc.hand_eyes.get(q.hand_eye) if q.hand_eye else None,
        svc.locate_cfg,
    )
    out = res.to_json(q.pose_format)
    out["input"] = {"points": len(cloud), "dropped_non_finite": cloud.num_dropped}
    if svc.on_result is not None:
        svc.on_result(res, out)
    return out


# --- the app -------------------------------------------------------------------------------


def create_app(cfg: ServiceConfig, on_result: Callable[[Any, dict], None] | None = None) -> FastAPI:
    """The FastAPI app of ``cfg``: its routes, the token check, the envelope and warm-up;
    ``on_result(locate_result, body)`` is called after each successful ``/v1/locate``."""
    from bagreg import __version__

    svc = Service(cfg, on_result)  # reads the hand-eye files: a bad one fails at start-up

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        asyncio.get_running_loop().run_in_executor(svc.executor, _warm_up_or_log, svc)
        yield
        svc.executor.shutdown(wait=False, cancel_futures=True)

    app = FastAPI(
        title="bagreg",
        version=__version__,
        lifespan=lifespan,
        description="Packaging-bag positioning for robot grasping.",
    )
    app.state.service = svc
    app.middleware("http")(envelope)
    app.add_exception_handler(ApiError, _api_error)
    app.add_exception_handler(BagregError, _user_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_api_route("/healthz", healthz, methods=["GET"])
    app.add_api_route("/readyz", readyz, methods=["GET"])
    v1 = APIRouter(prefix="/v1", dependencies=[Depends(require_token)])
    v1.add_api_route("/templates", templates, methods=["GET"])
    v1.add_api_route("/methods", methods, methods=["GET"])
    v1.add_api_route("/register", register, methods=["POST"])
    v1.add_api_route("/locate", locate_endpoint, methods=["POST"])
    app.include_router(v1)
    return app


def serve(cfg: ServiceConfig, on_result: Callable[[Any, dict], None] | None = None) -> None:
    """Runs the service until interrupted (``on_result``: see ``create_app``)."""
    import uvicorn

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    uvicorn.run(
        create_app(cfg, on_result),
        host=cfg.host,
        port=cfg.port,
        log_level="warning",
        access_log=False,
    )
