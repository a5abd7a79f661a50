"""The training configuration: defaults in code, YAML files in configs/ override them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from bagreg.data.general_pairs import GeneralPairsConfig
from bagreg.errors import ConfigError
from bagreg.models.losses import LossConfig
from bagreg.models.zoo import get_spec, resolve_config


@dataclass(frozen=True)
class DataConfig:
    #: ModelNet40 split of PROTOCOL.md: paper, official or unseen; or "bags": synthetic
    #: template-vs-observed sack pairs (bagreg.data.bag_pairs), no ModelNet40 needed
    split: str = "paper"
    #: pair protocol of PROTOCOL.md (clean, noise, partial, crop, resampled, ...); "bags"
    #: with the bags split; "general": independently sampled, randomly oriented pairs of the
    #: split's training shapes mixed with procedural shapes (bagreg.data.general_pairs, set
    #: by ``general``)
    protocol: str = "clean"
    #: overrides of the protocol's fields, for example {noise_std: 0.02}
    protocol_overrides: dict[str, Any] = field(default_factory=dict)
    #: train on the first N shapes of the training part only (0: all); for smoke runs and
    #: overfitting checks
    train_limit: int = 0
    #: validation pairs per evaluation (the first ones of the validation split)
    val_limit: int = 1000
    #: seed of the validation pairs (the test seed of PROTOCOL.md is separate)
    val_seed: int = 4321
    #: training pairs per epoch of the bags split
    bag_pairs: int = 4000
    #: the pairs of the "general" protocol
    general: GeneralPairsConfig = field(default_factory=GeneralPairsConfig)

    def __post_init__(self) -> None:
        if (self.split == "bags") != (self.protocol == "bags"):
            raise ConfigError(
                "data.split 'bags' goes with data.protocol 'bags' (and only with it); "
                f"got split {self.split!r}, protocol {self.protocol!r}"
            )
        if self.protocol == "general" and self.protocol_overrides:
            raise ConfigError("data.protocol 'general' is set by data.general, not overrides")
        if self.bag_pairs < 1:
            raise ConfigError(f"data.bag_pairs must be >= 1, got {self.bag_pairs}")


@dataclass(frozen=True)
class OptimConfig:
    #: Adam learning rate
    lr: float = 1e-4
    weight_decay: float = 0.0
    #: pairs per optimiser step, summed over all processes
    batch_size: int = 64
    epochs: int = 300
    #: multiply the learning rate by lr_gamma every lr_step_epochs epochs (the paper: 0.1 / 50)
    lr_step_epochs: int = 50
    lr_gamma: float = 0.1
    #: clip the gradient norm (0 disables)
    grad_clip: float = 1.0


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs; written into the run folder and every checkpoint."""

    #: a name for the run; the run folder is out_root/name
    name: str = "dcdnet"
    out_root: str = "runs"
    #: the network: dcdnet, pointnetlk, fmr, dcp or deepgmr (bagreg.models.zoo)
    model_type: str = "dcdnet"
    #: the architecture preset (paper, cpu or tiny) and field overrides on top of it
    preset: str = "cpu"
    model: dict[str, Any] = field(default_factory=dict)
    loss: LossConfig = field(default_factory=LossConfig)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    #: network iterations with gradients in training, and at validation/test; 0 takes the
    #: network's own default (dcdnet 2 and 6, pointnetlk/fmr 5 and 10, dcp/deepgmr 1 and 1)
    train_iterations: int = 0
    eval_iterations: int = 0
    seed: int = 1234
    #: start from the network weights of this file (a weights file or a training checkpoint of
    #: the same architecture), fresh optimiser: fine-tuning, e.g. the noise model from the clean
    #: one; "" starts from random weights. Ignored when a run is resumed.
    init_weights: str = ""
    #: with init_weights of another architecture of the same network: load the tensors whose
    #: names and shapes match, leave the others at their fresh values (listed in the log)
    init_partial: bool = False
    #: bf16 autocast where it is fast (CUDA; a CPU with AMX or AVX512-BF16: models.precision);
    #: fp32 when false or where it would be emulated
    bf16: bool = True
    #: torch threads per process (0: leave torch's default)
    threads: int = 0
    #: write a checkpoint at least this often (minutes)
    checkpoint_minutes: float = 5.0
    #: stop after this many optimiser steps or minutes (0: no limit), checkpointing first
    max_steps: int = 0
    max_minutes: float = 0.0
    #: log a training row every this many steps
    log_every: int = 10

    def __post_init__(self) -> None:
        spec = get_spec(self.model_type)
        # 0 resolves to the network's default, so the written config says what was run
        if self.train_iterations == 0:
            object.__setattr__(self, "train_iterations", spec.train_iterations)
        if self.eval_iterations == 0:
            object.__setattr__(self, "eval_iterations", spec.eval_iterations)
        if self.train_iterations < 1 or self.eval_iterations < 1:
            raise ConfigError(
                "train_iterations and eval_iterations must be >= 1 (0 takes the network's default)"
            )
        if self.optim.batch_size < 1 or self.optim.epochs < 1:
            raise ConfigError("optim.batch_size and optim.epochs must be >= 1")
        self.model_config()  # validates the overrides

    def model_config(self) -> Any:
        """The resolved architecture: the preset with ``model`` overrides applied."""
        return resolve_config(self.model_type, self.preset, self.model)
