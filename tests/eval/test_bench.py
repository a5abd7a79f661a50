import csv
import json

import pytest

from bagreg.errors import BagregError
from bagreg.eval.bench import parse_method, run_benchmark


def test_benchmark_files_and_resume(tmp_path, modelnet_test):
    s1 = run_benchmark("clean", ["icp", "icp+icp"], tmp_path, limit=4, progress=False)
    assert set(s1) == {"icp", "icp+icp"} and s1["icp"].n == 4
    rows = list(csv.DictReader(open(tmp_path / "pairs_icp.csv")))
    assert [int(r["index"]) for r in rows] == [0, 1, 2, 3]
    prov = json.loads((tmp_path / "provenance.json").read_text())
    assert prov["protocol"]["name"] == "clean" and prov["pairs"] == 4 and prov["seed"] == 1234
    assert prov["methods"]["icp+icp"]["refine_icp"] is not None and "git" in prov["env"]
    assert "| icp |" in (tmp_path / "summary.md").read_text()
    # a rerun with more pairs computes only the new ones and keeps the old rows
    s2 = run_benchmark("clean", ["icp"], tmp_path, limit=6, progress=False)
    rows2 = list(csv.DictReader(open(tmp_path / "pairs_icp.csv")))
    assert len(rows2) == 6 and rows2[:4] == rows
    assert s2["icp"].n == 6


def test_method_specs():
    assert parse_method("dcdnet+icp") == ("dcdnet", True)
    assert parse_method("fgr") == ("fgr", False)
    assert parse_method("dcdnet@att_none+icp") == ("dcdnet@att_none", True)
    for bad in ("icp+foo", "foo@a", "dcdnet@", "dcdnet@a b"):
        with pytest.raises(BagregError, match="unknown method"):
            parse_method(bad)


def test_labelled_instances_of_one_method_run_with_their_own_options(tmp_path, modelnet_test):
    opts = {"icp@one": {"max_iterations": 1, "stages": [0.5]}}
    s = run_benchmark("clean", ["icp", "icp@one"], tmp_path, limit=6, options=opts, progress=False)
    assert list(s) == ["icp", "icp@one"]
    assert (tmp_path / "pairs_icp-one.csv").exists()
    prov = json.loads((tmp_path / "provenance.json").read_text())
    assert prov["methods"]["icp@one"]["options"]["max_iterations"] == 1
    assert prov["methods"]["icp"]["options"]["max_iterations"] == 60
    assert s["icp@one"].err_r > s["icp"].err_r  # one ICP step is not sixty


def test_per_method_limits_and_one_run_for_a_method_and_its_refinement(tmp_path, modelnet_test):
    s = run_benchmark(
        "clean", ["icp+icp", "icp"], tmp_path, limit=4, limits={"icp": 2}, progress=False
    )
    assert list(s) == ["icp+icp", "icp"]  # the order asked for
    assert s["icp"].n == 2 and s["icp+icp"].n == 4
    base = {r["index"]: r for r in csv.DictReader(open(tmp_path / "pairs_icp.csv"))}
    refined = {r["index"]: r for r in csv.DictReader(open(tmp_path / "pairs_icp_icp.csv"))}
    for i, r in base.items():  # the refined row includes the time of the run it refines
        assert float(refined[i]["time_ms"]) >= float(r["time_ms"])
    prov = json.loads((tmp_path / "provenance.json").read_text())
    assert prov["methods"]["icp"]["pairs"] == 2 and prov["methods"]["icp+icp"]["pairs"] == 4
