"""A stable ascending order of uint64 keys by a least-significant-digit radix sort, compiled (``core.jit``).

The trees' Morton sorts (``proxy_tree.morton_order``: 33-bit codes) and partial ICP's sorts of
distances (``registration.trim_kernel.ascending``: the bit patterns of float64 values) are each a
few times faster this way than by ``np.argsort``: 11-bit digits, every digit's counts in one pass
over the keys, the keys moved with the order (no gather per pass), and a pass skipped where every
key has the same digit (the exponent bits of distances, mostly).
"""

import numpy as np

from ..jit import kernel

_DIGIT = 11  # bits per pass (2048 buckets)


@kernel
def radix_order(keys, bits):
    """(N,) int64: the order of ``keys`` (N,, uint64, set bits among the lowest ``bits``) ascending,
    equal keys in their given order."""
    n = len(keys)
    passes = (bits + _DIGIT - 1) // _DIGIT
    mask = np.uint64((1 << _DIGIT) - 1)
    count = np.zeros((passes, (1 << _DIGIT) + 1), dtype=np.int64)
    for i in range(n):
        k = keys[i]
        for r in range(passes):
            count[r, ((k >> np.uint64(r * _DIGIT)) & mask) + 1] += 1
    order, spare = np.arange(n), np.empty(n, dtype=np.int64)
    now, moved = keys.copy(), np.empty(n, dtype=np.uint64)  # the keys in the order so far
    for r in range(passes):
        shift = np.uint64(r * _DIGIT)
        if n == 0 or count[r, ((now[0] >> shift) & mask) + 1] == n:
            continue
        start = count[r]
        for d in range(1 << _DIGIT):
            start[d + 1] += start[d]
        for j in range(n):
            k = now[j]
            d = (k >> shift) & mask
            at = start[d]
            spare[at], moved[at] = order[j], k
            start[d] = at + 1
        order, spare = spare, order
        now, moved = moved, now
    return order
