"""Nonrigid deformation: mesh Laplacians, manifold harmonics, multiscale deformation recovery and its measures.

May import ``core.geometry`` and ``core.registration``. The method: Cai and Da, "Nonrigid-Deformation Recovery for
3D Face Recognition Using Multiscale Registration", IEEE CG&A 2012.
"""
