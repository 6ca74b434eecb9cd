"""Partial ICP's sorting per step, compiled (``core.jit``): the automatic overlap's choice and a stable
ascending order of float64 values.

``ascending``: ``np.argsort``'s order where the values are distinct, equal values in their given
order (as ``kind="stable"``), by a radix sort (``geometry.radix_sort``): 0.37 ms for 20k values
against 1.55 ms (``np.argsort``), for ``auto_count`` and the canonical point order
(``point_order.canonical_order``).
``auto_count``: the automatic overlap of ``icp`` (Chetverikov et al. 2005) from one sort and one
running sum, instead of numpy's argsort, cumsum and argmin (1.3 ms a step at 20k pairs). Kept out of
``trim`` (numpy only: the add-on reads its defaults at registration, without numba and scipy).
"""

import numpy as np

from ..geometry.radix_sort import radix_order
from ..jit import kernel


@kernel
def ascending(values):
    """(N,) int64: the order of ``values`` (N,, contiguous) ascending (equal values in their given
    order, NaN last), by a radix sort (``geometry.radix_sort``) of the values' bit patterns (sign
    bit set for positives, all bits flipped for negatives: unsigned order is float order)."""
    n = len(values)
    keys = np.empty(n, dtype=np.uint64)
    bits = values.view(np.uint64)
    top = np.uint64(1) << np.uint64(63)
    for i in range(n):
        b = bits[i]
        if values[i] != values[i]:
            keys[i] = ~np.uint64(0)
        elif values[i] == 0.0:  # -0 and +0 are equal
            keys[i] = top
        elif b & top:
            keys[i] = ~b
        else:
            keys[i] = b | top
    return radix_order(keys, 64)


@kernel
def auto_count(dist, resolution, first, last, penalty):
    """``(order (N,), count)``: the pairs ``order[:count]`` are what the automatic overlap keeps of
    the distances ``dist`` (N,), smallest first: the ``count`` in [``first``, ``last``] minimising
    ``sum of the count smallest d^2 / count / penalty[count - first]`` (Chetverikov et al. 2005;
    distances up to ``resolution`` count as zero; equal objectives: the larger count). The sums run
    in ascending order, each objective divided as numpy divides ``cumsum / counts / penalty``: the
    choice of numpy's argsort-cumsum-argmin bit for bit (equal distances: in their given order)."""
    order = ascending(dist)
    total = 0.0
    for j in range(first - 1):
        d = dist[order[j]]
        total += d * d if d > resolution else 0.0
    best, count = np.inf, -1
    for k in range(first, last + 1):
        d = dist[order[k - 1]]
        total += d * d if d > resolution else 0.0
        value = total / k / penalty[k - first]
        if count < 0 or value != value or value <= best:
            best, count = value, k  # the last of equal minima, or the last NaN (np.argmin of the reversed)
    return order, count
