"""The p-rate rule, once: which fraction of the pairs a partial match keeps, how many pairs that is,
and the RMS of the kept ones (partial ICP, depth-image registration and the recognition scores).

Defaults, chosen on purpose: the functions (``partial_icp``, ``register_to_depth``, ``Scoring``)
keep every pair unless asked (``DEFAULT_P_RATE``, classic ICP), because trimming is a choice about
the data; matching two faces that may differ in expression (the Match Faces and Identify operators,
``scripts/identify.py``) uses ``FACE_P_RATE``, 0.8: Wang et al. 2006 (``core.registration``) find their
best smile and sad rank-1 rates there, inside the 0.1 - 0.95 band where every expression set stays
above 90 %, while the mouth and cheeks a smile moves drop out of the match.

``selector`` is partial ICP's trimming per step: a fixed p-rate's ``argpartition``, or the automatic
overlap (``auto_count``, compiled: a radix sort and one running sum instead of numpy's argsort,
cumsum and argmin, which at 20k pairs cost 1.3 ms a step).
"""

from __future__ import annotations

import numpy as np

from ..jit import kernel

DEFAULT_P_RATE = 1.0
FACE_P_RATE = 0.8


def check_p_rate(p_rate, name: str = "p_rate", auto: bool = True):
    """``p_rate`` as a float in (0, 1], or the string "auto" when ``auto``; a number given as a
    string (a command line) is read. ValueError naming ``name`` otherwise."""
    wanted = "a number in (0, 1] or 'auto'" if auto else "a number in (0, 1]"
    if isinstance(p_rate, str):
        if p_rate == "auto" and auto:
            return p_rate
        try:
            p_rate = float(p_rate)
        except ValueError:
            raise ValueError(f"{name} must be {wanted}, got {p_rate!r}") from None
    if isinstance(p_rate, bool) or not isinstance(p_rate, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be {wanted}, got {p_rate!r}")
    p = float(p_rate)
    if not 0.0 < p <= 1.0:
        raise ValueError(f"{name} must be in (0, 1], got {p_rate}")
    return p


def kept_count(rate: float, n: int, at_least: int = 3) -> int:
    """How many of ``n`` pairs the fraction ``rate`` keeps: ``round(rate n)``, at least ``at_least``
    (3 for a rigid fit, 1 for a score) and at most ``n``."""
    return min(max(at_least, int(round(float(rate) * n))), n)


def rms(distances) -> float:
    """``sqrt(mean(d^2))``, 0 for no distances."""
    d = np.asarray(distances, dtype=np.float64)
    return float(np.sqrt(np.mean(np.square(d)))) if len(d) else 0.0


def trimmed_rms(distances, count: int):
    """RMS of the ``count`` smallest ``distances`` (all of them when ``count`` >= their number): a
    float for (N,) distances, an array of one per row for (K, N)."""
    d = np.asarray(distances, dtype=np.float64)
    if d.ndim == 1:
        return rms(np.partition(d, count - 1)[:count] if count < len(d) else d)
    part = np.partition(d, count - 1, axis=-1)[..., :count] if count < d.shape[-1] else d
    return np.sqrt(np.mean(np.square(part), axis=-1))


_DIGIT = 11  # radix sort: bits per pass (6 passes over a 64-bit key, 2048 buckets each)


@kernel
def _ascending(dist):
    """(N,) int64: the order of ``dist`` ascending (as ``np.argsort``; equal values in their given
    order, NaN last), by a least-significant-digit radix sort of the values' bit patterns (sign
    flipped for positives, all bits for negatives: unsigned order is float order); a pass whose
    digit every value shares is skipped (the exponent bits of distances mostly)."""
    n = len(dist)
    keys = np.empty(n, dtype=np.uint64)
    bits = dist.view(np.uint64)
    top = np.uint64(1) << np.uint64(63)
    for i in range(n):
        b = bits[i]
        if dist[i] != dist[i]:
            keys[i] = ~np.uint64(0)
        elif b & top:
            keys[i] = ~b
        else:
            keys[i] = b | top
    passes = (64 + _DIGIT - 1) // _DIGIT
    mask = np.uint64((1 << _DIGIT) - 1)
    count = np.zeros((passes, (1 << _DIGIT) + 1), dtype=np.int64)
    for i in range(n):
        for k in range(passes):
            count[k, ((keys[i] >> np.uint64(k * _DIGIT)) & mask) + 1] += 1
    order, spare = np.arange(n), np.empty(n, dtype=np.int64)
    for k in range(passes):
        shift = np.uint64(k * _DIGIT)
        if n == 0 or count[k, ((keys[0] >> shift) & mask) + 1] == n:
            continue
        start = count[k]
        for d in range(1 << _DIGIT):
            start[d + 1] += start[d]
        for j in range(n):
            d = (keys[order[j]] >> shift) & mask
            spare[start[d]] = order[j]
            start[d] += 1
        order, spare = spare, order
    return order


@kernel
def auto_count(dist, resolution, first, last, penalty):
    """``(order (N,), count)``: the pairs ``order[:count]`` are what the automatic overlap keeps of
    the distances ``dist`` (N,), smallest first: the ``count`` in [``first``, ``last``] minimising
    ``sum of the count smallest d^2 / count / penalty[count - first]`` (Chetverikov et al. 2005;
    distances up to ``resolution`` count as zero; equal objectives: the larger count). The sums run
    in ascending order, each objective divided as numpy divides ``cumsum / counts / penalty``: the
    choice of numpy's argsort-cumsum-argmin bit for bit (equal distances: in their given order)."""
    order = _ascending(dist)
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


def selector(p_rate, n, overlap_range, lam, resolution):
    """``select(dist)``: indices of the pairs the trimming of ``p_rate`` (as ``check_p_rate``
    returns it) keeps of ``n`` (``auto_count`` with "auto": ascending; ``argpartition``'s order for
    a fixed p-rate). With "auto", distances below ``resolution`` count as zero: the overlap
    criterion is scale-free, and rounding noise on an exact match would otherwise decide the
    overlap."""
    if p_rate == "auto":
        lo, hi = (float(x) for x in overlap_range)
        if not 0.0 < lo <= hi <= 1.0:
            raise ValueError(f"overlap_range must satisfy 0 < low <= high <= 1, got {overlap_range!r}")
        first = min(max(3, int(np.ceil(lo * n))), n)
        last = max(first, int(np.floor(hi * n)))
        penalty = (np.arange(first, last + 1) / n) ** (1.0 + lam)
        resolution = float(resolution)

        def select_auto(dist):
            order, count = auto_count(np.ascontiguousarray(dist, dtype=np.float64), resolution, first, last, penalty)
            return order[:count]

        return select_auto
    count = kept_count(p_rate, n)
    if count == n:
        everything = np.arange(n)
        return lambda dist: everything
    return lambda dist: np.argpartition(dist, count - 1)[:count]
