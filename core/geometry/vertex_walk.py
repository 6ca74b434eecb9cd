"""The greedy vertex walk of ``Surface.walk_vertices``, compiled (``core.jit``): one call per step.

Each point walks from its start vertex to the nearest of the vertex's neighbours while that is
strictly nearer (the first of equally near neighbours in the row's order), at most ``rounds``
times; a point nearer to its vertex than ``stay2`` (half the vertex's shortest edge, squared) is
nearer to it than to any neighbour and does not walk. The squared distances are summed in the
order numpy's code summed them (``x + z + y`` at the start, as ``einsum`` pairs the lanes, and
``x + y + z`` over the neighbours), so the walk takes the same decisions bit for bit.
"""

import numpy as np

from ..jit import kernel


@kernel
def walk(points, start, columns, neighbours, stay2, rounds, far2, boundary):
    """``(d2 (N,), vertex (N,), lookup (N,) bool)`` of points (N, 3) walking from ``start`` over the
    vertices ``columns`` (3, V) and their ``neighbours`` (V, D); ``lookup`` marks the points the
    caller should look up in a tree instead: still walking after ``rounds``, or ended farther than
    ``far2`` (squared) at an inner vertex (``boundary`` False) other than their start."""
    n = points.shape[0]
    d2_out = np.empty(n)
    vertex = np.empty(n, dtype=np.int64)
    lookup = np.zeros(n, dtype=np.bool_)
    xs, ys, zs = columns[0], columns[1], columns[2]
    for i in range(n):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        at = start[i]
        dx, dy, dz = x - xs[at], y - ys[at], z - zs[at]
        d2 = (dx * dx + dz * dz) + dy * dy
        walking = False
        if d2 >= stay2[at]:
            for _ in range(rounds):
                best, to = np.inf, at
                for k in range(neighbours.shape[1]):
                    c = neighbours[at, k]
                    gx, gy, gz = xs[c] - x, ys[c] - y, zs[c] - z
                    e = (gx * gx + gy * gy) + gz * gz
                    if e < best:
                        best, to = e, c
                walking = best < d2
                if not walking:
                    break
                at, d2 = to, best
        d2_out[i] = d2
        vertex[i] = at
        lookup[i] = walking or (d2 > far2 and not boundary[at] and at != start[i])
    return d2_out, vertex, lookup
