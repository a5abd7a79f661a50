"""Each preprocessing stage against a brute-force reference on random data."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from bagreg.errors import BagregError
from bagreg.preprocess import (
    euclidean_cluster_labels,
    farthest_point_sampling,
    farthest_point_sampling_reference,
    radius_outlier_mask,
    segment_plane,
    statistical_outlier_mask,
    voxel_downsample,
)


def test_voxel_downsample_matches_dictionary_reference(rng):
    pts = rng.uniform(0, 0.1, (3000, 3))
    out = voxel_downsample(pts, 0.02)
    keys = np.floor((pts - pts.min(0)) / 0.02).astype(int)
    groups: dict[tuple, list] = {}
    for k, p in zip(map(tuple, keys), pts, strict=True):
        groups.setdefault(k, []).append(p)
    ref = np.array([np.mean(groups[k], axis=0) for k in sorted(groups)])  # voxel order
    np.testing.assert_allclose(out, ref, atol=1e-12)
    with pytest.raises(BagregError):
        voxel_downsample(pts, 0.02, backend="gpu")
    again, into = voxel_downsample(pts, 0.02, return_inverse=True)
    np.testing.assert_array_equal(again, out)
    ref_index = {k: i for i, k in enumerate(sorted(groups))}
    np.testing.assert_array_equal(into, [ref_index[k] for k in map(tuple, keys)])
    with pytest.raises(BagregError, match="numpy"):
        voxel_downsample(pts, 0.02, backend="open3d", return_inverse=True)


def test_voxel_backends_agree_where_the_grid_origin_does_not_matter(rng):
    # Open3D puts its grid origin half a voxel below the minimum; tight clusters a quarter
    # voxel inside the cells fall in one voxel under either origin, so both give their means.
    centres = np.stack(np.meshgrid(*[np.arange(5) * 0.1 + 0.025] * 3), -1).reshape(-1, 3)
    pts = np.concatenate(
        [
            np.zeros((1, 3)),
            np.repeat(centres, 8, axis=0) + rng.uniform(-0.002, 0.002, (len(centres) * 8, 3)),
        ]
    )
    a = voxel_downsample(pts, 0.1)
    b = voxel_downsample(pts, 0.1, backend="open3d")
    assert len(a) == len(b) == 125  # the corner point shares the first cluster's voxel
    np.testing.assert_allclose(a[np.lexsort(a.T)], b[np.lexsort(b.T)], atol=1e-12)
    with pytest.raises(BagregError):
        voxel_downsample(pts, 0.0)


def test_fps_reference_is_farthest_first(rng):
    pts = rng.normal(size=(400, 3))
    idx = farthest_point_sampling_reference(pts, 30, start=5)
    assert idx[0] == 5 and len(set(idx)) == 30
    for m in range(1, 30):  # each pick maximises the distance to those before it
        d = cdist(pts, pts[idx[:m]]).min(axis=1)
        assert np.isclose(d[idx[m]], d.max())


def test_fps_open3d_matches_reference_and_is_seeded(rng):
    pts = rng.normal(size=(2000, 3))
    fast = farthest_point_sampling(pts, 256, seed=3)
    slow = farthest_point_sampling(pts, 256, seed=3, backend="numpy")
    # Open3D returns the chosen points in index order, not in the order they were picked
    np.testing.assert_array_equal(np.sort(fast), np.sort(slow))
    assert not np.array_equal(fast, farthest_point_sampling(pts, 256, seed=4))
    with pytest.raises(BagregError, match="2000"):
        farthest_point_sampling(pts, 2001)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_fps_of_every_point_picks_as_the_reference_does(rng, dtype):
    # every point, in the reference's order to the bit (the learned methods' input order:
    # their poses must not move), ties included
    pts = (rng.normal(size=(400, 3)) * 37.0).astype(dtype)
    pts[7] = pts[3]
    for seed in (0, 5):
        np.testing.assert_array_equal(
            farthest_point_sampling(pts, 400, seed=seed),
            farthest_point_sampling(pts, 400, seed=seed, backend="numpy"),
        )


def test_fps_covers_the_cloud_better_than_random(rng):
    pts = rng.normal(size=(3000, 3))
    idx = farthest_point_sampling(pts, 100, seed=0)
    rand = rng.choice(3000, 100, replace=False)
    cover_fps = cdist(pts, pts[idx]).min(axis=1).max()
    cover_rand = cdist(pts, pts[rand]).min(axis=1).max()
    assert cover_fps < cover_rand


def test_statistical_filter_is_equation_1(rng):
    pts = np.concatenate([rng.normal(size=(500, 3)) * 0.05, rng.uniform(-3, 3, (10, 3))])
    keep = statistical_outlier_mask(pts, k=8, std_ratio=3.0, variant="paper")
    D = cdist(pts, pts)
    np.fill_diagonal(D, np.inf)
    d = np.sort(D, axis=1)[:, :8]  # (N, k) brute force
    mu, sigma = d.mean(), np.sqrt(((d - d.mean()) ** 2).mean())  # eq. 1 over all m*k
    ref = np.abs(d.mean(axis=1) - mu) <= 3 * sigma
    np.testing.assert_array_equal(keep, ref)
    assert not keep[500:].any() and keep[:500].mean() > 0.98
    pcl = statistical_outlier_mask(pts, k=8, std_ratio=3.0, variant="pcl")
    dbar = d.mean(axis=1)
    np.testing.assert_array_equal(pcl, np.abs(dbar - dbar.mean()) <= 3 * dbar.std())


def test_radius_filter_matches_brute_force(rng):
    pts = rng.uniform(0, 1, (600, 3))
    keep = radius_outlier_mask(pts, 0.1, 3)
    D = cdist(pts, pts)
    np.testing.assert_array_equal(keep, ((D <= 0.1).sum(axis=1) - 1) >= 3)


def test_ransac_plane_finds_the_plane_among_clutter(rng):
    n = np.array([0.1, -0.8, -0.5])
    n /= np.linalg.norm(n)
    basis = np.linalg.svd(n[None])[2][1:]  # two in-plane directions
    plane = rng.uniform(-1, 1, (6000, 2)) @ basis + 1.2 * -n  # plane at distance 1.2 from 0
    plane += rng.normal(0, 0.002, plane.shape) * n
    clutter = rng.uniform(-1, 1, (3000, 3))
    pts = np.concatenate([plane, clutter])
    for backend in ("numpy", "open3d"):
        fit = segment_plane(pts, 0.01, 300, backend=backend)
        assert abs(abs(fit.normal @ n) - 1) < 1e-4
        assert fit.offset > 0 and fit.normal @ n > 0  # oriented toward the sensor at 0
        assert fit.inliers[:6000].mean() > 0.99
        assert fit.inliers[6000:].mean() < 0.05


def test_plane_degenerate_input():
    with pytest.raises(BagregError, match="collinear"):
        segment_plane(np.c_[np.arange(10.0), np.zeros(10), np.zeros(10)], 0.01, 50)
    with pytest.raises(BagregError, match="at least 3"):
        segment_plane(np.zeros((2, 3)), 0.01, 50)


def test_euclidean_clusters_are_connected_components(rng):
    a = rng.normal(size=(200, 3)) * 0.01
    b = rng.normal(size=(100, 3)) * 0.01 + 1.0
    c = np.array([[5.0, 5.0, 5.0]])
    labels = euclidean_cluster_labels(np.concatenate([a, b, c]), 0.05)
    assert (labels[:200] == 0).all() and (labels[200:300] == 1).all() and labels[300] == 2
