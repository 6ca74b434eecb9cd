"""Test meshes shared by the core tests (the pattern of tests/blender/helpers.py): imported as
``from helpers import ...`` (pytest puts this folder on sys.path)."""

import numpy as np


def grid(n=4, step=1.0):
    """A flat n x n vertex grid in z = 0, ``step`` apart, two triangles per cell, cell by cell (row major)."""
    x, y = np.meshgrid(np.arange(n) * float(step), np.arange(n) * float(step))
    v = np.c_[x.ravel(), y.ravel(), np.zeros(n * n)]
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    f = np.stack([np.c_[a, a + 1, a + n + 1], np.c_[a, a + n + 1, a + n]], axis=1).reshape(-1, 3)
    return v, f


def lat_long_sphere(radius=80.0, n=40, polar=np.pi):
    """A latitude-longitude sphere about the origin: ``n`` rings from the +z pole to the polar angle
    ``polar`` (pi: the whole sphere, each pole a ring of coincident points; pi / 2: the upper hemisphere,
    open at the rim) and 2n points per ring."""
    th, ph = np.meshgrid(np.linspace(0, polar, n), np.linspace(0, 2 * np.pi, 2 * n, endpoint=False), indexing="ij")
    v = radius * np.c_[(np.sin(th) * np.cos(ph)).ravel(), (np.sin(th) * np.sin(ph)).ravel(), np.cos(th).ravel()]
    i, j = np.meshgrid(np.arange(n - 1), np.arange(2 * n), indexing="ij")
    a = (i * 2 * n + j).ravel()
    b = (i * 2 * n + (j + 1) % (2 * n)).ravel()
    f = np.stack([np.c_[a, b, b + 2 * n], np.c_[a, b + 2 * n, a + 2 * n]], axis=1).reshape(-1, 3)
    return v, f


def renumbered(vertices, faces, rng):
    """The mesh with its vertices and triangles shuffled (corners rotated too): ``(v, f, perm)``,
    vertex i of the copy being vertex ``perm[i]`` of the input."""
    perm = rng.permutation(len(vertices))
    rank = np.empty_like(perm)
    rank[perm] = np.arange(len(perm))
    return vertices[perm], rank[faces][rng.permutation(len(faces))][:, [1, 2, 0]], perm
