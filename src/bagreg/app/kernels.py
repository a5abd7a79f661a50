"""Compiled loops of the carton search (Numba), for what NumPy did as many calls on small or
medium arrays per candidate, or as many passes over whole maps: the coarse search (turning
the maps, their integral images, every position's score, its maxima), the refinement, the
outline's points and fit, the own-top score, the neighbours' fills, the overlap test, a
carton's points, the checks' nearest-point distances, the support's mixture fit.

``tests/app/test_kernels.py`` holds each kernel to the NumPy it replaced, written out there.
Most give it to the bit (counts, and the coarse maps' multiples of 1/8, sum exactly in any
order; thresholds are rounded as NumPy rounds a Python float against a float32 array); those
that sum floats (``refine``, ``outline_fit``, ``side_cover``, ``plane_mixture``) in another
order, to 1e-9 of it. They release the GIL, so the coarse search's threads run on both
cores.

Numba compiles each kernel on its first call and caches the machine code beside this file
(``__pycache__``): about 45 s for all of them once (``scripts/warm_kernels.py``, which
``make`` runs at install), about a second to load them in a new process.
"""

from __future__ import annotations

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")


@_jit
def turned_integrals(
    maps: np.ndarray,
    rows: int,
    cols: int,
    c: float,
    s: float,
    off_i: float,
    off_j: float,
    pad: int,
) -> np.ndarray:
    """``(K, rows + 2 pad + 1, cols + 2 pad + 1)`` float32: the integral images, each padded
    by ``pad`` zeros on every side, of ``maps`` ``(K, R, C)`` turned onto a ``rows x cols``
    grid: at grid cell ``(r, q)``, the maps' nearest cell to ``(c r + s q + off_i, -s r + c q
    + off_j)`` (0 outside). The running sums run down the rows, then along them; the maps
    hold multiples of 1/8 (2 x 2 means of 0, 1/2 and 1), whose float32 sums are exact to
    2**21, so any order of summation gives the same integral."""
    K, R, C = maps.shape
    H, W = rows + 2 * pad + 1, cols + 2 * pad + 1
    out = np.zeros((K, H, W), dtype=np.float32)
    run = np.zeros(K, dtype=np.float32)  # each map's running sum along the grid's row
    for r in range(rows):
        run[:] = 0.0
        o = pad + 1 + r
        for q in range(cols):
            i = np.int64(np.rint(c * r + s * q + off_i))
            j = np.int64(np.rint(-s * r + c * q + off_j))
            if 0 <= i < R and 0 <= j < C:
                for k in range(K):
                    run[k] += maps[k, i, j]
            for k in range(K):
                out[k, o, pad + 1 + q] = out[k, o - 1, pad + 1 + q] + run[k]
        for k in range(K):  # the padding beyond the grid's columns adds nothing
            for q in range(pad + 1 + cols, W):
                out[k, o, q] = out[k, o, pad + cols]
    for k in range(K):  # nor the padding below its rows
        for o in range(pad + 1 + rows, H):
            out[k, o, :] = out[k, pad + rows, :]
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


@_jit
def _cell(px: float, py: float, ox: float, oy: float, cell: float) -> tuple[int, int]:
    """The ``(row, col)`` of support-frame point ``(px, py)`` (``HeightMap.cell_of``)."""
    return np.int64(np.floor((py - oy) / cell)), np.int64(np.floor((px - ox) / cell))


@_jit
def _bounds(x: float, y: float, half: float, grid: np.ndarray, R: int, C: int):
    """``(r0, r1, c0, c1)``: the rows and columns of the cells within the square ``half``
    either side of ``(x, y)`` (``instances_search.window``)."""
    r0, c0 = _cell(x - half, y - half, grid[0], grid[1], grid[2])
    r1, c1 = _cell(x + half, y + half, grid[0], grid[1], grid[2])
    r0, c0 = max(r0, 0), max(c0, 0)
    r1, c1 = min(r1 + 1, R), min(c1 + 1, C)
    return r0, max(r1, r0), c0, max(c1, c0)


@_jit
def _own(
    height: np.ndarray,
    blocked: np.ndarray,
    r: int,
    c: int,
    pose: np.ndarray,
    ox: float,
    oy: float,
    cell: float,
    band: float,
) -> bool:
    """Whether cell ``(r, c)`` is the candidate's own top (``instances_search._own_top``):
    within ``band`` of its top's plane at the cell's centre and not ``blocked``."""
    x, y, z_top, sx, sy = pose[0], pose[1], pose[4], pose[5], pose[6]
    xc, yc = ox + (c + 0.5) * cell, oy + (r + 0.5) * cell
    return (
        abs(height[r, c] - (z_top + ((xc - x) * sx + (yc - y) * sy))) <= band
        and not (blocked[r, c])
    )


