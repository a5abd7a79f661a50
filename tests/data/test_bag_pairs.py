"""Bag registration pairs: the answer is right, pairs are reproducible, training runs on them."""

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from bagreg.config import from_dict
from bagreg.data.bag_pairs import (
    BAG_TEMPLATES,
    BagPairDataset,
    bag_pair,
    bag_protocol,
    observed_bag,
    validation_bag_pair,
)
from bagreg.data.bags import TEMPLATES
from bagreg.data.protocols import pair_rng
from bagreg.errors import ConfigError
from bagreg.geometry.so3 import rotation_angle
from bagreg.train.config import TrainConfig


def test_the_true_pose_lays_the_observed_sack_on_its_template():
    for i in range(8):
        p = bag_pair(pair_rng(7, i))
        R, t = p.T_template_source[:3, :3], p.T_template_source[:3, 3]
        placed = p.source @ R.T + t
        d_true = cKDTree(p.template).query(placed)[0]
        d_none = cKDTree(p.template).query(p.source)[0]
        d_inv = cKDTree(p.template).query((p.source - t) @ R)[0]  # the pose taken backwards
        # deformation (up to ~4 cm of a 0.47 m radius), noise and the template's sampling
        # (~2 cm apart) leave a few hundredths of the unit radius
        assert np.median(d_true) < 0.08, i
        assert min(np.median(d_none), np.median(d_inv)) > 1.5 * np.median(d_true), i
        # normalised as LearnedMethod normalises its input: the template in the unit ball
        radius = np.linalg.norm(p.template - p.template.mean(axis=0), axis=1)
        assert radius.max() == pytest.approx(1.0, abs=1e-5)
        assert len(p.source) == len(p.template) == 1024


def test_observed_sacks_are_partial_deformed_and_in_the_template_footprint():
    rng = np.random.default_rng(0)
    name = BAG_TEMPLATES[0]
    shape = TEMPLATES[name]
    spans = []
    for _ in range(20):
        obs = observed_bag(name, 500, rng)
        assert obs.shape == (500, 3)
        assert np.abs(obs[:, 0]).max() <= shape.length / 2 + 1e-9
        spans.append(np.ptp(obs[:, :2] @ np.array([1.0, 0.0])))
    assert min(spans) < 0.9 * shape.length  # some are cut by a neighbour or the border


def test_pairs_are_reproducible_and_new_every_epoch():
    proto = bag_protocol()
    a, b = validation_bag_pair(3, 11, proto), validation_bag_pair(3, 11, proto)
    np.testing.assert_array_equal(a.source, b.source)
    ds = BagPairDataset(10, proto, seed=5)
    x0 = ds[2].source.clone()
    np.testing.assert_array_equal(x0.numpy(), ds[2].source.numpy())
    ds.set_epoch(1)
    assert not np.allclose(x0.numpy(), ds[2].source.numpy())
    Rs = np.stack([validation_bag_pair(i, 11).T_template_source[:3, :3] for i in range(50)])
    angles = rotation_angle(torch.from_numpy(Rs)).numpy()
    assert 5 < np.median(angles) < 80 and max(angles) < 80  # the protocol's range, no flips
    assert {int(ds[i].label) for i in range(10)} <= set(range(len(BAG_TEMPLATES)))


def test_the_bags_split_goes_with_the_bags_protocol():
    with pytest.raises(ConfigError, match="bags"):
        from_dict(TrainConfig, {"data": {"split": "bags", "protocol": "clean"}})
    with pytest.raises(ConfigError, match="bags"):
        from_dict(TrainConfig, {"data": {"split": "paper", "protocol": "bags"}})


def test_training_on_bag_pairs_needs_no_modelnet(tmp_path, monkeypatch):
    from bagreg.train.loop import train

    monkeypatch.setenv("BAGREG_DATA", str(tmp_path / "nothing_here"))
    cfg = from_dict(
        TrainConfig,
        {
            "name": "bags",
            "out_root": str(tmp_path),
            "preset": "tiny",  # 64 points
            "data": {
                "split": "bags",
                "protocol": "bags",
                "bag_pairs": 16,
                "val_limit": 4,
                "protocol_overrides": {"num_points": 64},
            },
            "optim": {"batch_size": 4, "epochs": 1},
            "bf16": False,
            "threads": 1,
            "max_steps": 2,
        },
    )
    run = train(cfg, quiet=True)
    assert (run / "best.pt").is_file()
    assert len((run / "val_log.csv").read_text().splitlines()) == 2
