"""The whole pipeline on synthetic scenes with known answers and on the real table scans."""

import numpy as np
import pytest

from bagreg.data import find_dataset
from bagreg.errors import BagregError, DataNotFoundError
from bagreg.io import read_point_cloud
from bagreg.preprocess import (
    CLUTTER,
    OUTLIER,
    PLANE,
    CropConfig,
    PreprocessConfig,
    SamplingConfig,
    preprocess,
)


def _scene(rng, boxes=((0.0, 0.0, 0.10), (0.4, 0.1, 0.25))):
    """A table 1.5 m below a downward camera (z forward) with boxes of given heights on it."""
    g = np.mgrid[-0.8:0.8:0.005, -0.6:0.6:0.005].reshape(2, -1).T
    table = np.c_[g, np.full(len(g), 1.5)]
    objs = []
    for x, y, h in boxes:
        top = np.mgrid[-0.1:0.1:0.005, -0.08:0.08:0.005].reshape(2, -1).T + np.array([x, y])
        objs.append(np.c_[top, np.full(len(top), 1.5 - h)])
    noise = rng.uniform([-0.8, -0.6, 0.5], [0.8, 0.6, 1.5], (30, 3))
    pts = np.concatenate([table, *objs, noise])
    return pts + rng.normal(0, 0.001, pts.shape), [len(o) for o in objs]


def test_synthetic_scene_instances_in_height_order(rng):
    pts, sizes = _scene(rng)
    cfg = PreprocessConfig(sampling=SamplingConfig(num_points=256))
    s = preprocess(pts, cfg)
    assert abs(s.plane.normal @ [0, 0, -1] - 1) < 1e-3
    assert np.isclose(s.plane.offset, 1.5, atol=2e-3)
    assert len(s.instances) == 2
    top, low = s.instances
    assert top.height == pytest.approx(0.25, abs=0.01)
    assert low.height == pytest.approx(0.10, abs=0.01)
    # the 4 mm voxel grid merges a few of the 5 mm-spaced points and the statistical
    # filter trims some corners of each box top
    assert len(top.points) == pytest.approx(sizes[1], rel=0.1)
    assert top.sampled.shape == (256, 3)
    assert (s.labels == PLANE).sum() > 70000
    assert ((s.labels == OUTLIER) | (s.labels == CLUTTER)).sum() >= 25  # the flying points
    assert set(s.timings_ms) >= {"plane", "outliers", "cluster", "sample", "total"}


def test_a_given_plane_replaces_the_dominant_one(rng):
    """With ``given_plane`` the pipeline removes that plane (and what lies below it), not
    RANSAC's largest: a box's top 0.25 m above the table, given as the plane, leaves the
    table and the lower box below it and no instance."""
    pts, sizes = _scene(rng)
    s = preprocess(pts, PreprocessConfig(), given_plane=(np.array([0.0, 0.0, -1.0]), 1.25))
    assert s.plane.offset == 1.25 and np.allclose(s.plane.normal, [0, 0, -1])
    assert (s.labels == PLANE).sum() == pytest.approx(sizes[1], rel=0.1)  # the top box's top
    assert not s.instances
    # the table itself given: the same two boxes as RANSAC finds
    t = preprocess(pts, PreprocessConfig(), given_plane=(np.array([0.0, 0.0, -1.0]), 1.5))
    assert [round(i.height, 2) for i in t.instances] == [0.25, 0.10]


def test_each_input_point_knows_the_point_it_became(rng):
    """``source``: through the non-finite points dropped, the crop box and the voxel grid,
    each input point maps to the processed point of its voxel (-1 where dropped)."""
    from bagreg.preprocess import VoxelConfig

    pts, _ = _scene(rng)
    pts[::97] = np.nan
    cfg = PreprocessConfig(
        voxel=VoxelConfig(size=0.01, min_points=1000, backend="numpy"),
        crop=CropConfig((-0.7, -0.7, 0.0), (0.7, 0.7, 2.0)),
    )
    s = preprocess(pts, cfg)
    assert s.source.shape == (len(pts),)
    dropped = ~np.isfinite(pts).all(axis=1) | (np.abs(pts[:, 0]) > 0.7)
    np.testing.assert_array_equal(s.source < 0, dropped)
    kept = ~dropped
    # a voxel's point is the mean of its input points: within the cell's diagonal of each
    assert np.linalg.norm(s.points[s.source[kept]] - pts[kept], axis=1).max() < 0.01 * np.sqrt(3)
    assert np.bincount(s.source[kept]).min() >= 1  # every processed point came from some
    assert preprocess(pts, PreprocessConfig(voxel=VoxelConfig(backend="open3d"))).source is None


def test_bad_scenes(rng):
    pts, _ = _scene(rng)
    with pytest.raises(BagregError, match="millimetres"):
        preprocess(pts * 1000.0)
    with pytest.raises(BagregError, match="no points"):
        preprocess(np.full((5, 3), np.nan))
    with pytest.raises(BagregError, match="crop box"):
        preprocess(pts, PreprocessConfig(crop=CropConfig((5, 5, 5), (6, 6, 6))))
    flat = pts[np.abs(pts[:, 2] - 1.5) < 0.01]
    s = preprocess(flat)
    assert s.instances == [] and any("no object" in w for w in s.warnings)
    few = preprocess(pts, PreprocessConfig(sampling=SamplingConfig(num_points=5000)))
    assert all(i.sampled.shape == (5000, 3) for i in few.instances)
    assert any("fewer than" in w for w in few.warnings)


def _real(name):
    try:
        root = find_dataset(("real_scenes",))
    except DataNotFoundError as e:
        pytest.skip(f"real scenes not available: {e}")
    return read_point_cloud(root / f"{name}.pcd").points


def test_real_kinect_table_with_objects():
    # Objects stand on a table 0.7-0.8 m from the Kinect; the crop keeps the table region.
    pts = _real("milk_cartoon_all_small_clorox")
    s = preprocess(pts, PreprocessConfig(crop=CropConfig((-1.0, -1.0, 0.0), (1.0, 1.0, 1.2))))
    n = s.plane.normal
    # Table plane: seen obliquely (about 35 degrees from the optical axis), normal toward camera.
    assert abs(n @ [0.0, -0.821, -0.571]) > 0.995
    assert s.plane.inlier_fraction > 0.75
    sizes = sorted(len(i.points) for i in s.instances)
    # four objects: milk carton, two boxes and the small clorox bottle (5 mm tolerance voxels)
    assert len(s.instances) == 4, sizes
    assert sizes[0] > 150 and sizes[-1] < 5000
    heights = [i.height for i in s.instances]
    assert heights == sorted(heights, reverse=True) and 0.2 < heights[0] < 0.3


def test_real_stereo_mug_on_table():
    pts = _real("table_scene_mug_stereo_textured")
    s = preprocess(pts, PreprocessConfig(crop=CropConfig((-1.0, -1.0, 0.0), (1.0, 1.0, 1.5))))
    assert abs(s.plane.normal @ [0.015, -0.838, -0.546]) > 0.995
    assert s.plane.inlier_fraction > 0.85
    assert len(s.instances) == 1
    mug = s.instances[0]
    assert 0.08 < mug.height < 0.14  # a mug is about 10 cm tall
    assert 800 < len(mug.points) < 3000


def test_real_plane_scan():
    pts = _real("sac_plane_test")
    s = preprocess(pts, PreprocessConfig(sampling=SamplingConfig(num_points=0)))
    assert 0.6 < s.plane.inlier_fraction < 0.8
