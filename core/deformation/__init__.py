"""Nonrigid deformation: mesh Laplacians, manifold harmonics, multiscale deformation recovery and its measures.

May import ``core.geometry`` and ``core.registration``.
"""
