"""Where bagreg looks for data sets: ``--data-root``, then ``BAGREG_DATA``, then defaults."""

from __future__ import annotations

import os
from pathlib import Path

from bagreg.errors import DataNotFoundError

ENV_VAR = "BAGREG_DATA"


def _default_candidates() -> list[Path]:
    here = Path(__file__).resolve()
    # ../shared/data beside the current directory, and beside a source checkout
    # (src/bagreg/data/root.py -> checkout is parents[3]).
    cands = [Path.cwd().parent / "shared" / "data"]
    if len(here.parents) > 3:
        cands.append(here.parents[3].parent / "shared" / "data")
    cands.append(Path.home() / ".cache" / "bagreg")
    return cands


def data_root_candidates(explicit: str | os.PathLike | None = None) -> list[Path]:
    """The directories bagreg would try, in order."""
    if explicit is not None:
        return [Path(explicit)]
    env = os.environ.get(ENV_VAR)
    if env:
        return [Path(env)]
    return _default_candidates()


def find_dataset(subdirs: tuple[str, ...], explicit: str | os.PathLike | None = None) -> Path:
    """The first ``root / subdir`` that exists, over the candidate roots and ``subdirs``.

    Raises ``DataNotFoundError`` listing every place it looked and how to point at the data.
    """
    tried = []
    for root in data_root_candidates(explicit):
        for sub in subdirs:
            p = root / sub
            tried.append(str(p))
            if p.is_dir():
                return p
    raise DataNotFoundError(
        f"data set not found; looked in: {', '.join(tried)}. Point bagreg at the directory "
        f"holding {' or '.join(subdirs)} with --data-root DIR or {ENV_VAR}=DIR."
    )
