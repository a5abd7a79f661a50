"""``bagreg train``: the training loop, readable top to bottom.

One process, or several under ``torchrun`` (DistributedDataParallel: gloo on CPU, nccl on
GPU). Every global batch is the same whatever the number of processes: batch ``b`` of epoch
``e`` is a fixed slice of a permutation drawn from ``(seed, e)``, each rank takes its share,
and DDP averages the gradients. Pairs are made on the fly from ``(seed, epoch, index)``, so
a resumed run sees exactly the batches it would have seen.
"""

from __future__ import annotations

import csv
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bagreg.config import to_dict
from bagreg.data.bag_pairs import BagPairDataset, bag_protocol, validation_bag_pair
from bagreg.data.general_pairs import MODELNET, GeneralPairDataset
from bagreg.data.modelnet import split_shapes
from bagreg.data.pairs import PairDataset
from bagreg.data.protocols import RegistrationPair, get_protocol, test_pair
from bagreg.errors import BagregError
from bagreg.models.dcdnet import count_parameters
from bagreg.models.losses import LossTerms, aligned_source, dcdnet_loss
from bagreg.models.precision import use_bf16
from bagreg.models.weights import atomic_save, export_weights, load_weights, safe_load
from bagreg.models.zoo import build_model, config_from_dict
from bagreg.provenance import environment
from bagreg.train.config import TrainConfig
from bagreg.train.validate import evaluate_pairs

TRAIN_FIELDS = (
    "step",
    "epoch",
    "batch",
    "loss",
    "pose",
    "point",
    "feature",
    "lr",
    "pairs_per_s",
    "elapsed_s",
)
VAL_FIELDS = (
    "epoch",
    "step",
    "elapsed_s",
    "err_r",
    "err_t",
    "mae_r",
    "rmse_r",
    "mae_t",
    "rmse_t",
    "recall_r1_t001",
    "recall_r5_t005",
    "err_r_iter1",
    "best",
)


