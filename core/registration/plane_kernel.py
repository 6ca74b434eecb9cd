"""Partial ICP's per-pair work, compiled (``core.jit``): one call per step instead of ~20 numpy calls.

``vertex_pairs``, ``surface_pairs``, ``tangent_planes``, ``plane_distances``: the residuals, border
tests and tangent planes of ``icp``'s steps and re-trims, the same arithmetic as the numpy code they
replaced, in the same order (dot products summed ``x + z + y`` where ``einsum`` paired the lanes of
row-major operands, ``x + y + z`` where it read column-major ones), so bit for bit.
``normal_equations`` / ``plane_motion``: the 6 x 6 point-to-plane system of the kept pairs
(``icp._point_to_plane_step``), accumulated pair by pair, and its solution as a step; the system
was a matrix product, whose summation order is BLAS's, so the sums differ from it by rounding (the
step at about 1e-16 relative, E at 1e-15).
"""

import numpy as np

from ..jit import kernel


@kernel
def vertex_pairs(q, nearest, gap, normals, vertices, border, sideways, far):
    """``(dist (N,), target (N, 3), direction (N, 3), beyond (N,) bool)`` of points ``q`` (N, 3)
    paired with the vertices ``nearest`` at distances ``gap``: the distance to the vertex's tangent
    plane (``normals``), its foot and the normal; at a ``border`` vertex with the residual within
    ``sideways`` (a cosine) of the plane (``beyond``), or farther than ``far``, the distance to the
    vertex itself, the vertex and the unit direction to the point."""
    n = q.shape[0]
    dist = np.empty(n)
    target = np.empty((n, 3))
    direction = np.empty((n, 3))
    beyond = np.empty(n, dtype=np.bool_)
    for i in range(n):
        k = nearest[i]
        nx, ny, nz = normals[k, 0], normals[k, 1], normals[k, 2]
        ax, ay, az = vertices[k, 0], vertices[k, 1], vertices[k, 2]
        dx, dy, dz = q[i, 0] - ax, q[i, 1] - ay, q[i, 2] - az
        along = (dx * nx + dz * nz) + dy * ny
        g = gap[i]
        side = border[k] and abs(along) < sideways * g
        beyond[i] = side
        if side or g > far:
            dist[i] = g
            target[i, 0], target[i, 1], target[i, 2] = ax, ay, az
            s = max(g, 1e-300)
            direction[i, 0], direction[i, 1], direction[i, 2] = dx / s, dy / s, dz / s
        else:
            dist[i] = abs(along)
            target[i, 0], target[i, 1], target[i, 2] = q[i, 0] - along * nx, q[i, 1] - along * ny, q[i, 2] - along * nz
            direction[i, 0], direction[i, 1], direction[i, 2] = nx, ny, nz
    return dist, target, direction, beyond


@kernel
def normal_equations(q, c, d, fallback, pairs):
    """``(A (6, 6), b (6,), centre (3,), scale)`` of the point-to-plane step of the pairs ``pairs``
    (rows of ``q``, ``c`` (N, 3), ``d`` (N,)): ``A = J^T J`` and ``b = J^T r`` of the residuals
    ``r = n . (q - c)`` along ``n = (q - c) / d`` (``fallback`` (N, 3) where ``d`` is below 1e-12 x
    the largest coordinate of the ``c``, at least 1e-12), linearised about the pairs' centroid
    ``centre`` with the arms divided by their RMS length ``scale`` (1 when they are all zero)."""
    k = len(pairs)
    biggest = 1.0
    cx = cy = cz = 0.0
    for m in range(k):
        i = pairs[m]
        biggest = max(biggest, abs(c[i, 0]), abs(c[i, 1]), abs(c[i, 2]))
        cx += q[i, 0]
        cy += q[i, 1]
        cz += q[i, 2]
    cx, cy, cz = cx / k, cy / k, cz / k
    spread = 0.0
    for m in range(k):
        i = pairs[m]
        ux, uy, uz = q[i, 0] - cx, q[i, 1] - cy, q[i, 2] - cz
        spread += ux * ux + uy * uy + uz * uz
    scale = np.sqrt(spread / k)
    if scale == 0.0:
        scale = 1.0
    tiny = 1e-12 * biggest
    a = np.zeros((6, 6))
    b = np.zeros(6)
    row = np.empty(6)
    for m in range(k):
        i = pairs[m]
        ex, ey, ez = q[i, 0] - c[i, 0], q[i, 1] - c[i, 1], q[i, 2] - c[i, 2]
        if d[i] > tiny:
            nx, ny, nz = ex / d[i], ey / d[i], ez / d[i]
        else:
            nx, ny, nz = fallback[i, 0], fallback[i, 1], fallback[i, 2]
        ux, uy, uz = (q[i, 0] - cx) / scale, (q[i, 1] - cy) / scale, (q[i, 2] - cz) / scale
        row[0], row[1], row[2] = uy * nz - uz * ny, uz * nx - ux * nz, ux * ny - uy * nx  # arm x normal
        row[3], row[4], row[5] = nx, ny, nz
        r = ex * nx + ey * ny + ez * nz
        for s in range(6):
            b[s] += row[s] * r
            for t in range(s, 6):
                a[s, t] += row[s] * row[t]
    for s in range(6):
        for t in range(s):
            a[s, t] = a[t, s]
    centre = np.empty(3)
    centre[0], centre[1], centre[2] = cx, cy, cz
    return a, b, centre, scale


