"""Which closest points lie on a surface's open border (``Surface.on_border``), compiled (``core.jit``).

Partial ICP asks it at every step of every point (in numpy a dozen gathers and masks over the
points whose triangle touches the border). The tests, in order: a point on a
boundary edge (its barycentric coordinate across that edge at most ``1e-9``), or at a boundary vertex
(two of them).
"""

import numpy as np

from ..jit import kernel

_EPS = 1e-9


@kernel
def on_border(tri, v, w, border_triangle, boundary_edge, boundary_vertex, faces):
    """(K,) bool: the points at barycentric ``(v, w)`` of triangles ``tri`` lie on an open border
    (``border_triangle`` (M,): a corner on it; ``boundary_edge`` (M, 3): edges ab, bc, ca used once;
    ``boundary_vertex`` (V,))."""
    n = len(tri)
    out = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        t = tri[i]
        if not border_triangle[t]:
            continue
        ab, ac, bc = w[i] <= _EPS, v[i] <= _EPS, v[i] + w[i] >= 1.0 - _EPS
        on_edge = (ab and boundary_edge[t, 0]) or (bc and boundary_edge[t, 1]) or (ac and boundary_edge[t, 2])
        at_vertex = ((ab and ac and boundary_vertex[faces[t, 0]]) or (ab and bc and boundary_vertex[faces[t, 1]])
                     or (ac and bc and boundary_vertex[faces[t, 2]]))
        out[i] = on_edge or at_vertex
    return out
