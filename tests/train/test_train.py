"""Training: checkpoint round trip, distributed equivalence, bad configs and weights."""

import csv
import json
import os
import socket
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from bagreg.config import from_dict
from bagreg.errors import BagregError, ConfigError
from bagreg.models.dcdnet import DCDNetAtt
from bagreg.models.weights import export_weights, load_weights, safe_load
from bagreg.train.config import TrainConfig


def tiny_config(tmp_path: Path, name: str, **kw) -> TrainConfig:
    """The ``tiny`` network on the synthetic shape set's ``official`` split (200 training
    shapes), fp32 and one thread, so that runs are exact and take about a second."""
    base = {
        "name": name,
        "out_root": str(tmp_path),
        "preset": "tiny",
        "data": {
            "split": "official",
            "protocol": "noise",
            "protocol_overrides": {"num_points": 64},
            "val_limit": 8,
        },
        "optim": {"batch_size": 4, "epochs": 1, "lr": 1e-3},
        "loss": {"feature_weight": 0.1},
        "bf16": False,
        "log_every": 1,
        "threads": 1,
    }
    base.update(kw)
    return from_dict(TrainConfig, base)


@pytest.fixture
def synthetic_data(shapes_root, monkeypatch) -> Path:
    """The synthetic shape set as the data root of this process and of those it starts."""
    monkeypatch.setenv("BAGREG_DATA", str(shapes_root))
    return shapes_root


def losses(run: Path) -> dict[int, str]:
    with open(run / "train_log.csv") as f:
        return {int(r["step"]): r["loss"] for r in csv.DictReader(f)}


def test_checkpoint_resume_gives_identical_next_steps(tmp_path, synthetic_data):
    from bagreg.train.loop import train

    straight = train(tiny_config(tmp_path, "straight", max_steps=4), quiet=True)
    first = train(tiny_config(tmp_path, "resumed", max_steps=2), quiet=True)
    ckpt = first / "checkpoint.pt"
    blob = safe_load(ckpt)
    assert blob["step"] == 2 and blob["config"]["name"] == "resumed" and "git" in blob["env"]
    # a run stopped by its step limit validates first, so it leaves weights and a val row
    assert (first / "best.pt").is_file()
    # best.pt records the iteration count that did best on validation, of those evaluated
    meta = safe_load(first / "best.pt")["meta"]
    rows = list(csv.DictReader(open(first / "val_iterations.csv")))
    errs = [float(rows[0][f"err_r_{i}"]) for i in range(1, blob["config"]["eval_iterations"] + 1)]
    assert meta["iterations"] == 1 + int(np.argmin(errs))
    assert (first / "val_log.csv").read_text().splitlines()[1].split(",")[:2] == ["0.04", "2"]
    train(tiny_config(tmp_path, "resumed", max_steps=4), resume=ckpt, quiet=True)
    a, b = losses(straight), losses(first)
    assert sorted(b) == [1, 2, 3, 4]
    assert a == b  # steps 3 and 4 after the resume match the uninterrupted run exactly


def test_resume_follows_the_configs_learning_rate_schedule(tmp_path, synthetic_data):
    from bagreg.train.loop import train

    # two epochs of 50 batches at a step of 8 epochs; resumed at epoch 2 with a step of 1
    run = train(
        tiny_config(
            tmp_path, "sched", optim={"batch_size": 4, "epochs": 2, "lr": 1e-3, "lr_step_epochs": 8}
        ),
        quiet=True,
    )
    blob = safe_load(run / "checkpoint.pt")
    assert blob["epoch"] == 2 and blob["optimizer"]["param_groups"][0]["lr"] == pytest.approx(1e-3)
    cfg = tiny_config(
        tmp_path,
        "sched",
        optim={"batch_size": 4, "epochs": 3, "lr": 1e-3, "lr_step_epochs": 1, "lr_gamma": 0.5},
        max_steps=101,
    )
    train(cfg, resume=run / "checkpoint.pt", quiet=True)
    blob = safe_load(run / "checkpoint.pt")
    # the rate a run started with the new schedule has in epoch 3: 1e-3 x 0.5^2
    assert blob["optimizer"]["param_groups"][0]["lr"] == pytest.approx(2.5e-4)
    assert blob["scheduler"]["step_size"] == 1


def test_refuses_to_overwrite_a_run(tmp_path, synthetic_data):
    from bagreg.train.loop import train

    train(tiny_config(tmp_path, "r", max_steps=1), quiet=True)
    with pytest.raises(BagregError, match="--resume"):
        train(tiny_config(tmp_path, "r", max_steps=1), quiet=True)