@kernel
def plane_motion(values, vectors, b, centre, scale):
    """``(d_rot (3, 3), d_trans (3,))`` of the normal equations' eigendecomposition ``values``
    (ascending), ``vectors`` (6, 6) and right side ``b`` (``normal_equations``): the least-norm
    solution of ``A x = -b`` over the eigenvalues above 1e-10 x the largest (directions the pairs do
    not constrain get no motion), its rotation part ``x[:3] / scale`` about ``centre`` as a matrix
    (``rigid.rotation_about_axis``'s formula) and its translation ``x[3:]``."""
    floor = 1e-10 * max(values[5], 1e-300)
    y = np.zeros(6)
    for j in range(6):
        if values[j] > floor:
            projected = 0.0
            for i in range(6):
                projected -= vectors[i, j] * b[i]
            y[j] = projected / values[j]
    x = np.zeros(6)
    for i in range(6):
        for j in range(6):
            x[i] += vectors[i, j] * y[j]
    ox, oy, oz = x[0] / scale, x[1] / scale, x[2] / scale
    angle = np.sqrt(ox * ox + oy * oy + oz * oz)
    rot = np.eye(3)
    if angle > 0:
        ux, uy, uz = ox / angle, oy / angle, oz / angle
        c, s = np.cos(angle), np.sin(angle)
        k = 1.0 - c
        rot[0, 0], rot[0, 1], rot[0, 2] = c + ux * ux * k, ux * uy * k - uz * s, ux * uz * k + uy * s
        rot[1, 0], rot[1, 1], rot[1, 2] = uy * ux * k + uz * s, c + uy * uy * k, uy * uz * k - ux * s
        rot[2, 0], rot[2, 1], rot[2, 2] = uz * ux * k - uy * s, uz * uy * k + ux * s, c + uz * uz * k
    trans = np.empty(3)
    for i in range(3):
        trans[i] = centre[i] - (rot[i, 0] * centre[0] + rot[i, 1] * centre[1] + rot[i, 2] * centre[2]) + x[3 + i]
    return rot, trans


@kernel
def surface_pairs(q, closest, dist, tri, face_normals, border, sideways):
    """``(normals (N, 3), beyond (N,) bool)`` of points ``q`` paired with their ``closest`` points
    on triangles ``tri`` at distances ``dist``: each triangle's normal, and whether the pair's
    closest point is on the open ``border`` with the residual within ``sideways`` (a cosine) of
    the surface (a point beyond the border rather than in front of it)."""
    n = q.shape[0]
    normals = np.empty((n, 3))
    beyond = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        t = tri[i]
        nx, ny, nz = face_normals[t, 0], face_normals[t, 1], face_normals[t, 2]
        normals[i, 0], normals[i, 1], normals[i, 2] = nx, ny, nz
        if border[i]:
            dx, dy, dz = q[i, 0] - closest[i, 0], q[i, 1] - closest[i, 1], q[i, 2] - closest[i, 2]
            beyond[i] = abs((dx * nx + dz * nz) + dy * ny) < sideways * dist[i]
    return normals, beyond


@kernel
def tangent_planes(q, closest, dist, face_normals):
    """``(across (N, 3), offset (N,))``: the plane through each closest point across its residual,
    ``across . x = offset``, ``across = (q - closest) / dist`` (``face_normals`` where the point
    lies on the surface, ``dist`` at most 1e-12 x the largest coordinate of the closest points, at
    least 1e-12)."""
    n = q.shape[0]
    biggest = 1.0
    for i in range(n):
        biggest = max(biggest, abs(closest[i, 0]), abs(closest[i, 1]), abs(closest[i, 2]))
    tiny = 1e-12 * biggest
    across = np.empty((n, 3))
    offset = np.empty(n)
    for i in range(n):
        cx, cy, cz = closest[i, 0], closest[i, 1], closest[i, 2]
        if dist[i] > tiny:
            ax, ay, az = (q[i, 0] - cx) / dist[i], (q[i, 1] - cy) / dist[i], (q[i, 2] - cz) / dist[i]
        else:
            ax, ay, az = face_normals[i, 0], face_normals[i, 1], face_normals[i, 2]
        across[i, 0], across[i, 1], across[i, 2] = ax, ay, az
        offset[i] = (cx * ax + cy * ay) + cz * az  # (einsum's order on column-major closest points)
    return across, offset


