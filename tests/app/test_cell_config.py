"""``locate --config FILE``: a cell's typed locate and preprocess settings."""

import json
import subprocess
import sys

import numpy as np
import pytest

from bagreg.app.config import BAG_CELL, load_cell_config
from bagreg.errors import ConfigError


def test_sections_on_top_of_the_bag_cell(tmp_path):
    f = tmp_path / "cell.yaml"
    f.write_text(
        "locate:\n  min_confidence: 0.7\n  roi: [0.2, 1.4, -0.6, 0.6]\n"
        "preprocess:\n  outliers: {k: 20}\n"
    )
    cfg, pre = load_cell_config(str(f), {"tool_yaw_deg": 90.0})
    assert cfg.min_confidence == 0.7 and cfg.roi == (0.2, 1.4, -0.6, 0.6)
    assert cfg.tool_yaw_deg == 90.0  # a flag given on the command line
    assert pre.outliers.k == 20  # the file's key ...
    assert pre.voxel == BAG_CELL.voxel and pre.cluster == BAG_CELL.cluster  # ... the rest kept
    default, pre0 = load_cell_config(None)
    assert pre0 == BAG_CELL and default.min_confidence == 0.6


@pytest.mark.parametrize(
    "text, message",
    [
        ("locate:\n  min_confidance: 0.7\n", "unknown key"),
        ("locate:\n  min_confidence: high\n", "min_confidence"),
        ("preprocess:\n  outliers: {k: many}\n", "outliers.k"),
        ("cameras: {}\n", "unknown section"),
        ("- 1\n- 2\n", "mapping"),
    ],
)
def test_bad_cell_configs_name_the_key(tmp_path, text, message):
    f = tmp_path / "cell.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_cell_config(str(f))


def test_cli_locate_config_is_echoed_and_a_bad_one_exits_2(tmp_path):
    from bagreg.io import write_ply

    rng = np.random.default_rng(0)
    g = np.mgrid[-0.5:0.5:0.01, -0.4:0.4:0.01].reshape(2, -1).T
    write_ply(tmp_path / "floor.ply", np.c_[g, 1.5 + rng.normal(0, 0.001, len(g))])
    good = tmp_path / "cell.yaml"
    good.write_text("locate:\n  min_coverage: 0.4\n")
    py = [sys.executable, "-m", "bagreg.cli", "locate", str(tmp_path / "floor.ply")]
    r = subprocess.run(
        [*py, "--template", "cement_25kg", "--config", str(good), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["bags"] == [] and out["settings"]["config"] == "cell.yaml"
    bad = tmp_path / "bad.yaml"
    bad.write_text("locate:\n  min_coverage: lots\n")
    r = subprocess.run(
        [*py, "--template", "cement_25kg", "--config", str(bad)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2 and "min_coverage" in r.stderr and "Traceback" not in r.stderr