def _dist() -> tuple[int, int]:
    """(rank, world size), initialising the process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not torch.distributed.is_initialized():
        backend = (
            "nccl"
            if torch.cuda.is_available() and os.environ.get("BAGREG_DEVICE") == "cuda"
            else "gloo"
        )
        torch.distributed.init_process_group(backend)
    return int(os.environ.get("RANK", "0")), world


def _append_csv(path: Path, fields: tuple[str, ...], row: dict[str, Any]) -> None:
    new = not path.exists()
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        if new:
            w.writeheader()
        w.writerow({k: row.get(k, "") for k in fields})


def _follow_schedule(opt, sched, cfg: TrainConfig, epoch: int, quiet: bool) -> None:
    """On resume, the config's learning-rate schedule holds, not the checkpoint's: a run
    whose validation flattens can be given an earlier step (``lr_step_epochs``) when it is
    resumed. The rate is then what a run started with this schedule would have at ``epoch``;
    unchanged schedules keep the checkpoint's state exactly."""
    step_size, gamma = cfg.optim.lr_step_epochs, cfg.optim.lr_gamma
    if sched.step_size == step_size and sched.gamma == gamma:
        return
    lr = cfg.optim.lr * gamma ** (epoch // step_size)
    if not quiet:
        print(
            f"bagreg train: the config's schedule (x{gamma} every {step_size} epochs) replaces "
            f"the checkpoint's (x{sched.gamma} every {sched.step_size}): learning rate {lr:g} "
            f"from epoch {epoch + 1}"
        )
    sched.step_size, sched.gamma = step_size, gamma
    sched.base_lrs = [cfg.optim.lr for _ in opt.param_groups]
    for g in opt.param_groups:
        g["lr"] = lr
    sched._last_lr = [lr for _ in opt.param_groups]


def train(
    cfg: TrainConfig,
    resume: str | os.PathLike | None = None,
    device: str = "cpu",
    data_root: str | None = None,
    quiet: bool = False,
) -> Path:
    """Trains the network ``cfg`` names; returns the run folder (checkpoint, logs, weights)."""
    rank, world = _dist()
    if cfg.optim.batch_size % world:
        raise BagregError(
            f"batch_size {cfg.optim.batch_size} does not split over {world} "
            "processes; choose a multiple"
        )
    if device == "cuda" and not torch.cuda.is_available():
        raise BagregError("--device cuda: no CUDA device is available here")
    dev = torch.device(
        device if device != "cuda" else f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}"
    )
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    run = Path(cfg.out_root) / cfg.name
    ckpt_path = run / "checkpoint.pt"
    if resume is None and ckpt_path.exists():
        raise BagregError(
            f"{run} already holds a run; pass --resume {ckpt_path} to continue "
            "it, or choose another name"
        )
    if rank == 0:
        run.mkdir(parents=True, exist_ok=True)
        (run / "config.json").write_text(json.dumps(to_dict(cfg), indent=2) + "\n")

    # Data: shapes of the split, pairs of the protocol made on the fly.
    dataset: PairDataset | BagPairDataset | GeneralPairDataset
    if cfg.data.split == "bags":  # synthetic sacks, made on the fly (bagreg.data.bag_pairs)
        protocol = bag_protocol(**cfg.data.protocol_overrides)
        dataset = BagPairDataset(cfg.data.bag_pairs, protocol, cfg.seed)
        n_val = cfg.data.val_limit

        def val_pair(i: int) -> RegistrationPair:
            return validation_bag_pair(i, cfg.data.val_seed, protocol)

    elif cfg.data.protocol == "general":  # independent samplings, procedural shapes mixed in
        gcfg = cfg.data.general
        wants_modelnet = gcfg.mix.get(MODELNET, 0.0) > 0
        train_shapes = (
            split_shapes(cfg.data.split, "train", data_root)[0] if wants_modelnet else None
        )
        if train_shapes is not None and cfg.data.train_limit:
            train_shapes = train_shapes[: cfg.data.train_limit]
        val_shapes = split_shapes(cfg.data.split, "val", data_root)[0] if wants_modelnet else None
        dataset = GeneralPairDataset(gcfg, train_shapes, cfg.seed)
        val_set = GeneralPairDataset(
            gcfg, val_shapes, cfg.data.val_seed, size=cfg.data.val_limit, epoch=None
        )
        n_val = cfg.data.val_limit
        val_pair = val_set.pair

    else:
        protocol = get_protocol(cfg.data.protocol, **cfg.data.protocol_overrides)
        train_shapes, train_labels = split_shapes(cfg.data.split, "train", data_root)
        if cfg.data.train_limit:
            train_shapes = train_shapes[: cfg.data.train_limit]
            train_labels = train_labels[: cfg.data.train_limit]
        val_shapes, _ = split_shapes(cfg.data.split, "val", data_root)
        dataset = PairDataset(train_shapes, protocol, cfg.seed, train_labels)
        n_val = min(cfg.data.val_limit, len(val_shapes))

        def val_pair(i: int) -> RegistrationPair:
            return test_pair(val_shapes, protocol, i, cfg.data.val_seed)

    per_rank = cfg.optim.batch_size // world
    batches_per_epoch = len(dataset) // cfg.optim.batch_size  # the last partial batch is dropped

    # Model and optimiser.
    torch.manual_seed(cfg.seed)  # same initial weights on every rank
    model = build_model(cfg.model_type, cfg.model_config()).to(dev)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    sched = torch.optim.lr_scheduler.StepLR(opt, cfg.optim.lr_step_epochs, cfg.optim.lr_gamma)
    epoch, batch_start, step, best, elapsed0 = 0, 0, 0, float("inf"), 0.0
    if cfg.init_weights and resume is None:
        if cfg.init_partial:
            _load_matching(model, cfg.init_weights, cfg.model_type, quiet or rank != 0)
        else:
            init = load_weights(cfg.init_weights, expect=model.cfg, model_type=cfg.model_type)
            model.load_state_dict(init.state_dict())
    if resume is not None:
        blob = safe_load(resume, dev)
        if config_from_dict(cfg.model_type, blob["model_config"]) != model.cfg:
            raise BagregError(
                f"{resume}: the checkpoint is of another architecture than the config describes"
            )
        model.load_state_dict(blob["model"])
        opt.load_state_dict(blob["optimizer"])
        sched.load_state_dict(blob["scheduler"])
        epoch, batch_start, step = blob["epoch"], blob["batch"], blob["step"]
        _follow_schedule(opt, sched, cfg, epoch, quiet or rank != 0)
        best, elapsed0 = blob["best"], blob["elapsed_s"]
    net = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    if rank == 0 and not quiet:
        print(
            f"bagreg train: {cfg.name}: {count_parameters(model):,} parameters, "
            f"{len(dataset)} training shapes, {batches_per_epoch} batches of "
            f"{cfg.optim.batch_size} per epoch, {world} process(es), device {dev}, "
            f"{'bf16' if use_bf16(dev.type, cfg.bf16) else 'fp32'}"
            + (" (bf16 would be emulated here)" if cfg.bf16 and not use_bf16(dev.type) else "")
        )

    env = environment()  # once: the code this process runs, not the checkout at save time

    def save_checkpoint(epoch_: int, batch_: int) -> None:
        if rank:
            return
        atomic_save(
            {
                "model": model.state_dict(),
                "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(),
                "epoch": epoch_,
                "batch": batch_,
                "step": step,
                "best": best,
                "elapsed_s": elapsed0 + time.time() - t_start,
                "config": to_dict(cfg),
                "model_config": to_dict(model.cfg),
                "env": env,
            },
            ckpt_path,
        )

    t_start = last_ckpt = time.time()
    t_log, pairs_since = time.time(), 0
    tb = _tensorboard(run) if rank == 0 else None
    # A progress bar on a terminal; plain lines (every log_every steps) in a log file.
    bar = None
    if rank == 0 and not quiet and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(
            total=batches_per_epoch,
            initial=batch_start,
            desc=f"epoch {epoch}",
            unit="batch",
            dynamic_ncols=True,
        )

    def validate(epochs_done: float) -> None:
        """Validation on fixed pairs; best weights by rotation error (rank 0 only)."""
        nonlocal best
        if rank:
            return
        epochs_done = int(epochs_done) if float(epochs_done).is_integer() else round(epochs_done, 3)
        summ = evaluate_pairs(model, val_pair, n_val, cfg.eval_iterations, bf16=cfg.bf16)
        final = summ[-1]
        # the iteration count with the lowest validation error is the weights' own: best.pt
        # is chosen by it, and records it (LearnedMethod then runs that many iterations)
        k = int(np.argmin([s.err_r for s in summ]))
        is_best = summ[k].err_r < best
        if is_best:
            best = summ[k].err_r
            export_weights(
                model,
                run / "best.pt",
                {
                    "epoch": epochs_done,
                    "step": step,
                    "val": summ[k].as_dict(),
                    "iterations": k + 1,
                    "iterations_note": (
                        f"lowest validation Error(R) of 1..{len(summ)} iterations ({n_val} pairs)"
                    ),
                    "config": to_dict(cfg),
                    "env": env,
                },
            )
        _append_csv(
            run / "val_iterations.csv",
            ("epoch", "step", *(f"err_r_{i + 1}" for i in range(len(summ)))),
            {
                "epoch": epochs_done,
                "step": step,
                **{f"err_r_{i + 1}": f"{s.err_r:.4f}" for i, s in enumerate(summ)},
            },
        )
        row = {
            "epoch": epochs_done,
            "step": step,
            "elapsed_s": f"{elapsed0 + time.time() - t_start:.0f}",
            **{k: f"{getattr(final, k):.5f}" for k in VAL_FIELDS[3:11]},
            "err_r_iter1": f"{summ[0].err_r:.4f}",
            "best": int(is_best),
        }
        _append_csv(run / "val_log.csv", VAL_FIELDS, row)
        if tb is not None:
            for k in ("err_r", "err_t", "mae_r", "mae_t"):
                tb.add_scalar(f"val/{k}", getattr(final, k), step)
        if not quiet:
            print(
                f"validation after epoch {epochs_done}: Error(R) {final.err_r:.3f} deg, Error(t) "
                f"{final.err_t:.4f}, MAE(R) {final.mae_r:.3f}; lowest after {k + 1} "
                f"iteration(s): {summ[k].err_r:.3f}{' (best)' if is_best else ''}",
                flush=True,
            )

    stop, stop_batch = False, 0
    while epoch < cfg.optim.epochs and not stop:
        dataset.set_epoch(epoch)
        perm = np.random.default_rng([cfg.seed, epoch]).permutation(len(dataset))
        model.train()
        for b in range(batch_start, batches_per_epoch):
            ids = perm[b * cfg.optim.batch_size + rank * per_rank :][:per_rank]
            terms = _train_step(net, model, opt, [dataset[int(i)] for i in ids], cfg, dev)
            step += 1
            pairs_since += cfg.optim.batch_size
            if bar is not None:
                bar.update(1)
            if rank == 0 and step % cfg.log_every == 0:
                now = time.time()
                rate = pairs_since / (now - t_log)
                t_log, pairs_since = now, 0
                row = {
                    "step": step,
                    "epoch": epoch,
                    "batch": b + 1,
                    "loss": f"{terms.total.item():.5f}",
                    "pose": f"{terms.pose.item():.5f}",
                    "point": f"{terms.point.item():.5f}",
                    "feature": f"{terms.feature.item():.5f}",
                    "lr": f"{sched.get_last_lr()[0]:.3g}",
                    "pairs_per_s": f"{rate:.2f}",
                    "elapsed_s": f"{elapsed0 + now - t_start:.0f}",
                }
                _log_train_row(run, row, rate, tb, bar, quiet, batches_per_epoch)
            minutes = (time.time() - t_start) / 60
            if (cfg.max_steps and step >= cfg.max_steps) or (
                cfg.max_minutes and minutes >= cfg.max_minutes
            ):
                stop, stop_batch = True, b + 1
                break
            if time.time() - last_ckpt > cfg.checkpoint_minutes * 60:
                save_checkpoint(epoch, b + 1)
                last_ckpt = time.time()
        if stop:
            # a run limited by steps or minutes ends with its own validation, so best.pt exists
            validate(epoch + stop_batch / batches_per_epoch)
            save_checkpoint(epoch, stop_batch)
            break
        # End of epoch: validation on fixed pairs, best weights by rotation error.
        batch_start = 0
        epoch += 1
        sched.step()
        if bar is not None:
            bar.reset()
            bar.set_description(f"epoch {epoch}")
        validate(epoch)
        save_checkpoint(epoch, 0)
        last_ckpt = time.time()
    if bar is not None:
        bar.close()
    if tb is not None:
        tb.close()
    if world > 1:
        torch.distributed.barrier()
    return run