@kernel
def plane_distances(moved, across, offset):
    """``(d (N,), on_plane (N, 3))``: each moved point's distance to its plane (``tangent_planes``)
    and its foot there."""
    n = moved.shape[0]
    d = np.empty(n)
    on_plane = np.empty((n, 3))
    for i in range(n):
        x, y, z = moved[i, 0], moved[i, 1], moved[i, 2]
        ax, ay, az = across[i, 0], across[i, 1], across[i, 2]
        signed = ((x * ax + z * az) + y * ay) - offset[i]
        d[i] = abs(signed)
        on_plane[i, 0], on_plane[i, 1], on_plane[i, 2] = x - signed * ax, y - signed * ay, z - signed * az
    return d, on_plane


@kernel
def steering(kept, dist, border, near, floor, sigmas, x84, pool):
    """The pairs that steer a step (``icp._steering``): of the ``kept`` pairs those not on the
    ``border`` (all when fewer than 3 are not) and of those, while their median distance exceeds
    ``near``, the ones not beyond ``x84`` median absolute deviations above it, in ``kept``'s order;
    else the pairs of ``pool`` (``kept`` itself, or more) not on the border and not farther than
    ``sigmas`` x that median (and than ``floor``), in ``pool``'s order; all of the kept ones not on
    the border when fewer than 3 remain."""
    k = len(kept)
    if k < 3:
        return kept
    inner = np.empty(k, dtype=kept.dtype)
    d = np.empty(k)
    count = 0
    for m in range(k):
        if not border[kept[m]]:
            inner[count] = kept[m]
            d[count] = dist[kept[m]]
            count += 1
    if count < 3:
        return kept
    middle = np.median(d[:count])
    if middle > near:  # far off: the kept pairs but the X84 outliers (Hampel: beyond median + 5.2 MAD)
        limit, pool = middle + x84 * np.median(np.abs(d[:count] - middle)), kept
    else:
        limit = max(sigmas * middle, floor)
    close = np.empty(len(pool), dtype=kept.dtype)
    found = 0
    for m in range(len(pool)):
        j = pool[m]
        if not border[j] and dist[j] <= limit:
            close[found] = j
            found += 1
    return close[:found] if found >= 3 else inner[:count]


@kernel
def phong_pairs(q, closest, dist, tri, v, w, faces, vertices, vertex_normals, fallback, exact, alpha):
    """``(foot (N, 3), residual (N,), direction (N, 3))``: each point's step residual measured on
    the Phong tessellation of its closest point's triangle (Boubekeur & Alexa 2008, shape factor
    ``alpha``). The closest point at barycentric ``(1 - v - w, v, w)`` of triangle ``tri`` is moved
    by ``alpha`` x the weighted sum of its offsets to the corners' tangent planes (the patch through
    the corners that meets their ``vertex_normals`` there), the direction is the interpolated
    vertex normal, the residual the point's distance to the patch's plane there and the foot the
    point moved onto that plane. Where ``exact`` is True (or the interpolated normal vanishes):
    the closest point, ``dist`` and ``fallback`` unchanged."""
    n = q.shape[0]
    foot = np.empty((n, 3))
    residual = np.empty(n)
    direction = np.empty((n, 3))
    for i in range(n):
        cx, cy, cz = closest[i, 0], closest[i, 1], closest[i, 2]
        t = tri[i]
        ox = oy = oz = 0.0  # the patch's offset from the flat triangle
        mx = my = mz = 0.0  # the interpolated normal
        if not exact[i]:
            for k in range(3):
                weight = 1.0 - v[i] - w[i] if k == 0 else (v[i] if k == 1 else w[i])
                j = faces[t, k]
                nx, ny, nz = vertex_normals[j, 0], vertex_normals[j, 1], vertex_normals[j, 2]
                h = weight * ((cx - vertices[j, 0]) * nx + (cy - vertices[j, 1]) * ny + (cz - vertices[j, 2]) * nz)
                ox, oy, oz = ox - h * nx, oy - h * ny, oz - h * nz
                mx, my, mz = mx + weight * nx, my + weight * ny, mz + weight * nz
        length = np.sqrt(mx * mx + my * my + mz * mz)
        if exact[i] or not length > 1e-12:
            foot[i, 0], foot[i, 1], foot[i, 2] = cx, cy, cz
            residual[i] = dist[i]
            direction[i, 0], direction[i, 1], direction[i, 2] = fallback[i, 0], fallback[i, 1], fallback[i, 2]
            continue
        mx, my, mz = mx / length, my / length, mz / length
        px, py, pz = cx + alpha * ox, cy + alpha * oy, cz + alpha * oz
        r = (q[i, 0] - px) * mx + (q[i, 1] - py) * my + (q[i, 2] - pz) * mz
        foot[i, 0], foot[i, 1], foot[i, 2] = q[i, 0] - r * mx, q[i, 1] - r * my, q[i, 2] - r * mz
        residual[i] = abs(r)
        direction[i, 0], direction[i, 1], direction[i, 2] = mx, my, mz
    return foot, residual, direction