@_jit
def own_score(
    pose: np.ndarray,
    height: np.ndarray,
    blocked: np.ndarray,
    half_seen: np.ndarray,
    view: np.ndarray,
    use_view: bool,
    grid: np.ndarray,
    band: float,
    reach: float,
    core: tuple,
    strips: tuple,
    consts: np.ndarray,
) -> float:
    """``instances_search.score_at`` of the candidate at ``pose`` ``(x, y, cos yaw, sin yaw,
    z_top, slope x, slope y)`` against its own top (``_own_top`` within ``reach`` metres of its
    centre, on the window that function reads): the top map its own top cells, the edge map
    ``(half_seen - own) * view``.

    ``grid``: the height map's origin ``(x, y)`` and cell; ``core``: the core's sample points
    ``(u, v)`` (footprint frame); ``strips``: the four strips' ``(u, v)``; ``consts``:
    ``MIN_VALID``, ``MIN_IN_VIEW``, a strip's least in-view count, ``FILL_WEIGHT``."""
    R, C = height.shape
    ox, oy, cell = grid[0], grid[1], grid[2]
    x, y, co, si = pose[0], pose[1], pose[2], pose[3]
    # the window ``_own_top`` marked own cells in
    r_lo, r_hi, c_lo, c_hi = _bounds(x, y, reach, grid, R, C)
    u, v = core
    t = val = seen = 0.0
    for k in range(len(u)):
        r, c = _cell(u[k] * co - v[k] * si + x, u[k] * si + v[k] * co + y, ox, oy, cell)
        if r < 0 or c < 0 or r >= R or c >= C:
            continue
        own = r_lo <= r < r_hi and c_lo <= c < c_hi
        if own and _own(height, blocked, r, c, pose, ox, oy, cell, band):
            t += 1.0
        if np.isfinite(height[r, c]):
            val += 1.0
        if not use_view or view[r, c]:
            seen += 1.0
    if not use_view:
        seen = float(len(u))
    if val < consts[0] * seen or seen / len(u) < consts[1]:
        return -np.inf
    sides = np.empty(4)
    n = 0
    for k in range(4):
        su, sv = strips[k]
        edge = in_view = 0.0
        for i in range(len(su)):
            r, c = _cell(su[i] * co - sv[i] * si + x, su[i] * si + sv[i] * co + y, ox, oy, cell)
            if r < 0 or c < 0 or r >= R or c >= C:
                continue
            if use_view and not view[r, c]:
                continue
            in_view += 1.0
            own = r_lo <= r < r_hi and c_lo <= c < c_hi
            own = own and _own(height, blocked, r, c, pose, ox, oy, cell, band)
            edge += half_seen[r, c] - (1.0 if own else 0.0)
        if not use_view:
            in_view = float(len(su))
        if in_view >= consts[2]:
            sides[n] = edge / in_view
            n += 1
    if n < 2:
        return -np.inf
    lowest = np.sort(sides[:n])
    return (lowest[0] + lowest[1]) / 2 - consts[3] * (1.0 - t / val)


@_jit
def free_fills(
    x: np.ndarray,
    y: np.ndarray,
    c: np.ndarray,
    s: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    grid: np.ndarray,
    free: np.ndarray,
    floor: float,
) -> np.ndarray:
    """``(K,)`` ``instances_search._free_fills``: the fraction of the core points ``(u, v)``
    of each of K poses (centres ``x, y``, yaw's ``c``osine and ``s``ine) on ``free`` cells;
    for a pose that cannot reach ``floor``, a value under it (its count stops there)."""
    R, C = free.shape
    ox, oy, cell = grid[0], grid[1], grid[2]
    out = np.empty(len(x))
    m = len(u)
    for k in range(len(x)):
        n = 0
        for i in range(m):
            px = u[i] * c[k] - v[i] * s[k] + x[k]
            py = u[i] * s[k] + v[i] * c[k] + y[k]
            r, col = _cell(px, py, ox, oy, cell)
            if 0 <= r < R and 0 <= col < C and free[r, col]:
                n += 1
            elif (n + m - 1 - i) / m < floor:  # even all the rest free would not do
                break
        out[k] = n / m
    return out


@_jit
def _inside_yaw(px, py, x, y, c, s, half_l, half_w) -> bool:
    """Whether ``(px, py)`` lies in the ``2 half_l x 2 half_w`` footprint centred on
    ``(x, y)`` whose length runs along ``(c, s)``."""
    dx, dy = px - x, py - y
    return abs(dx * c + dy * s) <= half_l and abs(dy * c - dx * s) <= half_w


@_jit
def _inside(xc: float, yc: float, pose: np.ndarray, half_l: float, half_w: float) -> bool:
    """Whether ``(xc, yc)`` lies in the footprint ``2 half_l x 2 half_w`` at ``pose``
    ``(x, y, cos yaw, sin yaw, ...)`` (``Candidate.contains``)."""
    return _inside_yaw(xc, yc, pose[0], pose[1], pose[2], pose[3], half_l, half_w)


@_jit
def _largest_under(mask: np.ndarray, core: np.ndarray):
    """The 4-connected region of ``mask`` holding the most ``core`` cells (of as many, the one
    whose first cell comes first row by row: the lowest of ``scipy.ndimage.label``'s labels,
    as ``np.bincount(...).argmax()`` picks it), or ``None`` where no region holds one. Only
    the regions under the core are flooded."""
    R, C = mask.shape
    seen = np.zeros((R, C), dtype=np.bool_)
    best = np.zeros((R, C), dtype=np.bool_)
    stack = np.empty(R * C, dtype=np.int64)
    members = np.empty(R * C, dtype=np.int64)
    best_count, best_first = 0, R * C
    for r0 in range(R):
        for c0 in range(C):
            if not core[r0, c0] or seen[r0, c0]:
                continue
            seen[r0, c0] = True
            stack[0] = r0 * C + c0
            top, n, count, first = 1, 0, 0, r0 * C + c0
            while top:
                top -= 1
                k = stack[top]
                members[n] = k
                n += 1
                first = min(first, k)
                r, c = divmod(k, C)
                count += core[r, c]
                for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                    rr, cc = r + dr, c + dc
                    if 0 <= rr < R and 0 <= cc < C and mask[rr, cc] and not seen[rr, cc]:
                        seen[rr, cc] = True
                        stack[top] = rr * C + cc
                        top += 1
            if count > best_count or (count == best_count and first < best_first):
                best_count, best_first = count, first
                best[:] = False
                for m in range(n):
                    r, c = divmod(members[m], C)
                    best[r, c] = True
    return best if best_count > 0 else None


