"""Compiled loops of the carton search (Numba), for the work NumPy does as many passes over
whole maps: turning the coarse maps, their integral images, the coarse score of every
position and its local maxima.

Each kernel gives, to the bit, what the NumPy expressions it replaced gave (the tests in
``tests/app/test_kernels.py`` hold them to NumPy versions written out there): the same
float32 operations in the same order, with the thresholds rounded as NumPy rounds a Python
float against a float32 array. They release the GIL, so the coarse search's threads run on
both cores.

Numba compiles each kernel on its first call (a few seconds) and caches the machine code
beside this file (``__pycache__``), so later processes load it in milliseconds.
"""

from __future__ import annotations

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")


@_jit
def turn_maps(
    maps: np.ndarray, rows: int, cols: int, c: float, s: float, off_i: float, off_j: float
) -> np.ndarray:
    """``(K, rows, cols)``: ``maps`` ``(K, R, C)`` at the nearest cell to
    ``(c r + s q + off_i, -s r + c q + off_j)`` for each grid cell ``(r, q)``, 0 outside."""
    K, R, C = maps.shape
    out = np.zeros((K, rows, cols), dtype=maps.dtype)
    for r in range(rows):
        for q in range(cols):
            i = np.int64(np.rint(c * r + s * q + off_i))
            j = np.int64(np.rint(-s * r + c * q + off_j))
            if 0 <= i < R and 0 <= j < C:
                for k in range(K):
                    out[k, r, q] = maps[k, i, j]
    return out


@_jit
def integrals(maps: np.ndarray, pad: int) -> np.ndarray:
    """``(K, R + 2 pad + 1, C + 2 pad + 1)`` float32: the integral images of ``maps``
    ``(K, R, C)``, each padded by ``pad`` zeros on every side (running sums down the rows,
    then along them)."""
    K, R, C = maps.shape
    rows, cols = R + 2 * pad + 1, C + 2 * pad + 1
    out = np.zeros((K, rows, cols), dtype=np.float32)
    for k in range(K):
        for i in range(R):
            for j in range(C):
                out[k, pad + 1 + i, pad + 1 + j] = maps[k, i, j]
        for i in range(1, rows):
            for j in range(cols):
                out[k, i, j] += out[k, i - 1, j]
        for i in range(rows):
            for j in range(1, cols):
                out[k, i, j] += out[k, i, j - 1]
    return out


@_jit
def _box(I: np.ndarray, pad: int, r: int, c: int, r0: int, r1: int, c0: int, c1: int):
    """The sum over rows ``[r + r0, r + r1)`` and columns ``[c + c0, c + c1)`` from the padded
    integral image ``I`` (as NumPy's ``D - B - C + A``)."""
    a = I[pad + r + r0, pad + c + c0]
    b = I[pad + r + r0, pad + c + c1]
    cc = I[pad + r + r1, pad + c + c0]
    d = I[pad + r + r1, pad + c + c1]
    return ((d - b) - cc) + a


@_jit
def score_map(
    It: np.ndarray,
    Iv: np.ndarray,
    Ie: np.ndarray,
    Ii: np.ndarray,
    use_view: bool,
    pad: int,
    R: int,
    C: int,
    core: np.ndarray,
    sides: np.ndarray,
    areas: np.ndarray,
    consts: np.ndarray,
) -> np.ndarray:
    """``(R, C)`` float32: ``footprints.score_maps`` at every cell that can score at least
    ``consts[4]``, ``-inf`` elsewhere.

    ``core`` ``(4,)`` and ``sides`` ``(4, 4)``: the core's and each side strip's row and column
    ranges ``(r0, r1, c0, c1)`` relative to the cell; ``areas`` ``(4,)`` float32: the strips'
    areas; ``consts`` float32: the minimum valid sum (no view) or ``MIN_VALID`` (with the
    view), the minimum in-view sum of the core, the minimum in-view sum of a strip,
    ``FILL_WEIGHT``, the floor. A strip's edge is at most 1 (its edge map is at most its
    valid, or in-view, map), so a cell whose top fraction ``t / v`` keeps ``1 - FILL_WEIGHT
    (1 - t / v)`` under the floor is not scored."""
    out = np.full((R, C), -np.inf, dtype=np.float32)
    min_valid, min_in_view, side_seen, fill = consts[0], consts[1], consts[2], consts[3]
    # t / v below this cannot reach the floor (less a margin for float32 rounding)
    min_top = 1.0 - (1.0 - consts[4]) / consts[3] - 1e-3
    half, one, tiny = np.float32(0.5), np.float32(1.0), np.float32(1e-6)
    r0, r1, c0, c1 = core[0], core[1], core[2], core[3]
    e = np.empty(4, dtype=np.float32)
    for r in range(R):
        for c in range(C):
            v = _box(Iv, pad, r, c, r0, r1, c0, c1)
            if use_view:
                in_view = _box(Ii, pad, r, c, r0, r1, c0, c1)
                if not (v >= min_valid * in_view and in_view >= min_in_view):
                    continue
            elif not v >= min_valid:
                continue
            t = _box(It, pad, r, c, r0, r1, c0, c1)
            if t < min_top * v:
                continue
            n_sides = 0
            for k in range(4):
                sk = sides[k]
                ek = _box(Ie, pad, r, c, sk[0], sk[1], sk[2], sk[3])
                if not use_view:
                    e[k] = ek / areas[k]
                    continue
                seen = _box(Ii, pad, r, c, sk[0], sk[1], sk[2], sk[3])
                if seen >= side_seen:
                    n_sides += 1
                    e[k] = ek / max(seen, tiny)
                else:
                    e[k] = one
            if use_view and n_sides < 2:
                continue
            a, b = min(e[0], e[1]), max(e[0], e[1])
            cc, d = min(e[2], e[3]), max(e[2], e[3])
            lowest, second = min(a, cc), min(max(a, cc), min(b, d))
            out[r, c] = half * (lowest + second) - fill * (one - t / v)
    return out


@_jit
def peaks(s: np.ndarray, size: int, floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Row and column (row-major order) of the cells of ``s`` at least ``floor`` that equal
    the maximum of the ``size x size`` window centred on them (``-inf`` beyond the map): what
    ``s == maximum_filter(s, size, mode="constant", cval=-inf)`` marks above ``floor``."""
    R, C = s.shape
    lo = size // 2  # SciPy's window for an even size reaches one cell further back
    hi = size - 1 - lo
    rr = []
    cc = []
    for r in range(R):
        for c in range(C):
            x = s[r, c]
            if not x >= floor:
                continue
            top = True
            for i in range(max(r - lo, 0), min(r + hi + 1, R)):
                for j in range(max(c - lo, 0), min(c + hi + 1, C)):
                    if s[i, j] > x:
                        top = False
                        break
                if not top:
                    break
            if top:
                rr.append(r)
                cc.append(c)
    return np.array(rr, dtype=np.int64), np.array(cc, dtype=np.int64)
