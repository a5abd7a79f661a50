"""benchmarks/RESULTS.md and the README's headline table match the committed result files."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import make_results  # noqa: E402


def test_results_md_is_generated_from_the_result_files():
    assert (ROOT / "benchmarks" / "RESULTS.md").read_text() == make_results.render_results(), (
        "benchmarks/RESULTS.md is out of date: run .venv/bin/python benchmarks/make_results.py"
    )


def test_readme_headline_matches_the_results():
    readme = (ROOT / "README.md").read_text()
    assert make_results.HEAD_START in readme and make_results.HEAD_END in readme
    assert readme == make_results.readme_with_headline(readme), (
        "the README's headline table is out of date: run benchmarks/make_results.py"
    )


def test_every_experiment_names_existing_weights_and_paper_tables():
    import yaml

    paper = yaml.safe_load((ROOT / "benchmarks" / "paper_values.yaml").read_text())
    for key, exp in make_results.experiments():
        assert exp["kind"] in ("bench", "iterations"), key
        if exp.get("paper_table"):
            assert exp["paper_table"] in paper, key
        for path in (exp.get("weights") or {}).values():
            result = ROOT / exp["out"] / "provenance.json"
            if result.exists() or (ROOT / exp["out"] / "iterations.json").exists():
                assert (ROOT / path).is_file(), f"{key}: {path} is not committed"