@_jit
def fill_holes(mask: np.ndarray) -> np.ndarray:
    """``mask`` with the cells off it that no 4-connected path off it joins to the border
    added (``scipy.ndimage.binary_fill_holes``)."""
    R, C = mask.shape
    out = np.ones((R, C), dtype=np.bool_)
    stack = np.empty(R * C, dtype=np.int64)
    top = 0
    for r in range(R):
        for c in range(C):
            if (r == 0 or c == 0 or r == R - 1 or c == C - 1) and not mask[r, c] and out[r, c]:
                out[r, c] = False
                stack[top] = r * C + c
                top += 1
    while top:
        top -= 1
        r, c = divmod(stack[top], C)
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            rr, cc = r + dr, c + dc
            if 0 <= rr < R and 0 <= cc < C and not mask[rr, cc] and out[rr, cc]:
                out[rr, cc] = False
                stack[top] = rr * C + cc
                top += 1
    return out


@_jit
def _facing(
    height: np.ndarray,
    blocked: np.ndarray,
    r: int,
    c: int,
    di: int,
    dj: int,
    cells: int,
    pose: np.ndarray,
    grid: np.ndarray,
    band: float,
) -> bool:
    """Whether the edge of top cell ``(r, c)`` toward ``(di, dj)`` faces depth: of the
    ``cells`` cells beyond it that way, the first with depth is off the candidate's top (a
    dip, a drop, a rise, or a carton already claimed; ``_own``), not the top itself across
    a hole in it; with no depth within them, it faces depth where ``cells`` > 1 (a dropout
    or an invalid band that far says nothing against an edge). ``cells`` 1: the cell next
    to it has depth."""
    R, C = height.shape
    for k in range(1, cells + 1):
        rr, cc = r + k * di, c + k * dj
        if rr < 0 or cc < 0 or rr >= R or cc >= C:
            return False
        if np.isfinite(height[rr, cc]):
            return not _own(height, blocked, rr, cc, pose, grid[0], grid[1], grid[2], band)
    return cells > 1  # no depth that far: nothing says it is no edge


@_jit
def outline_points(
    pose: np.ndarray,
    height: np.ndarray,
    dips: np.ndarray,
    view: np.ndarray,
    use_view: bool,
    facing: int,
    grid: np.ndarray,
    window: np.ndarray,
    band: float,
    halves: np.ndarray,
) -> np.ndarray:
    """``(K, 2)`` ``instances_search.outline_points`` of the candidate at ``pose`` ``(x, y,
    cos yaw, sin yaw, z_top, slope x, slope y)`` on the cells ``window`` ``(r0, r1, c0, c1)``.

    ``grid``: the height map's origin ``(x, y)`` and cell; ``halves`` ``(2, 3)``: the half
    length and width of the footprint shrunk by ``CORE_MARGIN``, shrunk by
    ``OUTLINE_MAX_INSET`` and grown by ``OUTLINE_REACH``. ``facing``: 0, every edge; else
    only the edges of the top seen whose first cell with depth within ``facing`` cells
    beyond is off the top, or, ``facing`` > 1, that have none that far (``_facing``)."""
    ox, oy, cell = grid[0], grid[1], grid[2]
    r0, r1, c0, c1 = window[0], window[1], window[2], window[3]
    R, C = r1 - r0, c1 - c0
    win = np.zeros((R, C), dtype=np.bool_)
    for i in range(R):
        for j in range(C):
            r, c = r0 + i, c0 + j
            win[i, j] = _own(height, dips, r, c, pose, ox, oy, cell, band) and (
                not use_view or view[r, c]
            )
    core = np.zeros((R, C), dtype=np.bool_)
    for i in range(R):
        for j in range(C):
            xc, yc = ox + (c0 + j + 0.5) * cell, oy + (r0 + i + 0.5) * cell
            core[i, j] = win[i, j] and _inside(xc, yc, pose, halves[0, 0], halves[1, 0])
    own_region = _largest_under(win, core)
    if own_region is None:
        return np.zeros((0, 2))
    region = np.zeros((R, C), dtype=np.bool_)
    reach = np.zeros((R, C), dtype=np.bool_)
    for i in range(R):
        for j in range(C):
            r, c = r0 + i, c0 + j
            xc, yc = ox + (c + 0.5) * cell, oy + (r + 0.5) * cell
            # the top's holes (no depth) deeper inside than an edge's inset are top
            hole = not np.isfinite(height[r, c]) and (not use_view or view[r, c])
            hole = hole and _inside(xc, yc, pose, halves[0, 1], halves[1, 1])
            region[i, j] = own_region[i, j] or hole
            reach[i, j] = _inside(xc, yc, pose, halves[0, 2], halves[1, 2])
    region = fill_holes(region)
    pts = []
    for axis in range(2):  # neighbours along rows (y), then along columns (x)
        for step in (-1, 1):
            di, dj = (step, 0) if axis == 0 else (0, step)
            off = 0.5 * step * cell
            for i in range(R):
                for j in range(C):
                    ii, jj = i + di, j + dj
                    if ii < 0 or jj < 0 or ii >= R or jj >= C:  # the window's border
                        continue
                    if not (region[i, j] and not region[ii, jj] and reach[i, j]):
                        continue
                    if use_view and not view[r0 + ii, c0 + jj]:  # beyond, in view
                        continue
                    if facing > 0 and not (
                        own_region[i, j]
                        and _facing(height, dips, r0 + i, c0 + j, di, dj, facing, pose, grid, band)
                    ):
                        continue
                    xc, yc = ox + (c0 + j + 0.5) * cell, oy + (r0 + i + 0.5) * cell
                    if axis == 0:
                        pts.append((xc, yc + off))
                    else:
                        pts.append((xc + off, yc))
    out = np.empty((len(pts), 2))
    for k in range(len(pts)):
        out[k, 0], out[k, 1] = pts[k]
    return out


