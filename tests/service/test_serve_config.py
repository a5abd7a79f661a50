"""``bagreg serve --config``: the YAML's settings hold unless a flag is given."""

import pytest
from typer.testing import CliRunner

from bagreg.cli import app
from bagreg.errors import BagregError


@pytest.fixture
def served(monkeypatch):
    """Runs ``bagreg serve ...`` with the server replaced by a recorder of its config."""
    import bagreg.service.app as service

    got = []
    monkeypatch.setattr(service, "serve", lambda cfg, on_result=None: got.append(cfg))

    def run(*args):
        r = CliRunner().invoke(app, ["serve", *args])
        assert r.exit_code == 0, r.output
        return got.pop()

    return run


def test_config_host_and_port_are_kept_unless_flags_are_given(tmp_path, served):
    f = tmp_path / "service.yaml"
    f.write_text("host: 0.0.0.0\nport: 8123\ntoken: from-yaml\nworkers: 1\n")
    cfg = served("--config", str(f))
    assert (cfg.host, cfg.port, cfg.token, cfg.workers) == ("0.0.0.0", 8123, "from-yaml", 1)
    cfg = served("--config", str(f), "--port", "9000", "--token", "flag")
    assert (cfg.host, cfg.port, cfg.token) == ("0.0.0.0", 9000, "flag")
    cfg = served("--host", "127.0.0.1")
    assert (cfg.host, cfg.port, cfg.token) == ("127.0.0.1", 8000, None)


def test_a_token_flag_satisfies_a_public_host_from_the_yaml(tmp_path, served):
    f = tmp_path / "service.yaml"
    f.write_text("host: 0.0.0.0\n")
    assert served("--config", str(f), "--token", "s3cret").host == "0.0.0.0"


def test_a_locate_section_in_the_yaml_reaches_every_request(tmp_path, served):
    f = tmp_path / "service.yaml"
    f.write_text("locate_method: fgr\nlocate:\n  floor_z: -0.12\n  roi: [0.0, 1.2, -0.4, 0.4]\n")
    got = served("--config", str(f)).locate_config()
    assert (got.floor_z, got.roi, got.method) == (-0.12, (0.0, 1.2, -0.4, 0.4), "fgr")
    f.write_text("locate:\n  floor_z: low\n")
    r = CliRunner().invoke(app, ["serve", "--config", str(f)])  # main() exits 2 on it
    assert isinstance(r.exception, BagregError) and "locate.floor_z" in str(r.exception)
