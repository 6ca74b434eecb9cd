"""The loop-shaped parts of a ``Surface``'s index, compiled (``core.jit``): one pass over the
triangles for their constants, normals and enclosing balls, one over the corners and vertices for
the mesh's topology (vertex rings, vertex neighbours, the triangle across each edge, the border).

In numpy each is a dozen whole-array steps (an argsort of the edge keys, scatters,
``np.minimum.at``), about 10 ms for the 10-20k triangles of a face scan; here one pass each, with the
arithmetic in numpy's order (no fused multiply-add, the same sums left to right), so the arrays
equal a numpy formulation's bit for bit.
"""

import numpy as np

from ..jit import kernel


@kernel
def triangle_arrays(v, f):
    """Per-triangle arrays of the vertices ``v`` (N, 3) float64 and faces ``f`` (M, 3) int64:
    ``data`` (12, M): a, ab, ac (x, y, z each), |ab|^2, |ac|^2, ab.ac (the constants of the region
    test, field-major), its transpose ``table`` (M, 12), ``cross`` (M, 3) = ab x ac, its length
    ``norm`` (M,), the unit ``normals`` (M, 3, zero where ``norm`` is), and each triangle's smallest
    enclosing ball: barycentric centre ``bv``, ``bw`` (M,), ``centres`` (M, 3), ``radius`` (M,) (the
    largest distance from the centre to a corner; acute triangles: the circumcircle; right, obtuse
    and degenerate ones: the longest edge's midpoint), and its box ``boxes`` (M, 6: lo, hi of
    the corners)."""
    m = len(f)
    data, table = np.empty((12, m)), np.empty((m, 12))
    cross, norm, normals = np.empty((m, 3)), np.empty(m), np.empty((m, 3))
    bv, bw, centres, radius = np.empty(m), np.empty(m), np.empty((m, 3)), np.empty(m)
    boxes = np.empty((m, 6))
    for t in range(m):
        i, j, k = f[t, 0], f[t, 1], f[t, 2]
        for axis in range(3):
            p, q, r = v[i, axis], v[j, axis], v[k, axis]
            boxes[t, axis], boxes[t, 3 + axis] = min(p, q, r), max(p, q, r)
        ax, ay, az = v[i, 0], v[i, 1], v[i, 2]
        bx, by, bz = v[j, 0] - ax, v[j, 1] - ay, v[j, 2] - az  # ab
        cx, cy, cz = v[k, 0] - ax, v[k, 1] - ay, v[k, 2] - az  # ac
        # x + z first, then y: the order of np.einsum("ij,ij->i") over rows of three (numpy 1.26
        # and 2.x), which built these before
        aa = (bx * bx + bz * bz) + by * by
        cc = (cx * cx + cz * cz) + cy * cy
        bc = (bx * cx + bz * cz) + by * cy
        row = (ax, ay, az, bx, by, bz, cx, cy, cz, aa, cc, bc)
        for r in range(12):
            data[r, t] = row[r]
            table[t, r] = row[r]
        # np.cross's order: a1 b2 - a2 b1, a2 b0 - a0 b2, a0 b1 - a1 b0
        nx, ny, nz = by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx
        cross[t, 0], cross[t, 1], cross[t, 2] = nx, ny, nz
        length = np.sqrt(nx * nx + ny * ny + nz * nz)
        norm[t] = length
        if length > 0:
            normals[t, 0], normals[t, 1], normals[t, 2] = nx / length, ny / length, nz / length
        else:
            normals[t, 0], normals[t, 1], normals[t, 2] = 0.0, 0.0, 0.0
        # enclosing ball: acute, the circumcentre; else the longest edge's midpoint (bc, ca, ab
        # on ties, as np.argmax)
        ex, ey, ez = cx - bx, cy - by, cz - bz  # bc
        la, lb, lc = ex * ex + ey * ey + ez * ez, cc, aa
        wa, wb, wc = la * (lb + lc - la), lb * (lc + la - lb), lc * (la + lb - lc)
        total = wa + wb + wc
        if wa > 0 and wb > 0 and wc > 0 and total > 0:
            cv, cw = wb / total, wc / total
        else:
            longest = (0 if la >= lc else 2) if la >= lb else (1 if lb >= lc else 2)
            cv = 0.0 if longest == 1 else 0.5
            cw = 0.0 if longest == 2 else 0.5
        ox, oy, oz = cv * bx + cw * cx, cv * by + cw * cy, cv * bz + cw * cz  # centre - a
        s0 = ox * ox + oy * oy + oz * oz
        px, py, pz = bx - ox, by - oy, bz - oz
        s1 = px * px + py * py + pz * pz
        qx, qy, qz = cx - ox, cy - oy, cz - oz
        s2 = qx * qx + qy * qy + qz * qz
        bv[t], bw[t] = cv, cw
        radius[t] = np.sqrt(max(max(s0, s1), s2))
        centres[t, 0] = ax + cv * bx + cw * cx
        centres[t, 1] = ay + cv * by + cw * cy
        centres[t, 2] = az + cv * bz + cw * cz
    return data, table, cross, norm, normals, bv, bw, centres, radius, boxes


