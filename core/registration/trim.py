"""The p-rate rule, once: which fraction of the pairs a partial match keeps, how many pairs that is,
and the RMS of the kept ones (partial ICP, depth-image registration and the recognition scores).

Defaults, chosen on purpose: the functions (``partial_icp``, ``register_to_depth``, ``Scoring``)
keep every pair unless asked (``DEFAULT_P_RATE``, classic ICP), because trimming is a choice about
the data; matching two faces that may differ in expression (the Match Faces and Identify operators,
``scripts/identify.py``) uses ``FACE_P_RATE``, 0.8: Wang et al. 2006 (``core.registration``) find their
best smile and sad rank-1 rates there, inside the 0.1 - 0.95 band where every expression set stays
above 90 %, while the mouth and cheeks a smile moves drop out of the match.
"""

from __future__ import annotations

import numpy as np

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