@_jit
def _top_plane(pose: np.ndarray, x, y, z, dip: float, max_slope: float) -> None:
    """In place, ``pose`` ``(x, y, yaw, z_top, slope x, slope y)`` with its top's plane fitted
    by least squares to the cells ``x, y, z``, then again on those within ``dip`` of the
    first fit; a slope over ``max_slope`` leaves the top level at the cells' median
    (``instances_search.refine``)."""
    n = len(z)
    keep = np.ones(n, dtype=np.bool_)
    for _ in range(2):
        k = 0
        sxx = sxy = syy = sx1 = sy1 = sxz = syz = sz = 0.0
        for i in range(n):
            if keep[i]:
                dx, dy = x[i] - pose[0], y[i] - pose[1]
                sxx += dx * dx
                sxy += dx * dy
                syy += dy * dy
                sx1 += dx
                sy1 += dy
                sxz += dx * z[i]
                syz += dy * z[i]
                sz += z[i]
                k += 1
        if k < 10:
            break
        a = np.array([[sxx, sxy, sx1], [sxy, syy, sy1], [sx1, sy1, float(k)]])
        ok, sol = _solve(a, np.array([sxz, syz, sz]))
        if not ok:  # the cells on one line: the least-squares solution of least norm
            dx = np.empty((k, 3))
            zk = np.empty(k)
            j = 0
            for i in range(n):
                if keep[i]:
                    dx[j, 0], dx[j, 1], dx[j, 2], zk[j] = x[i] - pose[0], y[i] - pose[1], 1.0, z[i]
                    j += 1
            sol = np.linalg.lstsq(dx, zk)[0]
        if np.hypot(sol[0], sol[1]) > max_slope:
            pose[3], pose[4], pose[5] = np.median(z), 0.0, 0.0
            return
        pose[3], pose[4], pose[5] = sol[2], sol[0], sol[1]
        for i in range(n):
            top = pose[3] + ((x[i] - pose[0]) * pose[4] + (y[i] - pose[1]) * pose[5])
            keep[i] = abs(z[i] - top) <= dip