@kernel
def proxies(data, bv, bw, centres, radius, splits):
    """The proxy points of the triangles ``data`` (12, M) with enclosing balls
    (``triangle_arrays``) split ``splits`` (M,) ``s x s`` times: ``(points (P, 3), owner (P,),
    radius (P,))``, first the ball centres of the whole triangles (``s = 1``), then for each ``s``
    ascending, triangle by triangle, the ball centres of its ``s x s`` similar sub-triangles
    (radius ``r / s``): (i, j) for ``i + j <= s - 1`` (corners ``(i, j)`` + the unit triangle, row
    by row), then the inverted ones for ``i + j <= s - 2`` (``(i + 1, j + 1)`` - the unit triangle)."""
    m = len(radius)
    top = 1
    total = 0
    for t in range(m):
        top = max(top, splits[t])
        total += splits[t] * splits[t]
    points, owner, radii = np.empty((total, 3)), np.empty(total, dtype=np.int64), np.empty(total)
    out = 0
    for t in range(m):
        if splits[t] == 1:
            points[out, 0], points[out, 1], points[out, 2] = centres[t, 0], centres[t, 1], centres[t, 2]
            owner[out], radii[out] = t, radius[t]
            out += 1
    for s in range(2, top + 1):
        for t in range(m):
            if splits[t] != s:
                continue
            r = radius[t] / s
            for down in range(2):
                for i in range(s):
                    for j in range(s):
                        if i + j > s - 1 - down:
                            continue
                        if down:
                            sv, sw = (i + 1 - bv[t]) / s, (j + 1 - bw[t]) / s
                        else:
                            sv, sw = (i + bv[t]) / s, (j + bw[t]) / s
                        for c in range(3):
                            points[out, c] = data[c, t] + sv * data[3 + c, t] + sw * data[6 + c, t]
                        owner[out], radii[out] = t, r
                        out += 1
    return points, owner, radii


@kernel
def vertex_normal_sums(faces, cross, count):
    """(count, 3): the sum of ``cross`` (M, 3) over the triangles around each vertex, corner 0 of
    every triangle first, then corner 1, then corner 2 (``np.bincount``'s order over
    ``faces.T.ravel()``), normalised where it is not zero."""
    acc = np.zeros((count, 3))
    for k in range(3):
        for t in range(len(faces)):
            x = faces[t, k]
            acc[x, 0] += cross[t, 0]
            acc[x, 1] += cross[t, 1]
            acc[x, 2] += cross[t, 2]
    for x in range(count):
        length = np.sqrt(acc[x, 0] * acc[x, 0] + acc[x, 1] * acc[x, 1] + acc[x, 2] * acc[x, 2])
        if length > 0:
            acc[x, 0], acc[x, 1], acc[x, 2] = acc[x, 0] / length, acc[x, 1] / length, acc[x, 2] / length
    return acc


@kernel
def _rings(f, count):
    """Vertex rings by a counting sort of the corners: ``(table (count, D), start (count + 1,),
    flat (3M,))``, ``flat[start[x]:start[x + 1]]`` the triangles of vertex ``x``'s corners in
    corner order (ascending; a triangle with two corners there twice), ``table`` the same rows
    padded with their first (0 for a vertex no triangle uses), D = the largest count, at least 1."""
    m = len(f)
    start = np.zeros(count + 1, dtype=np.int64)
    for t in range(m):
        for k in range(3):
            start[f[t, k] + 1] += 1
    width = 1
    for x in range(count):
        width = max(width, start[x + 1])
        start[x + 1] += start[x]
    fill = start[:-1].copy()
    flat = np.empty(3 * m, dtype=np.int64)
    for t in range(m):
        for k in range(3):
            x = f[t, k]
            flat[fill[x]] = t
            fill[x] += 1
    table = np.zeros((count, width), dtype=np.int64)
    for x in range(count):
        lo, hi = start[x], start[x + 1]
        for j in range(width):
            table[x, j] = flat[lo + j] if lo + j < hi else (flat[lo] if hi > lo else 0)
    return table, start, flat


