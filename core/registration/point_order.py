"""A canonical order of a point set that depends only on its coordinates.

A registration whose steps sum over the points, trim them by distance or draw a subsample by
index ends, in floating point, a little differently (at low p-rates in another local minimum) for
the same points given in another order. Run on the points in canonical order instead, it gives
the same answer, bit for bit, for any order of them; the per-point outputs are then put back in the
caller's order (``order_free``).

The order sorts the points by one scalar key of their coordinates, ``x + a y + b z`` with
irrational-like ``a, b`` (distinct on grid-sampled scans, whose x or y repeat), and is lexicographic on
(x, y, z) (``np.lexsort``, stable) when two keys are equal: points with equal coordinates are
interchangeable and keep the caller's relative order, so each gets the per-point outputs of its
slot. Cost for 2,000 points: about 0.05 ms (key and quicksort), 0.3 ms with ties (``np.lexsort``,
three stable sorts).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ..geometry.mesh import as_points

_KEY_Y, _KEY_Z = 0.7548776662466927, 0.5698402909980532  # 1 / rho, 1 / rho^2, rho the plastic number


def canonical_order(points) -> np.ndarray:
    """(N,) indices putting finite ``points`` (N, 3) in an order that depends only on their coordinates:
    by the key ``x + a y + b z``, or lexicographically on (x, y, z) when two keys tie (equal points
    then keep their relative order). Element-wise arithmetic: a point's key does not depend on
    where it stands."""
    p = np.asarray(points)
    key = p[:, 0] + _KEY_Y * p[:, 1] + _KEY_Z * p[:, 2]
    order = np.argsort(key)
    ranked = key[order]
    if (ranked[1:] == ranked[:-1]).any():  # a tie: an order that does not depend on the sort's pivots
        return np.lexsort((p[:, 2], p[:, 1], p[:, 0]))
    return order


def to_caller_order(values, order) -> np.ndarray:
    """Per-point ``values`` (N, ...) computed for ``points[order]``, rearranged to the points' own
    order (the inverse of ``canonical_order``'s permutation)."""
    out = np.empty_like(values)
    out[order] = values
    return out


def order_free(*per_point: str):
    """Decorator for ``fn(points, ...)`` returning a dataclass: ``fn`` runs on the points in
    canonical order and the fields named in ``per_point`` (arrays of one row per point) come back
    in the caller's order; the other fields are the same for any order of the points. Points that
    are not a valid (N, 3) set go to ``fn`` unchanged, which names what is wrong."""

    def wrap(fn):
        @functools.wraps(fn)
        def run(points, *args, **kwargs):
            try:
                p = as_points(points)
            except ValueError:
                return fn(points, *args, **kwargs)
            order = canonical_order(p)
            result = fn(p[order], *args, **kwargs)
            return dataclasses.replace(
                result, **{name: to_caller_order(getattr(result, name), order) for name in per_point}
            )

        return run

    return wrap
