"""The HTTP service as a robot cell uses it: a real server process, a real HTTP client."""

import concurrent.futures
import io
import json
import socket
import subprocess
import sys
import time

import httpx
import numpy as np
import pytest

from bagreg.data.scenes import SceneConfig, render_scene, write_scene


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start_server(*args: str, ready: str = "/readyz") -> tuple[subprocess.Popen, str]:
    """A ``bagreg serve`` process on a free loopback port, once ``ready`` answers 200."""
    port = _free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "bagreg.cli", "serve", "--port", str(port), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    base = f"http://127.0.0.1:{port}"
    deadline = time.time() + 120
    while time.time() < deadline:
        try:
            if httpx.get(f"{base}{ready}", timeout=2).status_code == 200:
                return proc, base
        except httpx.HTTPError:
            pass
        if proc.poll() is not None:
            raise RuntimeError(proc.stderr.read())
        time.sleep(0.5)
    proc.kill()
    raise RuntimeError("the server did not become ready")


@pytest.fixture(scope="module")
def scene_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("scene")
    scene = render_scene(
        1,
        SceneConfig(
            deformation=0.0, bags=(1, 1), second_layer_probability=0, templates=("cement_25kg",)
        ),
    )
    write_scene(scene, d, "s")
    return d, scene


@pytest.fixture(scope="module")
def server(tmp_path_factory, scene_files):
    d = tmp_path_factory.mktemp("server")
    cfg = d / "service.yaml"
    cfg.write_text(
        f"max_body_mb: 8\ntimeout_s: 60\nhand_eye:\n  cell1: {scene_files[0] / 's_hand_eye.json'}\n"
    )
    proc, base = _start_server("--config", str(cfg))
    yield base
    proc.terminate()
    proc.wait(timeout=20)


def test_health_templates_methods_openapi(server):
    assert httpx.get(f"{server}/healthz").json() == {"status": "ok"}
    r = httpx.get(f"{server}/v1/templates", headers={"X-Request-ID": "abc"})
    assert r.status_code == 200 and r.headers["X-Request-ID"] == "abc"
    assert len(r.json()["templates"]) == 8 and float(r.headers["X-Time-Ms"]) >= 0
    names = {m["name"] for m in httpx.get(f"{server}/v1/methods").json()["methods"]}
    assert {"icp", "ransac", "dcdnet"} <= names
    assert "/v1/locate" in httpx.get(f"{server}/openapi.json").json()["paths"]


def test_locate_ply_and_depth_png(server, scene_files):
    d, scene = scene_files
    body = (d / "s.ply").read_bytes()
    r = httpx.post(
        f"{server}/v1/locate",
        params={"template": "cement_25kg", "hand_eye": "cell1", "pose_format": "abb"},
        content=body,
        timeout=60,
    )
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["frame"] == "base" and len(out["bags"]) == 1 and out["request_id"]
    T_true = scene.T_base_world @ scene.bags[0].T_world_bag
    assert np.linalg.norm(np.array(out["bags"][0]["position"]) - T_true[:3, 3]) < 0.005
    assert "abb" in out["bags"][0]["pose"]
    K = json.loads((d / "s_intrinsics.json").read_text())
    r = httpx.post(
        f"{server}/v1/locate",
        params={
            "template": "cement_25kg",
            "format": "png",
            **{k: K[k] for k in ("fx", "fy", "cx", "cy")},
        },
        content=(d / "s_depth.png").read_bytes(),
        timeout=60,
    )
    assert r.status_code == 200, r.text
    assert r.json()["frame"] == "camera" and len(r.json()["bags"]) == 1
    # a mixed-pallet call: sizes as well as names; the sack reported with its own template
    r = httpx.post(
        f"{server}/v1/locate",
        params={"template": "cement_25kg,box:0.4x0.3x0.2", "hand_eye": "cell1"},
        content=body,
        timeout=60,
    )
    assert r.status_code == 200, r.text
    assert [b["template"] for b in r.json()["bags"]] == ["cement_25kg"]


def test_register_json(server):
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(300, 3)) * [1.0, 0.5, 0.2]
    r = httpx.post(
        f"{server}/v1/register",
        json={"source": (pts + 0.05).tolist(), "template": pts.tolist(), "method": "icp"},
        timeout=60,
    )
    assert r.status_code == 200, r.text
    assert np.allclose(np.array(r.json()["translation"]), -0.05, atol=1e-4)