@kernel
def topology(v, f):
    """The mesh's topology from vertices ``v`` (N, 3) and faces ``f`` (M, 3) int64:

    - ``rings`` (N, D): ``_rings``' table;
    - ``neighbours`` (N, D'): the vertices sharing an edge with each vertex, those of higher index
      first, then the lower ones, each ascending (a vertex with a zero-length edge, two equal
      corners, lists itself first and last), padded with the vertex itself: a stable sort of the
      sorted unique edges by either end;
    - ``stay2`` (N,): the square of just under half the vertex's shortest edge (inf without one);
    - ``across`` (M, 3): the triangle across edge ab, bc and ca (itself across an open border or an
      edge of more than two triangles);
    - ``boundary_edge`` (M, 3), ``boundary_vertex`` (N,), ``border_triangle`` (M,) bool: an edge
      one triangle uses, its ends, the triangles with a corner among them;
    - ``used`` (N,) bool: some triangle uses the vertex.

    The edges vertex by vertex: those of its ring's triangles whose lower end it is, sorted by the
    higher end (insertion; corners ``3 t + k``, edge k of triangle t, ascending among equal ends),
    each with the corners that have it: the order of a sort of the edge keys ``lo n + hi``."""
    n, m = len(v), len(f)
    rings, start, flat = _rings(f, n)
    lo, hi = np.empty(3 * m, dtype=np.int64), np.empty(3 * m, dtype=np.int64)  # the edges in order
    lower = np.zeros(n, dtype=np.int64)  # edges to a higher vertex (or itself), then to a lower one
    degree = np.zeros(n, dtype=np.int64)
    shortest = np.full(n, np.inf)
    across = np.empty((m, 3), dtype=np.int64)
    for t in range(m):
        across[t, 0], across[t, 1], across[t, 2] = t, t, t
    boundary_edge = np.zeros((m, 3), dtype=np.bool_)
    boundary_vertex = np.zeros(n, dtype=np.bool_)
    high, corner = np.empty(3 * m, dtype=np.int64), np.empty(3 * m, dtype=np.int64)  # one vertex's
    edges = 0
    for x in range(n):
        size, last = 0, -1
        for r in range(start[x], start[x + 1]):
            t = flat[r]
            if t == last:  # (a triangle with two corners at x is listed twice)
                continue
            last = t
            for k in range(3):
                a, b = f[t, k], f[t, (k + 1) % 3]
                if min(a, b) != x:
                    continue
                y, at = max(a, b), size
                while at > 0 and high[at - 1] > y:
                    high[at], corner[at] = high[at - 1], corner[at - 1]
                    at -= 1
                high[at], corner[at] = y, 3 * t + k
                size += 1
        j = 0
        while j < size:  # one edge (x, y) and its corners j .. e - 1
            y, e = high[j], j + 1
            while e < size and high[e] == y:
                e += 1
            lo[edges], hi[edges] = x, y
            edges += 1
            lower[x] += 1
            degree[x] += 1
            degree[y] += 1
            dx, dy, dz = v[x, 0] - v[y, 0], v[x, 1] - v[y, 1], v[x, 2] - v[y, 2]
            length = np.sqrt(dx * dx + dy * dy + dz * dz)
            shortest[x] = min(shortest[x], length)
            shortest[y] = min(shortest[y], length)
            c = corner[j]
            if e - j == 1:
                boundary_edge[c // 3, c % 3] = True
                boundary_vertex[x] = True
                boundary_vertex[y] = True
            elif e - j == 2:
                d = corner[j + 1]
                across[c // 3, c % 3], across[d // 3, d % 3] = d // 3, c // 3
            j = e
    width = 1
    for x in range(n):
        width = max(width, degree[x])
    neighbours = np.empty((n, width), dtype=np.int64)
    up, down = np.zeros(n, dtype=np.int64), lower.copy()
    for e in range(edges):
        a, b = lo[e], hi[e]
        neighbours[a, up[a]] = b
        up[a] += 1
        neighbours[b, down[b]] = a
        down[b] += 1
    for x in range(n):
        for r in range(down[x], width):
            neighbours[x, r] = x
    half = 0.5 * (1.0 - 1e-6)
    stay2 = np.empty(n)
    for x in range(n):
        s = half * shortest[x]
        stay2[x] = s * s
    border_triangle = np.empty(m, dtype=np.bool_)
    for t in range(m):
        border_triangle[t] = boundary_vertex[f[t, 0]] or boundary_vertex[f[t, 1]] or boundary_vertex[f[t, 2]]
    used = start[1:] > start[:-1]
    return rings, neighbours, stay2, across, boundary_edge, boundary_vertex, border_triangle, used
