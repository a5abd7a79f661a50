"""ModelNet40 (1024 points per shape) and the PROTOCOL.md splits ``paper``, ``official``,
``unseen``."""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from bagreg.data.root import find_dataset
from bagreg.errors import BagregError, DataNotFoundError

LAYOUTS = ("modelnet40_1024", "modelnet40_ply_hdf5_2048")
NUM_POINTS = 1024
SPLIT_SEED = 1234  # the paper's seed


@dataclass(frozen=True)
class ModelNetFile:
    """One official part (train or test) of ModelNet40.

    Attributes:
        points: ``(S, 1024, 3)`` float32, each shape centred and scaled to unit radius.
        labels: ``(S,)`` int64 category indices into ``shape_names``.
        names: ``(S,)`` object ids such as ``airplane_0627`` (empty strings if the layout has none).
        shape_names: the 40 category names, index = label.
    """

    points: np.ndarray
    labels: np.ndarray
    names: np.ndarray
    shape_names: tuple[str, ...]


def _read_h5(files: list[Path]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    import h5py

    pts, labels, names = [], [], []
    for f in files:
        with h5py.File(f, "r") as h:
            data = np.asarray(h["data"][:, :NUM_POINTS], dtype=np.float32)
            pts.append(data)
            labels.append(np.asarray(h["label"]).reshape(-1).astype(np.int64))
            if "name" in h:
                names.append(
                    np.array(
                        [n.decode() if isinstance(n, bytes) else str(n) for n in h["name"][:]],
                        dtype=object,
                    )
                )
            else:
                # official layout: ply_data_train0.h5 beside ply_data_train_0_id2file.json
                m = re.match(r"(.*?)(\d+)$", f.stem)
                src = f.parent / (f"{m[1]}_{m[2]}_id2file.json" if m else "-")
                if src.exists():
                    names.append(
                        np.array([Path(s).stem for s in json.loads(src.read_text())], dtype=object)
                    )
                else:
                    names.append(np.array([""] * len(data), dtype=object))
    return np.concatenate(pts), np.concatenate(labels), np.concatenate(names)


@lru_cache(maxsize=4)
def _load(root: str, part: str) -> ModelNetFile:
    d = Path(root)
    if (d / f"{part}.h5").exists():
        files = [d / f"{part}.h5"]
    else:
        files = sorted(d.glob(f"ply_data_{part}*.h5"))
    if not files:
        raise DataNotFoundError(
            f"{d}: no ModelNet40 {part} files ({part}.h5 or ply_data_{part}*.h5)"
        )
    names_file = d / "shape_names.txt"
    if not names_file.exists():
        raise DataNotFoundError(f"{d}: shape_names.txt is missing")
    shape_names = tuple(s.strip() for s in names_file.read_text().splitlines() if s.strip())
    pts, labels, names = _read_h5(files)
    pts.setflags(write=False)
    return ModelNetFile(pts, labels, names, shape_names)


def load_modelnet40(part: str, data_root: str | os.PathLike | None = None) -> ModelNetFile:
    """Loads the official ``"train"`` (9843 shapes) or ``"test"`` (2468) part, first 1024 points
    per shape. Accepts ``modelnet40_1024/`` and the official ``modelnet40_ply_hdf5_2048/``.
    Cached per process; the arrays are read-only."""
    if part not in ("train", "test"):
        raise ValueError(f"part must be 'train' or 'test', got {part!r}")
    return _load(str(find_dataset(LAYOUTS, data_root)), part)


@dataclass(frozen=True)
class SplitSpec:
    """Which shapes each subset uses: ``(part, indices)`` pairs into the official parts."""

    name: str
    train: tuple[str, np.ndarray]
    val: tuple[str, np.ndarray]
    test: tuple[str, np.ndarray]

    def subset(self, which: str) -> tuple[str, np.ndarray]:
        if which not in ("train", "val", "test"):
            raise ValueError(f"subset must be train, val or test, got {which!r}")
        return getattr(self, which)


SPLITS = ("paper", "official", "unseen")


def make_split(
    name: str, train_labels: np.ndarray, test_labels: np.ndarray, seed: int = SPLIT_SEED
) -> SplitSpec:
    """The PROTOCOL.md split ``name`` given the official parts' labels.

    - ``paper``: 7500 train + 1000 val drawn from official train, 1000 test from official test.
    - ``official``: official train less a held-out slice of 800 for validation; all 2468 test.
    - ``unseen``: train/val from official-train labels 0-19 (500 held out for validation);
      test = every official-test shape with label 20-39.
    Draws are a seeded permutation (seed 1234), so the split is the same on every machine.
    """
    rng = np.random.default_rng(seed)
    n_train, n_test = len(train_labels), len(test_labels)
    if name == "paper":
        perm = rng.permutation(n_train)
        if n_train < 8500 or n_test < 1000:
            raise BagregError(
                f"the paper split needs 8500 train and 1000 test shapes; "
                f"found {n_train} and {n_test}"
            )
        test = np.sort(rng.permutation(n_test)[:1000])
        return SplitSpec(
            name,
            ("train", np.sort(perm[:7500])),
            ("train", np.sort(perm[7500:8500])),
            ("test", test),
        )
    if name == "official":
        perm = rng.permutation(n_train)
        return SplitSpec(
            name,
            ("train", np.sort(perm[800:])),
            ("train", np.sort(perm[:800])),
            ("test", np.arange(n_test)),
        )
    if name == "unseen":
        seen = np.flatnonzero(train_labels < 20)
        perm = rng.permutation(seen)
        return SplitSpec(
            name,
            ("train", np.sort(perm[500:])),
            ("train", np.sort(perm[:500])),
            ("test", np.flatnonzero(test_labels >= 20)),
        )
    raise BagregError(f"unknown split {name!r}; choose one of {', '.join(SPLITS)}")


def split_shapes(
    split: str, subset: str, data_root: str | os.PathLike | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Points ``(S, 1024, 3)`` and labels ``(S,)`` of one subset of a named split."""
    train, test = load_modelnet40("train", data_root), load_modelnet40("test", data_root)
    spec = make_split(split, train.labels, test.labels)
    part, idx = spec.subset(subset)
    f = train if part == "train" else test
    return f.points[idx], f.labels[idx]