def _load_matching(model: torch.nn.Module, path: str, model_type: str, quiet: bool) -> None:
    """Loads the tensors of the weights file ``path`` whose names and shapes match ``model``'s
    (fine-tuning across a change of architecture); says which stay fresh."""
    src = load_weights(path, model_type=model_type).state_dict()
    own = model.state_dict()
    taken = {k: v for k, v in src.items() if k in own and own[k].shape == v.shape}
    model.load_state_dict(taken, strict=False)
    fresh = sorted(set(own) - set(taken))
    if not taken:
        raise BagregError(f"{path}: no tensor of these weights fits the model")
    if not quiet:
        print(
            f"bagreg train: {len(taken)} tensors from {path}; fresh: {', '.join(fresh) or 'none'}",
            flush=True,
        )


def _train_step(
    net: torch.nn.Module,
    model: torch.nn.Module,
    opt: torch.optim.Optimizer,
    pairs: list,
    cfg: TrainConfig,
    dev: torch.device,
) -> LossTerms:
    """One optimiser step on ``pairs`` (this process's share of a batch): forward pass,
    loss, backward pass, gradient clipping; returns the loss terms. ``net`` is ``model``,
    or its DistributedDataParallel wrapper."""
    batch = torch.utils.data.default_collate(pairs)
    src, tmpl, T_gt = (
        batch.source.to(dev),
        batch.template.to(dev),
        batch.T_template_source.to(dev),
    )
    wants_aligned = cfg.model_type == "dcdnet" and cfg.loss.feature_weight > 0
    aligned = aligned_source(src, T_gt) if wants_aligned else None
    with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=use_bf16(dev.type, cfg.bf16)):
        out = net(src, tmpl, iterations=cfg.train_iterations, aligned_source=aligned)
        terms = dcdnet_loss(out, src, tmpl, T_gt, cfg.loss)
    opt.zero_grad(set_to_none=True)
    terms.total.backward()
    if cfg.optim.grad_clip:
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.optim.grad_clip)
    opt.step()
    return terms


def _log_train_row(
    run: Path, row: dict[str, Any], rate: float, tb, bar, quiet: bool, batches_per_epoch: int
) -> None:
    """A training log row into train_log.csv, TensorBoard (``tb``, when there is one) and
    the progress bar, or a plain line when there is no bar (``rate``: pairs per second)."""
    _append_csv(run / "train_log.csv", TRAIN_FIELDS, row)
    if tb is not None:
        for k in ("loss", "pose", "point", "feature", "pairs_per_s"):
            tb.add_scalar(f"train/{k}", float(row[k]), row["step"])
    if bar is not None:
        bar.set_postfix(loss=row["loss"], pairs_s=f"{rate:.1f}")
    elif not quiet:
        print(
            f"epoch {row['epoch']} batch {row['batch']}/{batches_per_epoch} step {row['step']}: "
            f"loss {row['loss']} (pose {row['pose']}, point {row['point']}, feature "
            f"{row['feature']}), {rate:.1f} pairs/s",
            flush=True,
        )


def _tensorboard(run: Path):  # -> SummaryWriter | None
    """A TensorBoard writer into the run folder when tensorboard is installed (optional)."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(run / "tensorboard"))
