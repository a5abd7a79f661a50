import json

import h5py
import numpy as np
import pytest

from bagreg.data import load_modelnet40, make_split, split_shapes
from bagreg.data.modelnet import _load
from bagreg.errors import DataNotFoundError


def test_modelnet_files(modelnet_train, modelnet_test):
    assert modelnet_train.points.shape == (9843, 1024, 3)
    assert modelnet_test.points.shape == (2468, 1024, 3)
    assert len(modelnet_train.shape_names) == 40 and modelnet_train.shape_names[0] == "airplane"
    r = np.linalg.norm(modelnet_test.points, axis=-1).max(axis=1)
    np.testing.assert_allclose(r, 1.0, atol=1e-3)  # unit radius, as the README says


def test_splits_are_disjoint_and_sized(modelnet_train, modelnet_test):
    paper = make_split("paper", modelnet_train.labels, modelnet_test.labels)
    assert [len(paper.train[1]), len(paper.val[1]), len(paper.test[1])] == [7500, 1000, 1000]
    assert not set(paper.train[1]) & set(paper.val[1])
    unseen = make_split("unseen", modelnet_train.labels, modelnet_test.labels)
    assert modelnet_train.labels[unseen.train[1]].max() <= 19
    assert modelnet_test.labels[unseen.test[1]].min() >= 20
    official = make_split("official", modelnet_train.labels, modelnet_test.labels)
    assert len(official.train[1]) + len(official.val[1]) == 9843
    assert len(official.test[1]) == 2468
    again = make_split("paper", modelnet_train.labels, modelnet_test.labels)
    np.testing.assert_array_equal(paper.test[1], again.test[1])
    pts, labels = split_shapes("paper", "val")
    assert pts.shape == (1000, 1024, 3) and labels.shape == (1000,)


def test_official_hdf5_2048_layout(tmp_path):
    d = tmp_path / "modelnet40_ply_hdf5_2048"
    d.mkdir()
    (d / "shape_names.txt").write_text("\n".join(f"c{i}" for i in range(40)) + "\n")
    rng = np.random.default_rng(0)
    for part, chunks in (("train", 2), ("test", 1)):
        for c in range(chunks):
            with h5py.File(d / f"ply_data_{part}{c}.h5", "w") as h:
                h["data"] = rng.normal(size=(3, 2048, 3)).astype(np.float32)
                h["label"] = np.arange(3, dtype=np.uint8)[:, None]
            (d / f"ply_data_{part}_{c}_id2file.json").write_text(
                json.dumps([f"c{i}/c{i}_{c:04d}.ply" for i in range(3)])
            )
    f = load_modelnet40("train", data_root=tmp_path)
    assert f.points.shape == (6, 1024, 3) and f.labels.tolist() == [0, 1, 2, 0, 1, 2]
    assert f.names[3] == "c0_0001"
    _load.cache_clear()


def test_missing_data_root_says_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.setenv("BAGREG_DATA", str(tmp_path / "nowhere"))
    with pytest.raises(DataNotFoundError, match=r"nowhere.*BAGREG_DATA"):
        load_modelnet40("test")
