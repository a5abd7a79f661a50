import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bagreg.errors import BagregError
from bagreg.geometry import make_transform
from bagreg.io.poses import POSE_FORMATS, from_pose_format, read_hand_eye, to_pose_format


@pytest.fixture
def poses():
    R = Rotation.random(200, random_state=4).as_matrix()
    t = np.random.default_rng(4).uniform(-2, 2, (200, 3))
    return make_transform(R, t)


@pytest.mark.parametrize("fmt", POSE_FORMATS)
def test_round_trip(poses, fmt):
    for T in poses:
        back = from_pose_format(json.loads(json.dumps(to_pose_format(T, fmt))), fmt)
        np.testing.assert_allclose(back, T, atol=1e-9)


def test_formats_against_scipy_and_units():
    R = Rotation.from_euler("ZYX", [30.0, -20.0, 10.0], degrees=True)
    T = make_transform(R.as_matrix(), np.array([0.1, -0.2, 1.5]))
    kuka = to_pose_format(T, "kuka")
    assert [kuka["A"], kuka["B"], kuka["C"]] == pytest.approx([30.0, -20.0, 10.0])
    assert kuka["Z"] == pytest.approx(1500.0)  # millimetres
    ros = to_pose_format(T, "ros")["orientation"]
    qx, qy, qz, qw = R.as_quat()  # scipy is (x, y, z, w), like ROS
    sign = np.sign(qw)
    assert [ros["x"], ros["y"], ros["z"], ros["w"]] == pytest.approx(
        [sign * qx, sign * qy, sign * qz, sign * qw]
    )
    abb = to_pose_format(T, "abb")
    assert abb["trans_mm"] == pytest.approx([100.0, -200.0, 1500.0])
    assert abb["rot_q1234"][0] == pytest.approx(abs(qw))  # q1 is the scalar part
    ur = to_pose_format(T, "ur")["pose"]
    assert ur[3:] == pytest.approx(R.as_rotvec().tolist())
    with pytest.raises(BagregError, match="unknown pose format"):
        to_pose_format(T, "fanuc")


def test_hand_eye_files(tmp_path):
    T = make_transform(
        Rotation.from_euler("x", 180, degrees=True).as_matrix(), np.array([0.5, 0.0, 2.0])
    )
    (tmp_path / "bare.json").write_text(json.dumps(T.tolist()))
    (tmp_path / "keyed.yaml").write_text(
        "T_base_camera:\n" + "".join(f"  - [{', '.join(map(str, row))}]\n" for row in T)
    )
    (tmp_path / "flat.yaml").write_text(f"transform: {T.reshape(-1).tolist()}\n")
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    (tmp_path / "easy.yaml").write_text(
        "eye_on_hand: false\ntransformation:\n"
        f"  x: 0.5\n  y: 0.0\n  z: 2.0\n  qx: {q[0]}\n  qy: {q[1]}\n  qz: {q[2]}\n  qw: {q[3]}\n"
    )
    for f in ("bare.json", "keyed.yaml", "flat.yaml", "easy.yaml"):
        np.testing.assert_allclose(read_hand_eye(tmp_path / f), T, atol=1e-9)


@pytest.mark.parametrize(
    "content,match",
    [
        ("[[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]", "not a rigid"),
        ("[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]]", "not a rigid"),
        ("[[1, 0, 0, 500], [0, 1, 0, 0], [0, 0, 1, 2000], [0, 0, 0, 1]]", "millimetres"),
        ('{"a": 1}', "no 4x4"),
        ("{not json", "not valid"),
    ],
)
def test_bad_hand_eye_files(tmp_path, content, match):
    (tmp_path / "he.json").write_text(content)
    with pytest.raises(BagregError, match=match):
        read_hand_eye(tmp_path / "he.json")
