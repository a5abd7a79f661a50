"""Shared fixtures. ModelNet40 tests skip with the reason when the data root is absent."""

from __future__ import annotations

import numpy as np
import pytest

from bagreg.errors import DataNotFoundError


@pytest.fixture(scope="session")
def modelnet_test():
    """The official ModelNet40 test part, or a skip saying where bagreg looked."""
    from bagreg.data import load_modelnet40

    try:
        return load_modelnet40("test")
    except DataNotFoundError as e:
        pytest.skip(f"ModelNet40 not available: {e}")


@pytest.fixture(scope="session")
def modelnet_train():
    from bagreg.data import load_modelnet40

    try:
        return load_modelnet40("train")
    except DataNotFoundError as e:
        pytest.skip(f"ModelNet40 not available: {e}")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261215)
