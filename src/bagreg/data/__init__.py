"""Data sets and registration pairs: ModelNet40, the PROTOCOL.md pair protocols, data root."""

from bagreg.data.modelnet import (
    SPLITS,
    ModelNetFile,
    SplitSpec,
    load_modelnet40,
    make_split,
    split_shapes,
)
from bagreg.data.protocols import (
    PROTOCOLS,
    PairProtocol,
    RegistrationPair,
    get_protocol,
    make_pair,
    pair_rng,
    random_pose,
    test_pair,
)
from bagreg.data.root import ENV_VAR, find_dataset

__all__ = [
    "ENV_VAR",
    "PROTOCOLS",
    "SPLITS",
    "ModelNetFile",
    "PairProtocol",
    "RegistrationPair",
    "SplitSpec",
    "find_dataset",
    "get_protocol",
    "load_modelnet40",
    "make_pair",
    "make_split",
    "pair_rng",
    "random_pose",
    "split_shapes",
    "test_pair",
]