def test_fine_tuning_starts_from_the_given_weights(tmp_path, synthetic_data):
    from bagreg.train.loop import train

    first = train(tiny_config(tmp_path, "first", max_steps=2), quiet=True)
    init = str(first / "best.pt")
    # a learning rate of ~0 keeps the started-from weights: the fine-tuned run begins there
    tuned = train(
        tiny_config(
            tmp_path,
            "tuned",
            max_steps=1,
            init_weights=init,
            optim={"batch_size": 4, "epochs": 1, "lr": 1e-12},
        ),
        quiet=True,
    )
    a = safe_load(first / "checkpoint.pt")["model"]
    b = safe_load(tuned / "checkpoint.pt")["model"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], msg=k)
    scratch = train(
        tiny_config(
            tmp_path, "scratch", max_steps=1, optim={"batch_size": 4, "epochs": 1, "lr": 1e-12}
        ),
        quiet=True,
    )
    c = safe_load(scratch / "checkpoint.pt")["model"]
    assert any(not torch.allclose(a[k], c[k]) for k in a)  # without init_weights: random start
    other = tiny_config(tmp_path, "other", max_steps=1, init_weights=init)
    other = replace(other, model={"k": 4})
    with pytest.raises(BagregError, match="another architecture"):
        train(other, quiet=True)


def test_final_weights_are_the_last_checkpoint_validated(tmp_path, synthetic_data):
    from bagreg.train.checkpoint import export_final_weights
    from bagreg.train.loop import train

    run = train(tiny_config(tmp_path, "f", max_steps=3), quiet=True)
    meta = export_final_weights(run / "checkpoint.pt", tmp_path / "final.pt")
    assert meta["step"] == 3 and meta["final"]
    final = load_weights(tmp_path / "final.pt")
    last = safe_load(run / "checkpoint.pt")["model"]
    for k, v in final.state_dict().items():
        torch.testing.assert_close(v, last[k])
    log = run / "val_log.csv"
    log.write_text("\n".join([*log.read_text().splitlines()[:1], "1,2," + "0," * 10 + "1"]))
    with pytest.raises(BagregError, match="validate these weights first"):
        export_final_weights(run / "checkpoint.pt", tmp_path / "final2.pt")


def test_trains_on_the_paper_split_of_modelnet(tmp_path, modelnet_train):
    """The real data path: the paper split of ModelNet40 (7500 training shapes), one step."""
    from bagreg.train.loop import train

    data = {"split": "paper", "protocol": "noise", "protocol_overrides": {"num_points": 64}}
    cfg = tiny_config(tmp_path, "paper", max_steps=1, data={**data, "val_limit": 4})
    run = train(cfg, quiet=True)
    assert json.loads((run / "config.json").read_text())["data"]["split"] == "paper"
    # one step of 7500 / 4 = 1875 batches: the stop-time validation is after epoch 0.001
    assert (run / "val_log.csv").read_text().splitlines()[1].split(",")[:2] == ["0.001", "1"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


DDP_STEPS = 3


def _ddp_worker(rank: int, world: int, port: int, out_root: str) -> None:
    """One torchrun-like process: the environment torchrun sets, then ``train``; saves the
    weights of the model this rank trained (only rank 0 writes a checkpoint)."""
    os.environ.update(
        {
            "WORLD_SIZE": str(world),
            "RANK": str(rank),
            "LOCAL_RANK": str(rank),
            "MASTER_ADDR": "127.0.0.1",
            "MASTER_PORT": str(port),
        }
    )
    from bagreg.train import loop

    built = []

    def build_and_keep(*args, **kw):
        built.append(loop_build(*args, **kw))
        return built[-1]

    loop_build, loop.build_model = loop.build_model, build_and_keep
    loop.train(tiny_config(Path(out_root), "ddp", max_steps=DDP_STEPS), quiet=True)
    torch.save(built[0].state_dict(), Path(out_root) / f"rank{rank}.pt")
    torch.distributed.destroy_process_group()


@pytest.mark.slow  # about 15 s: two fresh processes import torch and train
def test_two_processes_equal_one_with_the_same_global_batch(tmp_path, synthetic_data):
    """DDP over gloo: 2 processes x 2 pairs train the same weights as 1 process x 4 pairs."""
    from bagreg.train.loop import train

    single = train(tiny_config(tmp_path, "single", max_steps=DDP_STEPS), quiet=True)
    torch.multiprocessing.spawn(_ddp_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2)
    a = safe_load(single / "checkpoint.pt")["model"]
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))
    ckpt = safe_load(tmp_path / "ddp" / "checkpoint.pt")
    assert ckpt["step"] == DDP_STEPS
    for k in a:
        torch.testing.assert_close(r0[k], r1[k], atol=0, rtol=0, msg=k)  # the ranks agree
        torch.testing.assert_close(ckpt["model"][k], r0[k], atol=0, rtol=0, msg=k)
        torch.testing.assert_close(a[k], r0[k], atol=2e-5, rtol=1e-4, msg=k)
    # the tolerance tells batches apart: one process on rank 0's half of each batch differs
    half = train(
        tiny_config(
            tmp_path,
            "half",
            max_steps=DDP_STEPS,
            optim={"batch_size": 2, "epochs": 1, "lr": 1e-3},
        ),
        quiet=True,
    )
    h = safe_load(half / "checkpoint.pt")["model"]
    assert any(not torch.allclose(h[k], r0[k], atol=2e-5, rtol=1e-4) for k in a)
    # and the training moved the weights from the loop's initial ones (the config's seed),
    # by what 3 Adam steps of lr 1e-3 move a weight at most (3e-3; measured 3.005e-3)
    torch.manual_seed(1234)
    start = DCDNetAtt(tiny_config(tmp_path, "init").model_config()).state_dict()
    moved = max(float((r0[k] - start[k]).abs().max()) for k in a)
    assert 5e-4 < moved < 4e-3, moved


