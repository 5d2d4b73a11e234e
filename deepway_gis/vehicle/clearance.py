"""The drivable sub-cells at a few clearances, without a distance transform (issue 17's speed).

``turns.drivable_areas`` keeps a sub-cell when its centre is at least ``c`` (sub-cells) from
every cell of the rows grown by one cell (a 3 x 3 dilation), measured exactly (Euclidean
between cell centres, as OpenCV's ``DIST_MASK_PRECISE`` gives it in float32). Only the
comparison with a few thresholds is ever used, so this computes it directly:

- the distance of two cells is sqrt(n) for an integer n = dx^2 + dy^2, and the float32 value
  ``gap >= c`` compares with is monotone in n: the test is n >= n0 for one integer n0
  (``threshold``, found with the same float32 arithmetic);
- n < n0 for some grown cell is the separable form of the exact transform, with the 3 x 3
  growth folded in (a grown cell is at max(|dx| - 1, 0), max(|dy| - 1, 0) from a row cell):
  ``g`` (per column, the rows to the nearest row cell less one, clipped at 0, capped just
  past the largest radius) in two sweeps down and up, then per row each column x' blocks the
  cells within isqrt(n0 - 1 - g(x')^2) + 1 of it, which two sweeps over the row resolve;
- the columns come in blocks of equal columns (a source px spans several sub-cells: on the
  sample field 1,060 blocks for 5,856 columns), whose columns share g, so both sweeps run on
  the blocks and each row is written a block at a time.

Two bytes a row and block of columns (``g``) and the outputs; no per-cell Python.
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import njit

# radius (sub-cells) past which ``turns`` keeps its distance transform (float32 squares of the
# distances stop being exact integers far beyond it; a clearance of 2,000 sub-cells is
# tens of metres)
MAX_RADIUS = 2000


def threshold(value: float, below: bool) -> int:
    """The integer n0 with ``sqrt32(n) >= value`` exactly when n >= n0 (``below`` False: the
    drivable test ``gap >= value``), or the largest n1 with ``sqrt32(n) <= value`` (``below``
    True: the headland test ``gap <= value``, -1 when none); sqrt32 is the float32 square
    root of the float32 n, as the exact distance transform gives it, compared as numpy
    compares a float32 array with ``value``."""
    v = float(value)
    if not np.isfinite(v):
        raise ValueError(f"clearance of {value} sub-cells")
    if v <= 0:
        return 0 if not below else (0 if v == 0 else -1)
    sq = v * v
    cand = np.arange(max(0, math.floor(sq) - 4), math.ceil(sq) + 6, dtype=np.int64)
    gap = np.sqrt(cand.astype(np.float32))
    if below:
        ok = cand[gap <= value]
        return int(ok[-1]) if len(ok) else -1
    ok = cand[gap >= value]
    return int(ok[0])


def half_widths(blocked_below: int, cap: int) -> np.ndarray:
    """(cap + 1,) int32: for a vertical distance g (0..cap), the largest |dx| with
    dx^2 + g^2 < blocked_below (-1: none)."""
    g = np.arange(cap + 1, dtype=np.int64)
    rest = blocked_below - 1 - g * g
    out = np.full(cap + 1, -1, np.int32)
    ok = rest >= 0
    out[ok] = [math.isqrt(int(r)) for r in rest[ok]]  # at most MAX_RADIUS + 3 entries
    return out


@njit
def _column_changes(rows, valid, has_valid):
    """(W,) bool: column x differs from column x - 1 in ``rows`` (or ``valid``); x = 0 False."""
    h, w = rows.shape
    ch = np.zeros(w, np.bool_)
    for y in range(h):
        for x in range(1, w):
            ch[x] = ch[x] | (rows[y, x] != rows[y, x - 1])
        if has_valid:
            for x in range(1, w):
                ch[x] = ch[x] | (valid[y, x] != valid[y, x - 1])
    return ch


@njit
def _free_cells(rows, valid, has_valid, starts, tables, has_head, plain, out):
    """out[k] = ~rows & (valid | near the rows by the head table) & ~(near the rows by
    tables[k]) for k < K (out.shape[0]), or with ``plain[k]`` ~rows & ~(near the rows by
    tables[k]), mapped or not; tables[K] is the head table when has_head.

    starts: the first column of each block of equal columns (of ``rows`` and ``valid``), which
    share g: per block, the rows to the nearest row cell (capped at cap), down the grid, then
    up it row by row, each row then resolved at once on its blocks (the grown rows' distance
    is g - 1, clipped at 0, and |dx| - 1 across): cell x is near when some block's column x'
    has |x - x'| <= table[g] + 1, that is x <= the farthest reach right of the blocks to its
    left (its own included), or x >= the farthest reach left of those to its right."""
    h, w = rows.shape
    nb = len(starts)
    ends = np.empty(nb, np.int64)  # exclusive
    ends[:-1] = starts[1:]
    ends[-1] = w
    n_out = out.shape[0]
    n_tab = n_out + (1 if has_head else 0)
    cap = tables.shape[1] - 1
    g = np.empty((h, nb), np.uint16)
    run = np.empty(nb, np.int64)
    run[:] = cap
    for y in range(h):
        for i in range(nb):
            r = 0 if rows[y, starts[i]] else min(run[i] + 1, cap)
            run[i] = r
            g[y, i] = r
    run[:] = cap
    gy = np.empty(nb, np.int64)
    pre = np.empty((n_tab, nb), np.int64)  # near: [starts, pre] and [suf, ends)
    suf = np.empty((n_tab, nb), np.int64)
    for y in range(h - 1, -1, -1):
        for i in range(nb):
            v = np.int64(g[y, i])
            r = 0 if v == 0 else min(run[i] + 1, cap)
            run[i] = r
            m = min(v, r)
            gy[i] = m - 1 if m > 0 else 0
        for k in range(n_tab):
            reach = -1
            for i in range(nb):
                hw = tables[k, gy[i]]
                if hw >= 0 and ends[i] + hw > reach:
                    reach = ends[i] + hw
                pre[k, i] = min(reach, ends[i] - 1)
            reach = w
            for i in range(nb - 1, -1, -1):
                hw = tables[k, gy[i]]
                if hw >= 0 and starts[i] - 1 - hw < reach:
                    reach = starts[i] - 1 - hw
                suf[k, i] = max(reach, starts[i])
        for i in range(nb):
            a, b = starts[i], ends[i]
            if rows[y, a]:
                for k in range(n_out):
                    out[k, y, a:b] = False
                continue
            mapped = valid[y, a] if has_valid else True
            for k in range(n_out):
                out[k, y, a:b] = mapped or plain[k]
                if not mapped and has_head and not plain[k]:  # unmapped, but near the rows by the headland
                    out[k, y, a : pre[n_out, i] + 1] = True
                    out[k, y, suf[n_out, i] : b] = True
                out[k, y, a : pre[k, i] + 1] = False
                out[k, y, suf[k, i] : b] = False


def free_cells(rows: np.ndarray, clearances: list[float], valid: np.ndarray | None = None,
               headland: float = 0.0, anywhere=()) -> np.ndarray | None:
    """(K, H, W) bool: ``~rows & valid' & (gap >= clearances[k])`` where gap is the exact
    distance (sub-cells) of a cell's centre to the nearest cell of ``rows`` grown by one cell,
    and valid' = valid | (gap <= headland) when headland > 0 (valid None: all mapped); then,
    for each clearance of ``anywhere``, ``~rows & (gap >= c)``, mapped or not.
    None when a radius exceeds MAX_RADIUS, or for no or more than 7 clearances in all (the
    caller measures the distance itself)."""
    rows = np.ascontiguousarray(rows, dtype=bool)
    clearances = list(clearances) + list(anywhere)
    if not clearances or len(clearances) > 7:  # one bit per threshold and the headland's in a byte
        return None
    blocked = [threshold(c, below=False) for c in clearances]
    plain = np.array([k >= len(clearances) - len(anywhere) for k in range(len(clearances))], np.bool_)
    head = threshold(headland, below=True) + 1 if headland > 0 and valid is not None else 0
    radius = math.isqrt(max(blocked + [head, 1]))
    if radius > MAX_RADIUS:
        return None
    cap = radius + 2
    tables = np.stack([half_widths(b, cap) for b in blocked + ([head] if head > 0 else [])])
    has_valid = valid is not None
    valid_a = np.ascontiguousarray(valid, dtype=bool) if has_valid else np.ones((1, 1), bool)
    out = np.empty((len(blocked),) + rows.shape, bool)
    # blocks of equal columns (a source px spans several sub-cells)
    starts = np.concatenate([[0], np.flatnonzero(_column_changes(rows, valid_a, has_valid))]).astype(np.int64)
    _free_cells(rows, valid_a, has_valid, starts, tables, head > 0, plain, out)
    return out
