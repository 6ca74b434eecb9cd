"""Linear Pixel Shuffling (Anderson, J. Electronic Imaging 2(2), 1993): a pixel order whose
every prefix is spread evenly over the image.

The sequence G_k = G_{k-1} + G_{k-3} with G_0 = 0, G_1 = G_2 = 1 (0 1 1 1 2 3 4 6 9 13 19
28 41 60 88 129 189 277 406 ...) is also run backwards for negative k
(G_{k-3} = G_k - G_{k-1}). For an image W x H the torus side is the first term
N = G_n >= max(W, H), and the shuffle visits, for x = 0..N-1 (the pass) and y = 0..N-1,

    (i, j) = M (x, y) mod N,   M = [[G_{1-n}, G_{n-3}], [G_{-n}, G_{n-2}]],

skipping (i, j) outside the image. det M = +-1 (mod N), so the map is a bijection of the
N x N torus and every pixel is visited exactly once; pixel (i, j) is visited in pass
T = (i G_{n-2} + j G_{n-1}) mod N. ``i`` is the row and ``j`` the column: with that reading the
first row of the pass table for N = 88 is 0 60 32 4 64 36 8 68, as printed in the paper.

The whole order is computed vectorised, a block of passes at a time, and cached per size.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from functools import lru_cache

import numpy as np


def gibonacci(k: int) -> int:
    """G_k of the recurrence G_k = G_{k-1} + G_{k-3}, for any integer k (negative runs it backwards)."""
    a, b, c = 0, 1, 1  # G_0, G_1, G_2
    if k >= 0:
        for _ in range(k):
            a, b, c = b, c, c + a
        return a
    for _ in range(-k):  # (G_{m-1}, G_m, G_{m+1}) from (G_m, G_{m+1}, G_{m+2})
        a, b, c = c - b, a, b
    return a


@dataclass(frozen=True)
class ShuffleParameters:
    """The torus side N = G_n and the shuffle matrix M for one image size."""

    n: int
    side: int
    matrix: tuple[tuple[int, int], tuple[int, int]]


def shuffle_parameters(width: int, height: int) -> ShuffleParameters:
    """n, N = G_n (the first term >= max(width, height)) and M for a ``width`` x ``height`` image."""
    width, height = _check_size(width, height)
    n = 1
    while gibonacci(n) < max(width, height):
        n += 1
    matrix = ((gibonacci(1 - n), gibonacci(n - 3)), (gibonacci(-n), gibonacci(n - 2)))
    return ShuffleParameters(n=n, side=gibonacci(n), matrix=matrix)


def pass_table(side_index: int) -> np.ndarray:
    """The (N, N) table T[i, j] = (i G_{n-2} + j G_{n-1}) mod N of the pass in which (i, j) is visited."""
    side = gibonacci(side_index)
    i, j = np.ogrid[:side, :side]
    return (i * gibonacci(side_index - 2) + j * gibonacci(side_index - 1)) % side


def shuffle_order(width: int, height: int) -> np.ndarray:
    """Row-major pixel indices ``i * width + j`` of a ``width`` x ``height`` image in shuffled order.

    A read-only int64 array of length width*height, a permutation; cached per size.
    """
    return _cached_order(*_check_size(width, height))


_PASSES_PER_BLOCK = 32  # passes (values of x) computed at once: temporaries of 32 N elements


@lru_cache(maxsize=16)
def _cached_order(width: int, height: int) -> np.ndarray:
    params = shuffle_parameters(width, height)
    if _NARROW_FACTOR * min(width, height) < params.side:
        order = _order_along_narrow_side(width, height, params)
    else:
        order = _order_by_passes(width, height, params)
    order.flags.writeable = False
    return order


_NARROW_FACTOR = 4  # a narrow-side candidate costs about this many torus points


def _order_along_narrow_side(width: int, height: int, params: ShuffleParameters) -> np.ndarray:
    """The same order for an image much narrower than the torus (400 x 100,000: N^2 is 400 times
    W H), in N x min(W, H) steps instead of N^2: in pass x the narrow coordinate
    u = (a x + b y) mod N takes each value u < L for the g = gcd(b, N) places
    y = y0 + k N / g (k < g) with y0 = (b / g)^-1 (u - a x) / g mod N / g, and only
    u = a x (mod g) occurs; the other coordinate then decides which of them lie in the image."""
    side = params.side
    rows = height <= width
    (a, b), (c, d) = params.matrix if rows else params.matrix[::-1]
    narrow, other = (height, width) if rows else (width, height)
    g = math.gcd(b, side)
    reduced = side // g
    inverse = pow(b // g, -1, reduced) if reduced > 1 else 0
    per_pass = -(-narrow // g)  # values of u per residue class
    k = np.arange(g, dtype=np.int64) * reduced
    block = max(1, 2**20 // (per_pass * g))
    parts = []
    for start in range(0, side, block):
        x = np.arange(start, min(start + block, side), dtype=np.int64)[:, None]
        u = (a * x) % g + g * np.arange(per_pass, dtype=np.int64)  # (B, per_pass)
        y0 = (inverse * (((u - a * x) // g) % reduced)) % reduced
        y = (y0[:, :, None] + k).reshape(len(x), -1)  # (B, per_pass * g)
        u = np.repeat(u, g, axis=1)
        v = (c * x + d * y) % side
        inside = (u < narrow) & (v < other)
        xs = np.broadcast_to(x, y.shape)[inside]
        key = (xs - start) * side + y[inside]
        sel = np.argsort(key)  # distinct keys: pass, then place in the pass
        u, v = u[inside][sel], v[inside][sel]
        parts.append(u * width + v if rows else v * width + u)
    return np.concatenate(parts)


def _order_by_passes(width: int, height: int, params: ShuffleParameters) -> np.ndarray:
    """The order pass by pass over the whole N x N torus, skipping points outside the image."""
    side = params.side
    (m00, m01), (m10, m11) = params.matrix
    # |M_ab| < N and x, y < N, so every sum stays below 2 N^2: int32 is exact up to N = 32,000
    # (an image 32,000 pixels a side); passes go in blocks, so the temporaries stay a few
    # hundred kB instead of several N^2 arrays (4 MB for 320 x 400)
    dtype = np.int32 if side < 32_000 else np.int64
    y = np.arange(side, dtype=dtype)
    order = np.empty(width * height, dtype=np.int64)
    filled = 0
    for start in range(0, side, _PASSES_PER_BLOCK):
        x = np.arange(start, min(start + _PASSES_PER_BLOCK, side), dtype=dtype)[:, None]  # x is the pass, the outer loop
        i = (m00 * x + m01 * y) % side
        j = (m10 * x + m11 * y) % side
        inside = (i < height) & (j < width)
        block = i[inside].astype(np.int64) * width + j[inside]
        order[filled:filled + len(block)] = block
        filled += len(block)
    return order


def _check_size(width, height) -> tuple[int, int]:
    if int(width) != width or int(height) != height or width < 1 or height < 1:
        raise ValueError(f"image size must be positive integers, got {width} x {height}")
    return int(width), int(height)