@pytest.mark.parametrize(
    "bad,match",
    [
        ({"nope": 1}, "unknown key"),
        ({"model": {"k": 5000}}, "k=5000"),
        ({"model": {"widths": 3}}, "unknown key"),
        ({"eval_iterations": -1}, "iterations"),
        ({"model_type": "pointnet2"}, "unknown model"),
        ({"model_type": "dcp", "model": {"attention": "S"}}, "unknown key"),
        ({"loss": {"discount": 2.0}}, "discount"),
    ],
)
def test_bad_training_configs(bad, match):
    with pytest.raises(ConfigError, match=match):
        from_dict(TrainConfig, bad)


def test_weights_files_round_trip_and_mismatches(tmp_path):
    cfg = tiny_config(tmp_path, "w").model_config()
    model = DCDNetAtt(cfg)
    export_weights(model, tmp_path / "w.pt", {"note": "test"})
    loaded = load_weights(tmp_path / "w.pt", expect=cfg)
    for k, v in model.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[k], v)
    with pytest.raises(BagregError, match="another architecture"):
        load_weights(tmp_path / "w.pt", expect=replace(cfg, k=4))
    raw = (tmp_path / "w.pt").read_bytes()
    (tmp_path / "cut.pt").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(BagregError, match="not a readable"):
        load_weights(tmp_path / "cut.pt")
    torch.save({"hello": torch.zeros(1)}, tmp_path / "foreign.pt")
    with pytest.raises(BagregError, match="not a bagreg weights file"):
        load_weights(tmp_path / "foreign.pt")
    with pytest.raises(BagregError, match="no such"):
        load_weights(tmp_path / "missing.pt")


@pytest.mark.parametrize("model_type", ["pointnetlk", "fmr", "dcp", "deepgmr"])
def test_every_baseline_trains_with_the_same_loop(tmp_path, synthetic_data, model_type):
    """`bagreg train` with model_type: one epoch on 8 shapes, validation, best.pt that the
    registration method loads."""
    from bagreg.methods import get_method
    from bagreg.train.loop import train

    cfg = from_dict(
        TrainConfig,
        {
            "name": model_type,
            "out_root": str(tmp_path),
            "model_type": model_type,
            "preset": "tiny",
            "data": {
                "split": "official",
                "protocol": "noise",
                "protocol_overrides": {"num_points": 64},
                "train_limit": 8,
                "val_limit": 4,
            },
            "optim": {"batch_size": 4, "epochs": 1},
            "bf16": False,
            "threads": 1,
        },
    )
    run = train(cfg, quiet=True)
    assert (run / "best.pt").is_file() and (run / "val_log.csv").is_file()
    written = json.loads((run / "config.json").read_text())
    assert written["model_type"] == model_type and written["eval_iterations"] >= 1
    loaded = load_weights(run / "best.pt", model_type=model_type)
    assert loaded.cfg.num_points == 64
    p = np.random.default_rng(0).normal(size=(100, 3))
    res = get_method(model_type, weights=str(run / "best.pt")).register(p, p)
    assert np.isfinite(res.T_template_source).all()
