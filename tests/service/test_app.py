"""The service app in process (FastAPI's TestClient): bodies, formats, tokens, warm-up."""

import io
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from bagreg.io import write_ply
from bagreg.service.app import ServiceConfig, create_app


def _pcd(points: np.ndarray, width: int, height: int) -> bytes:
    """A binary PCD of ``points`` ``(H*W, 3)``, organised when ``height > 1``."""
    head = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n"
        f"TYPE F F F\nCOUNT 1 1 1\nWIDTH {width}\nHEIGHT {height}\n"
        f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {width * height}\nDATA binary\n"
    )
    return head.encode() + points.astype("<f4").tobytes()


def _bodies(points: np.ndarray, tmp_path) -> dict[str, bytes]:
    """The same cloud as a PLY, PCD, XYZ and NPY request body."""
    npy = io.BytesIO()
    np.save(npy, points)
    xyz = io.StringIO()
    np.savetxt(xyz, points)
    return {
        "ply": write_ply(tmp_path / "c.ply", points).read_bytes(),
        "pcd": _pcd(points, len(points), 1),
        "xyz": xyz.getvalue().encode(),
        "npy": npy.getvalue(),
    }


@pytest.fixture(scope="module")
def scene():
    from bagreg.data.scenes import SceneConfig, render_scene

    cfg = SceneConfig(
        deformation=0.0, bags=(1, 1), second_layer_probability=0, templates=("cement_25kg",)
    )
    return render_scene(3, cfg)


def test_sniff_format():
    from bagreg.service.app import sniff_format

    assert sniff_format(b"ply\nformat ascii 1.0\n") == "ply"
    assert sniff_format(b"# .PCD v0.7 - Point Cloud Data\nVERSION 0.7\n") == "pcd"
    assert sniff_format(b"VERSION .7\nFIELDS x y z\n") == "pcd"
    assert sniff_format(b"# made by hand\nFIELDS x y z\n") == "pcd"
    assert sniff_format(b"\x93NUMPY\x01\x00") == "npy"
    assert sniff_format(b"\x89PNG\r\n\x1a\n....") == "png"
    assert sniff_format(b"# x y z\n0.1 0.2 0.3\n") == "xyz"
    assert sniff_format(b"") == "xyz"


def test_read_body_cloud_reads_each_format_alike(tmp_path):
    from bagreg.service.app import DepthQuery, read_body_cloud, sniff_format

    pts = np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32).astype(np.float64)
    for fmt, body in _bodies(pts, tmp_path).items():
        assert sniff_format(body) == fmt
        cloud = read_body_cloud(body, fmt, DepthQuery(None, None, None, None, 1000.0))
        np.testing.assert_allclose(cloud.points, pts, atol=1e-6, err_msg=fmt)


def test_locate_takes_a_pcd_body_without_a_format(scene):
    from bagreg.io import depth_to_points

    grid = depth_to_points(scene.depth, scene.intrinsics)  # (H, W, 3), NaN where invalid
    h, w = grid.shape[:2]
    client = TestClient(create_app(ServiceConfig(timeout_s=120)))
    r = client.post(
        "/v1/locate", params={"template": "cement_25kg"}, content=_pcd(grid.reshape(-1, 3), w, h)
    )
    assert r.status_code == 200, r.text
    assert len(r.json()["bags"]) == 1 and r.json()["input"]["points"] < h * w
    T_camera_bag = np.linalg.inv(scene.T_world_camera) @ scene.bags[0].T_world_bag
    assert np.linalg.norm(np.array(r.json()["bags"][0]["position"]) - T_camera_bag[:3, 3]) < 0.01


