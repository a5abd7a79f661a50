import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from bagreg.geometry import knn, square_distance


def test_knn_matches_kdtree():
    rng = np.random.default_rng(0)
    q, r = rng.normal(size=(3, 200, 3)), rng.normal(size=(3, 300, 3))
    res = knn(q, r, 5, chunk=64)  # several chunks
    for b in range(3):
        d, i = cKDTree(r[b]).query(q[b], k=5)
        np.testing.assert_array_equal(res.idx[b], i)
        np.testing.assert_allclose(res.dist2[b], d**2, atol=1e-9)


def test_knn_feature_space_and_unbatched():
    rng = np.random.default_rng(1)
    f = torch.from_numpy(rng.normal(size=(100, 16)))
    res = knn(f, f, 4)
    assert res.idx.shape == (100, 4)
    assert (res.idx[:, 0] == torch.arange(100)).all()  # each point is its own nearest
    brute = torch.cdist(f, f).topk(4, largest=False).indices
    assert (res.idx == brute).all()


def test_square_distance_nonnegative():
    x = torch.randn(1, 50, 3) * 1e3
    assert (square_distance(x, x) >= 0).all()


def test_knn_bad_k():
    with pytest.raises(ValueError, match="k=11"):
        knn(np.zeros((5, 3)), np.zeros((10, 3)), 11)
