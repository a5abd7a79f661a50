"""A clean stdout for ``--json``: whatever a library prints while a command computes goes to
stderr, so that a program reading stdout gets exactly one JSON document.

Open3D's C++ logger (``[Open3D WARNING] Too few correspondences ...``) and other native code
write to file descriptor 1 directly, past ``sys.stdout``; redirecting ``sys.stdout`` alone
does not catch them, so the guard points descriptor 1 itself at stderr.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import threading
from collections.abc import Iterator


def _flush_c_stdio() -> None:
    """Flushes the C library's ``stdout`` buffer (native code printing through ``printf`` or
    ``fmt::print``): a pipe is block-buffered, and what it holds must land on stderr, not on
    the restored stdout after the JSON."""
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library handle (not Linux/macOS): nothing to do
        pass


#: how many quiet blocks (``stdout_to_stderr(quiet_open3d=True)``) are open, and Open3D's
#: verbosity before the outermost one lowered it (``None``: not lowered)
_quiet_blocks = 0
_saved_level = None
_quiet_lock = threading.Lock()


def import_open3d():
    """Open3D, imported where it is used: importing it takes ~1 s here (much of it for its
    plotting), which a command that never needs it (cartons alone) should not pay. Inside a
    quiet block it comes at errors-only verbosity."""
    import open3d as o3d

    with _quiet_lock:
        _lower(o3d)
    return o3d


def _lower(o3d) -> None:
    global _saved_level
    if _quiet_blocks and _saved_level is None:
        _saved_level = o3d.utility.get_verbosity_level()
        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)


@contextlib.contextmanager
def _open3d_errors_only() -> Iterator[None]:
    """Open3D at errors-only verbosity while inside: now if it is imported, else when
    ``import_open3d()`` first imports it; restored when the outermost block ends."""
    global _quiet_blocks, _saved_level
    with _quiet_lock:
        _quiet_blocks += 1
        if "open3d" in sys.modules:
            _lower(sys.modules["open3d"])
    try:
        yield
    finally:
        with _quiet_lock:
            _quiet_blocks -= 1
            if _quiet_blocks == 0 and _saved_level is not None:
                sys.modules["open3d"].utility.set_verbosity_level(_saved_level)
                _saved_level = None


@contextlib.contextmanager
def stdout_to_stderr(quiet_open3d: bool = False) -> Iterator[None]:
    """While inside, everything written to stdout (Python's ``sys.stdout`` and file
    descriptor 1 alike) goes to stderr; on exit stdout is restored, for the result alone.

    ``quiet_open3d`` also lowers Open3D's verbosity to errors (its warnings about failed
    feature matches say nothing the result's ``converged`` and ``fitness`` do not).
    Not for threads that print results concurrently: descriptor 1 is process-wide.
    """
    sys.stdout.flush()
    _flush_c_stdio()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        # sys.stdout need not be descriptor 1 (a test's capture, an embedding program)
        with contextlib.redirect_stdout(sys.stderr):
            with _open3d_errors_only() if quiet_open3d else contextlib.nullcontext():
                yield
    finally:
        sys.stdout.flush()
        _flush_c_stdio()
        os.dup2(saved, 1)
        os.close(saved)


def json_output(enabled: bool, quiet_open3d: bool = False) -> contextlib.AbstractContextManager:
    """``stdout_to_stderr`` when a command prints JSON, else nothing: the human-readable
    output keeps the libraries' messages where they were."""
    return stdout_to_stderr(quiet_open3d) if enabled else contextlib.nullcontext()