@pytest.mark.parametrize(
    "case",
    [
        "empty",
        "truncated",
        "nan",
        "too_big",
        "wrong_type",
        "unknown_template",
        "template_file",
        "bad_box",
        "unknown_format",
        "missing_template",
        "bad_json",
        "png_without_intrinsics",
        "unknown_hand_eye",
    ],
)
def test_error_paths(server, scene_files, case):
    d, _ = scene_files
    url, kw = f"{server}/v1/locate", {"params": {"template": "cement_25kg"}}
    ply = (d / "s.ply").read_bytes()
    if case == "empty":
        kw["content"], expect = b"", 400
    elif case == "truncated":
        kw["content"], expect = ply[: len(ply) // 3], 400
    elif case == "nan":
        buf = io.BytesIO()
        np.save(buf, np.full((100, 3), np.nan))
        kw.update(content=buf.getvalue(), params={"template": "cement_25kg", "format": "npy"})
        expect = 400
    elif case == "too_big":
        kw["content"], expect = b"0" * (80 * 2**20), 413  # 10x the configured 8 MB
    elif case == "wrong_type":
        url, kw, expect = (
            f"{server}/v1/register",
            {"content": b"x y z", "headers": {"content-type": "text/plain"}},
            415,
        )
    elif case == "unknown_template":
        kw.update(content=ply, params={"template": "potatoes"})
        expect = 404
    elif case == "template_file":  # the service never reads a path of its own disk
        kw.update(content=ply, params={"template": "cement_25kg,/etc/passwd"})
        expect = 404
    elif case == "bad_box":
        kw.update(content=ply, params={"template": "box:0x0.3x0.2"})
        expect = 400
    elif case == "unknown_format":
        kw.update(content=ply, params={"template": "cement_25kg", "format": "obj"})
        expect = 415
    elif case == "missing_template":
        kw = {"content": ply}
        expect = 400
    elif case == "bad_json":
        url, kw, expect = (
            f"{server}/v1/register",
            {"content": b"{nope", "headers": {"content-type": "application/json"}},
            400,
        )
    elif case == "png_without_intrinsics":
        kw.update(
            content=(d / "s_depth.png").read_bytes(),
            params={"template": "cement_25kg", "format": "png"},
        )
        expect = 400
    else:
        kw.update(content=ply, params={"template": "cement_25kg", "hand_eye": "cell9"})
        expect = 404
    r = httpx.post(url, timeout=60, **kw)
    assert r.status_code == expect, r.text
    body = r.json()
    assert body["error"]["message"] and body["request_id"]
    assert "Traceback" not in r.text


def test_concurrent_requests(server, scene_files):
    d, _ = scene_files
    body = (d / "s.ply").read_bytes()

    def call(i):
        return httpx.post(
            f"{server}/v1/locate",
            params={"template": "cement_25kg"},
            content=body,
            headers={"X-Request-ID": f"req-{i}"},
            timeout=120,
        )

    with concurrent.futures.ThreadPoolExecutor(6) as pool:
        rs = list(pool.map(call, range(6)))
    assert all(r.status_code == 200 for r in rs)
    assert [r.json()["request_id"] for r in rs] == [f"req-{i}" for i in range(6)]
    positions = [r.json()["bags"][0]["position"] for r in rs]
    assert np.allclose(positions, positions[0])  # no shared state was corrupted


def test_non_loopback_needs_a_token():
    from bagreg.errors import BagregError
    from bagreg.service.app import ServiceConfig

    with pytest.raises(BagregError, match="token"):
        ServiceConfig(host="0.0.0.0")
    assert ServiceConfig(host="0.0.0.0", token="s3cret").token == "s3cret"


def test_token_is_required_when_configured():
    proc, base = _start_server("--token", "s3cret", ready="/healthz")
    try:
        r = httpx.get(f"{base}/v1/templates")
        assert r.status_code == 401 and r.json()["error"]["code"] == "unauthorized"
        ok = httpx.get(f"{base}/v1/templates", headers={"Authorization": "Bearer s3cret"})
        assert ok.status_code == 200
        assert httpx.get(f"{base}/healthz").status_code == 200  # probes need no token
    finally:
        proc.terminate()
        proc.wait(timeout=20)