@_jit
def _edge_yaw(pose, gx, gy, grid, half_l, half_w, band) -> float:
    """The yaw of the edges around the footprint at ``pose`` (``instances_search.refine``):
    the fourfold mean direction of the height gradients ``gx, gy`` on the band ``band`` either
    side of its sides that point into it, weighted by their squared magnitude; the
    equivalent nearest its yaw modulo 90 degrees."""
    R, C = gx.shape
    ox, oy, cell = grid[0], grid[1], grid[2]
    x, y, yaw = pose[0], pose[1], pose[2]
    c, s = np.cos(yaw), np.sin(yaw)
    r0, r1, c0, c1 = _bounds(x, y, np.hypot(2 * half_l, 2 * half_w) / 2 + band, grid, R, C)
    ws = sin4 = cos4 = 0.0
    for r in range(r0, r1):
        yc = oy + (r + 0.5) * cell
        for q in range(c0, c1):
            xc = ox + (q + 0.5) * cell
            if not _inside_yaw(xc, yc, x, y, c, s, half_l + band, half_w + band):
                continue
            if _inside_yaw(xc, yc, x, y, c, s, half_l - band, half_w - band):
                continue
            ex, ey = gx[r, q], gy[r, q]
            if not ex * (x - xc) + ey * (y - yc) > 0:
                continue
            w = ex * ex + ey * ey
            theta = np.arctan2(ey, ex)
            ws += w
            sin4 += w * np.sin(4 * theta)
            cos4 += w * np.cos(4 * theta)
    if ws <= 0:
        return yaw
    phi = 0.25 * np.arctan2(sin4, cos4)
    return yaw + ((phi - yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4)


@_jit
def refine(
    pose: np.ndarray,
    x_all: np.ndarray,
    y_all: np.ndarray,
    z_all: np.ndarray,
    flat: np.ndarray,
    bounds: np.ndarray,
    claimed: np.ndarray,
    use_claimed: bool,
    gx: np.ndarray,
    gy: np.ndarray,
    grid: np.ndarray,
    consts: np.ndarray,
    rounds: int,
    cut: bool,
    fixed_yaw: bool,
) -> np.ndarray:
    """``instances_search.refine``'s rounds on the top cells near the candidate at ``pose``
    ``(x, y, yaw, z_top, slope x, slope y)``: the refined pose. The top cells (``TopCells``:
    centres ``x_all, y_all``, heights ``z_all``, flat indices ``flat`` on the map) looked at
    are those of ``[bounds[0], bounds[1])`` within ``consts[7]`` of its centre, less the
    ``claimed`` ones (a flat mask of the map; ``use_claimed`` false: none).

    ``consts``: the footprint's half length and width, ``OWN_MARGIN``, ``DIP``, the largest
    slope (``support.MAX_TILT_DEG``), ``EDGE_BAND``, ``REFINE_YAW`` (radians), the reach."""
    reach = consts[7]
    pick = np.empty(bounds[1] - bounds[0], dtype=np.int64)
    n = 0
    for i in range(bounds[0], bounds[1]):
        if np.hypot(x_all[i] - pose[0], y_all[i] - pose[1]) <= reach:
            if not (use_claimed and claimed[flat[i]]):
                pick[n] = i
                n += 1
    x, y, z = x_all[pick[:n]], y_all[pick[:n]], z_all[pick[:n]]
    half_l, half_w, margin, dip = consts[0], consts[1], consts[2], consts[3]
    max_slope, band, lim = consts[4], consts[5], consts[6]
    pose = pose.copy()
    yaw0 = pose[2]
    inside = np.zeros(n, dtype=np.bool_)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    for i in range(n):
        inside[i] = _inside_yaw(x[i], y[i], pose[0], pose[1], c, s, half_l, half_w)
    if inside.sum() < 10:
        return pose
    pose[3] = np.median(z[inside])
    _top_plane(pose, x[inside], y[inside], z[inside], dip, max_slope)
    for _ in range(rounds):
        before = pose.copy()
        c, s = np.cos(pose[2]), np.sin(pose[2])
        k = 0
        mx = my = 0.0
        for i in range(n):
            top = pose[3] + ((x[i] - pose[0]) * pose[4] + (y[i] - pose[1]) * pose[5])
            near = _inside_yaw(x[i], y[i], pose[0], pose[1], c, s, half_l + margin, half_w + margin)
            inside[i] = near and abs(z[i] - top) <= dip
            if inside[i]:
                mx += x[i]
                my += y[i]
                k += 1
        if k < 10:
            return pose
        if not cut:
            pose[0], pose[1] = mx / k, my / k
        _top_plane(pose, x[inside], y[inside], z[inside], dip, max_slope)
        if not fixed_yaw:  # (the region's own yaw: the edges' gradients would only blur it)
            yaw = _edge_yaw(pose, gx, gy, grid, half_l, half_w, band)
            pose[2] = min(max(yaw, yaw0 - lim), yaw0 + lim)
        if (pose == before).all():  # a fixed point: a round is a function of the pose alone
            break
    return pose


@_jit
def yaw_counts(x: np.ndarray, y: np.ndarray, c: np.ndarray, s: np.ndarray, half_l, half_w):
    """``(K,)`` for each of K yaws (cosines ``c``, sines ``s``), how many of the points
    ``x, y`` the ``2 half_l x 2 half_w`` footprint centred on the origin holds."""
    out = np.zeros(len(c), dtype=np.int64)
    for k in range(len(c)):
        n = 0
        for i in range(len(x)):
            u, v = x[i] * c[k] + y[i] * s[k], y[i] * c[k] - x[i] * s[k]
            if abs(u) <= half_l and abs(v) <= half_w:
                n += 1
        out[k] = n
    return out


@_jit
def carton_points(
    pts: np.ndarray, idx: np.ndarray, pose: np.ndarray, halves: np.ndarray, z_min: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of the support-frame points ``pts[idx]`` (``(N, 3)``), those of a carton at ``pose``
    ``(x, y, cos yaw, sin yaw)`` (``boxes.find_cartons``): in its footprint grown by
    ``halves[:, 0]``' margin (half length, half width), those of them higher than ``z_min``,
    and those of these in its footprint within ``halves[:, 1]``; each as indices into
    ``pts``, in ``idx``'s order."""
    claim = np.empty(len(idx), dtype=np.int64)
    near = np.empty(len(idx), dtype=np.int64)
    inside = np.empty(len(idx), dtype=np.int64)
    a = b = k = 0
    x, y, c, s = pose[0], pose[1], pose[2], pose[3]
    for i in idx:
        if not _inside_yaw(pts[i, 0], pts[i, 1], x, y, c, s, halves[0, 0], halves[1, 0]):
            continue
        claim[a] = i
        a += 1
        if not pts[i, 2] > z_min:
            continue
        near[b] = i
        b += 1
        if _inside_yaw(pts[i, 0], pts[i, 1], x, y, c, s, halves[0, 1], halves[1, 1]):
            inside[k] = i
            k += 1
    return claim[:a], near[:b], inside[:k]


@_jit
def _grid_keys(pts: np.ndarray, h: float, lo: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """The flat index of each point's cell on the grid of ``h`` cells from corner ``lo``
    (``dims`` cells along x, y, z)."""
    out = np.empty(len(pts), dtype=np.int64)
    for i in range(len(pts)):
        ix = np.int64(np.floor((pts[i, 0] - lo[0]) / h))
        iy = np.int64(np.floor((pts[i, 1] - lo[1]) / h))
        iz = np.int64(np.floor((pts[i, 2] - lo[2]) / h))
        out[i] = ix + dims[0] * (iy + dims[1] * iz)
    return out


@_jit
def nearest_within(pts: np.ndarray, queries: np.ndarray, r: float) -> np.ndarray:
    """``(M,)`` for each of ``queries`` ``(M, 3)``, the distance to its nearest of ``pts``
    ``(N, 3)`` where one lies within ``r`` (inclusive), ``inf`` where none does (as
    ``scipy.spatial.cKDTree(pts).query(queries, distance_upper_bound=r)`` gives it, the
    distance summed over x, y, z in that order), by a grid of ``r`` cells over ``pts``
    (~3x faster here than building a k-d tree and querying it)."""
    out = np.full(len(queries), np.inf)
    if len(pts) == 0 or len(queries) == 0:
        return out
    lo, span = np.empty(3), np.empty(3)
    for k in range(3):
        lo[k] = pts[:, k].min()
        span[k] = pts[:, k].max() - lo[k]
    # cells ``r`` wide (all within ``r`` lie in the 27 cells about a query's), wider where
    # that would make over 2**22 cells
    h = max(r, (np.prod(span + r) / 2.0**22) ** (1 / 3))
    dims = np.empty(3, dtype=np.int64)
    for k in range(3):
        dims[k] = np.int64(np.floor(span[k] / h)) + 1
    keys = _grid_keys(pts, h, lo, dims)
    # the points sorted by cell (a counting sort): cell k's are order[start[k]:start[k + 1]]
    start = np.zeros(dims[0] * dims[1] * dims[2] + 1, dtype=np.int64)
    for k in keys:
        start[k + 1] += 1
    for k in range(1, len(start)):
        start[k] += start[k - 1]
    fill = start[:-1].copy()
    order = np.empty(len(pts), dtype=np.int64)
    for i in range(len(pts)):
        order[fill[keys[i]]] = i
        fill[keys[i]] += 1
    for q in range(len(queries)):
        qx, qy, qz = queries[q, 0], queries[q, 1], queries[q, 2]
        cx = np.int64(np.floor((qx - lo[0]) / h))
        cy = np.int64(np.floor((qy - lo[1]) / h))
        cz = np.int64(np.floor((qz - lo[2]) / h))
        best = np.inf
        for iz in range(max(cz - 1, 0), min(cz + 2, dims[2])):
            for iy in range(max(cy - 1, 0), min(cy + 2, dims[1])):
                row = dims[0] * (iy + dims[1] * iz)
                x0, x1 = max(cx - 1, 0), min(cx + 2, dims[0])
                if x0 >= x1:
                    continue
                for j in range(start[row + x0], start[row + x1]):
                    p = order[j]
                    dx, dy, dz = qx - pts[p, 0], qy - pts[p, 1], qz - pts[p, 2]
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 < best:
                        best = d2
        if np.sqrt(best) <= r:
            out[q] = np.sqrt(best)
    return out


@_jit
def pool(m: np.ndarray, k: int) -> np.ndarray:
    """``m`` ``(R, C)`` float32 averaged over ``k x k`` blocks (padded with zeros to whole
    blocks): the sum of each block, then divided by ``k * k`` (on the coarse maps' multiples
    of 1/2, exact in any order)."""
    R, C = m.shape
    out = np.zeros(((R + k - 1) // k, (C + k - 1) // k), dtype=np.float32)
    for i in range(R):
        for j in range(C):
            out[i // k, j // k] += m[i, j]
    n = np.float32(k * k)
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[i, j] /= n
    return out


@_jit
def overlapping(
    a: np.ndarray, x: np.ndarray, y: np.ndarray, cb: np.ndarray, sb: np.ndarray, hb: np.ndarray
) -> np.ndarray:
    """``(K,)`` bool: which of K rectangles (centres ``x, y``, their yaws' cosines ``cb`` and
    sines ``sb``, half sides ``hb`` ``(K, 2)``) overlap the rectangle ``a`` ``(x, y, cos yaw,
    sin yaw, half length, half width)``: the separating axis test
    (``instances_search.overlapping``)."""
    cx, cy, ca, sa, ha0, ha1 = a[0], a[1], a[2], a[3], a[4], a[5]
    out = np.empty(len(x), dtype=np.bool_)
    axes = np.empty((4, 2))
    axes[0, 0], axes[0, 1], axes[1, 0], axes[1, 1] = ca, sa, -sa, ca
    for i in range(len(x)):
        axes[2, 0], axes[2, 1], axes[3, 0], axes[3, 1] = cb[i], sb[i], -sb[i], cb[i]
        dx, dy = x[i] - cx, y[i] - cy
        sep = False
        for k in range(4):
            e0, e1 = axes[k, 0], axes[k, 1]
            reach = ha0 * abs(ca * e0 + sa * e1) + ha1 * abs(-sa * e0 + ca * e1)
            reach = reach + hb[i, 0] * abs(cb[i] * e0 + sb[i] * e1)
            reach = reach + hb[i, 1] * abs(-sb[i] * e0 + cb[i] * e1)
            if abs(dx * e0 + dy * e1) > reach:
                sep = True
                break
        out[i] = not sep
    return out


@_jit
def _solve(a: np.ndarray, b: np.ndarray) -> tuple[bool, np.ndarray]:
    """``a x = b`` for a square ``a`` by Gaussian elimination with partial pivoting (as
    LAPACK's ``gesv``); ``False`` where a pivot is exactly 0 (singular)."""
    n = len(b)
    m = np.empty((n, n + 1))
    m[:, :n], m[:, n] = a, b
    for k in range(n):
        p = k + np.argmax(np.abs(m[k:, k]))
        if m[p, k] == 0.0:
            return False, np.zeros(n)
        if p != k:
            for j in range(n + 1):
                m[k, j], m[p, j] = m[p, j], m[k, j]
        for i in range(k + 1, n):
            f = m[i, k] / m[k, k]
            for j in range(k, n + 1):
                m[i, j] -= f * m[k, j]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        t = m[i, n]
        for j in range(i + 1, n):
            t -= m[i, j] * x[j]
        x[i] = t / m[i, i]
    return True, x


@_jit
def _least_squares(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The ``x`` minimising ``|J x - r|``: the normal equations (a rank-deficient ``J``: the
    solution of least norm)."""
    ok, x = _solve(J.T @ J, J.T @ r)
    return x if ok else np.linalg.lstsq(J, r)[0]


@_jit
def outline_fit(
    q: np.ndarray, start: np.ndarray, consts: np.ndarray, rounds: int
) -> tuple[bool, np.ndarray, bool]:
    """``instances_search._fit_outline``'s Gauss-Newton rounds: ``(x, y, yaw, end inset, side
    inset)`` fitted to the outline points ``q`` ``(K, 2)`` from ``start`` ``(x, y, yaw)``,
    and whether the two insets were measured apart; ``False`` first where fewer than three
    sides hold enough points (no fit).

    ``consts``: the footprint's half length and width, ``OUTLINE_CORNER``,
    ``OUTLINE_OUTLIER``, ``OUTLINE_MIN_POINTS``, ``OUTLINE_APART`` times the footprint's
    width and length in cells."""
    hl, hw, corner_d, outlier = consts[0], consts[1], consts[2], consts[3]
    min_points, apart_w, apart_l = consts[4], consts[5], consts[6]
    n = len(q)
    p = np.zeros(5)
    p[:3] = start
    keep = np.ones(n, dtype=np.bool_)
    apart = False
    u, v, r = np.empty(n), np.empty(n), np.empty(n)
    on_u, use = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
    for it in range(rounds):
        c, s = np.cos(p[2]), np.sin(p[2])
        a, b = hl - p[3], hw - p[4]
        counts = np.zeros(4, dtype=np.int64)  # the ends (u > 0, u < 0), the sides (v ...)
        for i in range(n):
            dx, dy = q[i, 0] - p[0], q[i, 1] - p[1]
            u[i], v[i] = dx * c + dy * s, dx * -s + dy * c
            ru, rv = abs(u[i]) - a, abs(v[i]) - b
            on_u[i] = abs(ru) < abs(rv)  # on an end (a side across the length)
            r[i] = ru if on_u[i] else rv
            if it >= 2:
                keep[i] = abs(r[i]) <= outlier
            corner = abs(u[i]) > a - corner_d and abs(v[i]) > b - corner_d
            use[i] = keep[i] and not corner
            if use[i]:
                if on_u[i]:
                    counts[0 if u[i] > 0 else 1] += u[i] != 0
                else:
                    counts[2 if v[i] > 0 else 3] += v[i] != 0
        if (counts >= min_points).sum() < 3:
            return False, p, apart
        # both ends and both sides seen along a good part of them: their insets are
        # measured apart
        apart = counts[0] >= apart_w and counts[1] >= apart_w
        apart = apart and counts[2] >= apart_l and counts[3] >= apart_l
        m = use.sum()
        k = 5 if apart else 4
        J = np.zeros((m, k))
        rhs = np.empty(m)
        j = 0
        for i in range(n):
            if not use[i]:
                continue
            su, sv = np.sign(u[i]), np.sign(v[i])
            if on_u[i]:
                J[j, 0], J[j, 1], J[j, 2], J[j, 3] = -su * c, -su * s, su * v[i], 1.0
            else:
                J[j, 0], J[j, 1], J[j, 2] = sv * s, -sv * c, -sv * u[i]
                J[j, 4 if apart else 3] = 1.0
            rhs[j] = -r[i]
            j += 1
        step = np.zeros(5)
        if apart:
            step[:] = _least_squares(J, rhs)
        else:  # one inset for all
            p[3] = p[4] = 0.5 * (p[3] + p[4])
            step[:4] = _least_squares(J, rhs)
            step[4] = step[3]
        p += step
        if it >= 2 and np.abs(step[:3]).max() < 1e-4:
            break
    return True, p, apart


@_jit
def plane_mixture(
    r: np.ndarray, sigma: float, half: float, min_share: float, min_sigma: float, rounds: int
) -> tuple[bool, float, float]:
    """``support._plane_mixture``'s expectation-maximisation: ``(ok, sigma, mean)`` of the
    normal part of a normal plus uniform (over ``[-half, half]``) mixture fitted to the
    distances ``r`` from ``sigma``; not ok where the normal part's share falls under
    ``min_share``; its sigma kept over ``min_sigma``."""
    n = len(r)
    mean, share = 0.0, 0.5
    w = np.empty(n)
    uniform = 1.0 / (2 * half)
    for _ in range(rounds):
        norm = share / (sigma * np.sqrt(2 * np.pi))
        total = wr = 0.0
        for i in range(n):
            t = (r[i] - mean) / sigma
            g = norm * np.exp(-0.5 * t * t)
            w[i] = g / (g + (1.0 - share) * uniform)
            total += w[i]
            wr += w[i] * r[i]
        share = total / n
        if share < min_share:
            return False, sigma, mean
        mean = wr / total
        var = 0.0
        for i in range(n):
            d = r[i] - mean
            var += w[i] * d * d
        sigma = max(np.sqrt(var / total), min_sigma)
    return True, sigma, mean


@_jit
def side_cover(
    q: np.ndarray,
    pose: np.ndarray,
    halves: np.ndarray,
    grid: np.ndarray,
    view: np.ndarray,
    use_view: bool,
    consts: np.ndarray,
) -> np.ndarray:
    """``(4, 2)`` ``instances_search.side_cover`` of the footprint at ``pose`` ``(x, y, cos
    yaw, sin yaw)``, half length and width ``halves``: for each side (both ends, then both
    sides) its cover and inset, NaN for a side out of view. ``consts``: ``OUTLINE_CORNER``,
    ``OUTLINE_REACH``, ``OUTLINE_MAX_INSET``, ``OUTLINE_OUTLIER``, ``SIDE_IN_VIEW``."""
    corner, reach, max_inset, outlier, side_in_view = (
        consts[0],
        consts[1],
        consts[2],
        consts[3],
        consts[4],
    )
    x, y, c, s = pose[0], pose[1], pose[2], pose[3]
    ox, oy, step = grid[0], grid[1], grid[2]
    R, C = view.shape
    n = len(q)
    u, v = np.empty(n), np.empty(n)
    for i in range(n):
        dx, dy = q[i, 0] - x, q[i, 1] - y
        u[i], v[i] = dx * c + dy * s, dx * -s + dy * c
    hl, hw = halves[0], halves[1]
    out = np.full((4, 2), np.nan)
    inside = np.empty(n)
    for side in range(4):
        end = side < 2  # an end: across is u, along v
        half = hw if end else hl
        off = (hl if end else hw) * (1.0 if side % 2 == 0 else -1.0)
        t = np.arange(-half + corner, half - corner, step) + step / 2
        seen = np.ones(len(t), dtype=np.bool_)
        if use_view:
            for k in range(len(t)):
                uu, vv = (off, t[k]) if end else (t[k], off)
                px, py = uu * c + vv * -s + x, uu * s + vv * c + y
                r, col = _cell(px, py, ox, oy, step)
                seen[k] = 0 <= r < R and 0 <= col < C and view[r, col]
        n_seen = seen.sum()
        if n_seen * step < side_in_view:
            continue
        sign = 1.0 if off > 0 else -1.0
        m = 0
        for i in range(n):
            across, along = (u[i], v[i]) if end else (v[i], u[i])
            d = sign * (off - across)  # how far inside the side
            if -reach <= d <= max_inset and abs(along) < half - corner:
                inside[m] = d
                m += 1
        if m == 0:
            out[side, 0], out[side, 1] = 0.0, 0.0
            continue
        line = np.median(inside[:m])
        hit = np.zeros(len(t), dtype=np.bool_)
        for i in range(n):
            across, along = (u[i], v[i]) if end else (v[i], u[i])
            d = sign * (off - across)
            if not (-reach <= d <= max_inset and abs(along) < half - corner):
                continue
            if abs(d - line) <= outlier:
                b = np.int64(np.floor((along + half - corner) / step))
                if 0 <= b < len(t):
                    hit[b] = True
        k_seen = 0
        for b in range(len(t)):
            if hit[b] and seen[b]:
                k_seen += 1
        out[side, 0], out[side, 1] = k_seen / n_seen, line
    return out


@_jit
def coarse_maxima(
    maps: np.ndarray,
    rows: int,
    cols: int,
    c: float,
    s: float,
    off_i: float,
    off_j: float,
    pad: int,
    ats: np.ndarray,
    use_view: bool,
    cores: np.ndarray,
    sides: np.ndarray,
    areas: np.ndarray,
    consts: np.ndarray,
    nms: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``footprints.coarse_candidates`` at one yaw: the maps (valid, then per template its
    top, edge and, ``use_view``, view maps) turned (``turned_integrals``), and for each
    footprint ``j`` (its top map ``maps[ats[j]]``, its ``score_map`` geometry ``cores[j]``,
    ``sides[j]``, ``areas[j]``, ``consts[j]``) the local maxima of its score over the floor
    (``peaks``, windows ``nms[j]`` wide): their scores, rows, columns (on the turned grid)
    and ``j``, footprint after footprint."""
    integral = turned_integrals(maps, rows, cols, c, s, off_i, off_j, pad)
    score = [np.float32(0.0) for _ in range(0)]  # (typed empty lists)
    rr = [0 for _ in range(0)]
    cc = [0 for _ in range(0)]
    which = [0 for _ in range(0)]
    for j in range(len(ats)):
        a = ats[j]
        Ii = integral[a + 2] if use_view else integral[a]
        m = score_map(
            integral[a],
            integral[0],
            integral[a + 1],
            Ii,
            use_view,
            pad,
            rows,
            cols,
            cores[j],
            sides[j],
            areas[j],
            consts[j],
        )
        r, q = peaks(m, nms[j], consts[j][4])
        for k in range(len(r)):
            score.append(m[r[k], q[k]])
            rr.append(r[k])
            cc.append(q[k])
            which.append(j)
    return (
        np.array(score, dtype=np.float32),
        np.array(rr, dtype=np.int64),
        np.array(cc, dtype=np.int64),
        np.array(which, dtype=np.int64),
    )
