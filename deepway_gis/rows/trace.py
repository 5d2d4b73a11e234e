"""Breadth-first tracing of pixel pieces (compiled): each pixel's hop count from one end of
its piece, which orders a corridor's centre-line pixels (``order.corridors``) and a bent row's
pixels along it (``rows.rowmap``)."""

from __future__ import annotations

import numpy as np

from ..jit import njit


@njit
def trace_pieces(ids, reach):  # pragma: no cover - compiled
    """Pieces of pixels sharing an id (> 0), pixels up to ``reach`` px apart (Chebyshev)
    being neighbours, and each pixel's hop count from one end of its piece (breadth-first
    twice: the pixel farthest from a seed is an end; a hop spans up to ``reach`` px).

    Returns (piece (H, W) int32, 0 = none; hops (H, W) int32)."""
    h, w = ids.shape
    piece = np.zeros((h, w), np.int32)
    hops = np.full((h, w), -1, np.int32)
    queue = np.empty(h * w, np.int64)
    mark = np.zeros((h, w), np.int32)  # BFS generation that last visited a pixel
    gen = 0
    n_piece = 0
    for sy in range(h):
        for sx in range(w):
            if ids[sy, sx] == 0 or piece[sy, sx] != 0:
                continue
            n_piece += 1
            target = ids[sy, sx]
            start = sy * w + sx
            for rnd in range(2):
                gen += 1
                head, tail = 0, 1
                queue[0] = start
                mark[start // w, start % w] = gen
                if rnd == 1:
                    hops[start // w, start % w] = 0
                last = start
                while head < tail:
                    cur = queue[head]
                    head += 1
                    last = cur
                    cy, cx = cur // w, cur % w
                    if rnd == 0:
                        piece[cy, cx] = n_piece
                    for dy in range(-reach, reach + 1):
                        for dx in range(-reach, reach + 1):
                            ny, nx = cy + dy, cx + dx
                            if ny < 0 or ny >= h or nx < 0 or nx >= w:
                                continue
                            if ids[ny, nx] != target or mark[ny, nx] == gen:
                                continue
                            mark[ny, nx] = gen
                            if rnd == 1:
                                hops[ny, nx] = hops[cy, cx] + 1
                            queue[tail] = ny * w + nx
                            tail += 1
                start = last
    return piece, hops
