"""The compiled part of ``rows.gaps``: its row-tip test (imported when a gap is judged, so
that planning a field without candidate bridges loads no kernel)."""

from __future__ import annotations

import numpy as np

from ..jit import njit


@njit
def tip_kernel(occ, ax, ay, cy, cx, ux, uy, band, behind_share, disc):  # pragma: no cover
    """``gaps._is_tip`` for a place (cy, cx) inside the disc's window round (ax, ay): the row
    px of ``occ`` in the disc (and the place's own px) 8-connected to the place, flooded; of
    those within ``band`` px across u = (ux, uy), whether at most ``behind_share`` lie more
    than 1.5 px behind the place along u. The same arithmetic as the numpy test, px by px.
    Returns 1 (a tip), 0 (not), or -1 when a px of the place lies outside the window (or
    there is none): the numpy test decides then."""
    h, w = occ.shape
    r = (disc.shape[0] - 1) // 2
    iy, ix = int(ay), int(ax)
    wa, wb, va, vb = max(iy - r, 0), min(iy + r + 1, h), max(ix - r, 0), min(ix + r + 1, w)
    hh, ww = wb - wa, vb - va
    if len(cy) == 0:
        return -1
    for i in range(len(cy)):
        if cy[i] < wa or cy[i] >= wb or cx[i] < va or cx[i] >= vb:
            return -1
    state = np.zeros((hh, ww), np.uint8)  # 1: a row px in the disc, 2: reached
    for y in range(hh):
        for x in range(ww):
            if occ[wa + y, va + x] and disc[wa - iy + r + y, va - ix + r + x]:
                state[y, x] = 1
    stack = np.empty(hh * ww, np.int64)
    n = 0
    for i in range(len(cy)):
        y, x = cy[i] - wa, cx[i] - va
        if state[y, x] != 2:
            state[y, x] = 2
            stack[n] = y * ww + x
            n += 1
    total = 0
    behind = 0
    while n > 0:
        n -= 1
        k = stack[n]
        y, x = k // ww, k % ww
        dx = (x + va) - ax
        dy = (y + wa) - ay
        if abs(-dx * uy + dy * ux) <= band:
            total += 1
            if dx * ux + dy * uy < -1.5:
                behind += 1
        for yy in range(max(y - 1, 0), min(y + 2, hh)):
            for xx in range(max(x - 1, 0), min(x + 2, ww)):
                if state[yy, xx] == 1:
                    state[yy, xx] = 2
                    stack[n] = yy * ww + xx
                    n += 1
    return 1 if behind <= behind_share * total else 0
