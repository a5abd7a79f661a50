"""The ray-cast boxes of the pallet world (``bagreg.data.world``): rounded top edges."""

import numpy as np
import pytest

from bagreg.data.world import Canvas, Solid, draw_solid
from bagreg.geometry import inverse, make_transform
from bagreg.geometry.so3 import euler_to_matrix
from bagreg.io import depth_to_points
from bagreg.io.depth import CameraIntrinsics

K = CameraIntrinsics(640, 480, 600.0, 600.0, 320.0, 240.0)
#: a camera 2 m above the world's origin, looking down
T_CW = inverse(make_transform(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 2.0])))
HALF = np.array([0.2, 0.15, 0.1])
DROP, WIDTH = 0.02, 0.015


def _box_points(x: float, pitch: float) -> tuple[np.ndarray, Solid]:
    """The seen points of one box with rounded top edges, in its own frame."""
    T = make_transform(euler_to_matrix(np.array([0.0, pitch, 0.0]), "ZYX"), np.array([x, 0.0, 0.3]))
    s = Solid(T, HALF, 1, edge_drop=DROP, edge_width=WIDTH)
    canvas = Canvas.empty(K.height, K.width)
    draw_solid(canvas, K, T_CW, s)
    pts = depth_to_points(canvas.depth, K).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    T_cb = T_CW @ T
    return (pts - T_cb[:3, 3]) @ T_cb[:3, :3], s


@pytest.mark.parametrize("x, pitch", [(0.0, 0.0), (0.5, 0.0), (0.5, 3.0)])
def test_rounded_edges_are_seen_where_they_are(x, pitch):
    """Every point seen on the top lies on the fallen surface z = half_z - fall(x, y), also
    far off the optical axis and tilted (the fall found where each ray meets it, not added
    along the ray under the flat top's hit, which slid the edges outward by up to a cm)."""
    p, _ = _box_points(x, pitch)
    top = p[p[:, 2] > HALF[2] - DROP - 1e-6]
    edge = np.minimum(HALF[0] - np.abs(top[:, 0]), HALF[1] - np.abs(top[:, 1]))
    fall = DROP * np.clip(1.0 - edge / WIDTH, 0.0, 1.0)
    assert len(top) > 1000
    assert np.abs(top[:, 2] - (HALF[2] - fall)).max() < 1e-6
    assert (edge >= -1e-9).all()  # nothing of the top outside its footprint


def test_no_lip_of_wall_above_the_fallen_edge():
    """The walls stop where the rounded edge begins: seen off-axis, the wall facing the
    camera showed a 5 mm lip above the fallen edge that made the top look 6 mm longer on
    that side. The top's extent within 15 mm of its plane is now symmetric to ~1 mm (what is
    left is the fall's far side hidden from the oblique rays)."""
    p, _ = _box_points(0.5, 0.0)
    top = p[p[:, 2] > HALF[2] - 0.015]
    assert abs(top[:, 0].min() + top[:, 0].max()) / 2 < 0.0015
    assert top[:, 0].min() > -HALF[0] + 0.002  # the lip reached the very edge