@pytest.mark.parametrize(
    "body,fmt,problem",
    [
        (b"ply\nformat ascii 1.0\nelement vertex 3\n", None, "no 'end_header'"),
        (b"hello world\n", None, "not a table of numbers"),
        (b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\n", None, "ends before its DATA line"),
        (b"0 0 0\n1 1 1\n", "ply", "not a PLY file"),
    ],
)
def test_bad_bodies_are_400_and_never_show_a_server_path(body, fmt, problem):
    client = TestClient(create_app(ServiceConfig()))
    params = {"template": "cement_25kg"} | ({"format": fmt} if fmt else {})
    r = client.post("/v1/locate", params=params, content=body)
    assert r.status_code == 400, r.text
    msg = r.json()["error"]["message"]
    assert msg.startswith("the request body") and problem in msg
    assert "upload" not in msg and "/tmp" not in msg and "tmp" not in msg


def test_deeply_nested_register_json_is_400():
    client = TestClient(create_app(ServiceConfig()))
    body = b'{"source": ' + b"[" * 100_000 + b"]" * 100_000 + b', "template": [[0, 0, 0]]}'
    r = client.post("/v1/register", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 400, r.text
    assert r.json()["error"]["code"] == "bad_json" and "nested" in r.json()["error"]["message"]


def test_token_missing_wrong_and_right():
    client = TestClient(create_app(ServiceConfig(token="s3cret")))
    for headers in ({}, {"Authorization": "Bearer s3cre"}, {"Authorization": "Bearer s3cretX"},
                    {"Authorization": "Basic s3cret"}, {"Authorization": "s3cret"}):  # fmt: skip
        r = client.get("/v1/templates", headers=headers)
        assert r.status_code == 401, headers
        assert r.json()["error"]["code"] == "unauthorized" and r.json()["request_id"]
    r = client.post("/v1/locate", params={"template": "cement_25kg"}, content=b"0 0 0\n")
    assert r.status_code == 401  # refused before the body is looked at
    ok = client.get("/v1/templates", headers={"Authorization": "Bearer s3cret"})
    assert ok.status_code == 200 and len(ok.json()["templates"]) == 8
    assert client.get("/healthz").status_code == 200  # probes need no token
    schema = client.get("/openapi.json")  # nor the schema (the /docs page loads it)
    assert (
        schema.status_code == 200 and "HTTPBearer" in schema.json()["components"]["securitySchemes"]
    )


def test_token_matches_in_constant_time_helper():
    from bagreg.service.app import token_matches

    assert token_matches("s3cret", "s3cret")
    assert not token_matches("s3cre", "s3cret") and not token_matches(None, "s3cret")
    assert not token_matches("sécret", "s3cret")  # non-ASCII: no TypeError


@pytest.mark.slow
def test_warm_up_loads_the_network_that_locate_uses():
    """With locate_method dcdnet, the first /v1/locate after /readyz loads no weights (the
    warm-up used to load the ModelNet40 network while locate uses the bag one)."""
    from bagreg.methods.learned import _load

    _load.cache_clear()
    try:
        from bagreg.service.app import warm_up_scene

        points = warm_up_scene()
    except ImportError:  # before the fix: the same small scene, made here
        from bagreg.data.scenes import CameraModel, SceneConfig, render_scene
        from bagreg.io import depth_to_points

        sc = SceneConfig(bags=(1, 1), second_layer_probability=0.0, deformation=0.0,
                         templates=("cement_25kg",))  # fmt: skip
        s = render_scene(0, sc, CameraModel(width=320, height=240))
        points = depth_to_points(s.depth, s.intrinsics).reshape(-1, 3)
    body = io.BytesIO()
    np.save(body, points)
    with TestClient(create_app(ServiceConfig(locate_method="dcdnet", timeout_s=120))) as client:
        deadline = time.time() + 600  # the first network call: ~30-60 s on a busy 2-core box
        while client.get("/readyz").status_code != 200:
            assert time.time() < deadline, "the warm-up did not finish"
            time.sleep(0.2)
        loaded = _load.cache_info().misses
        assert loaded >= 1
        params = {"template": "cement_25kg", "format": "npy"}
        r = client.post("/v1/locate", params=params, content=body.getvalue())
        assert r.status_code == 200, r.text
        assert _load.cache_info().misses == loaded, "the first request loaded weights"


def test_the_configs_locate_section_applies_to_every_request(tmp_path, scene):
    """``locate: {floor_z: ...}`` in the service config: a request with a hand-eye gets the
    depth offset measured on the floor (in its settings); one without is a 4xx naming it."""
    import json

    from bagreg.io import depth_to_points

    grid = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    he = tmp_path / "he.json"
    he.write_text(json.dumps({"T_base_camera": scene.T_base_camera.tolist()}))
    cfg = ServiceConfig(timeout_s=120, hand_eye={"c": str(he)}, locate={"floor_z": scene.floor_z})
    assert cfg.locate_config().floor_z == scene.floor_z
    client = TestClient(create_app(cfg))
    body = _pcd(grid, len(grid), 1)
    r = client.post("/v1/locate", params={"template": "cement_25kg", "hand_eye": "c"}, content=body)
    assert r.status_code == 200, r.text
    bias = r.json()["settings"]["depth_bias"]
    assert bias["corrected"] and abs(bias["offset_mm"]) < 0.5  # this sensor has no offset
    assert len(r.json()["bags"]) == 1
    r = client.post("/v1/locate", params={"template": "cement_25kg"}, content=body)
    assert 400 <= r.status_code < 500 and "hand-eye" in r.json()["error"]["message"]


@pytest.mark.parametrize(
    "section, problem",
    [({"min_confidance": 0.7}, "min_confidance"), ({"method": "fgr"}, "set locate_method")],
)
def test_a_bad_locate_section_stops_the_start(section, problem):
    from bagreg.errors import BagregError

    with pytest.raises(BagregError, match=problem):
        ServiceConfig(locate=section)
