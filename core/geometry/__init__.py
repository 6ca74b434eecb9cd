"""Geometry on plain arrays: the triangle surface and its closest points, mesh checks, rigid transforms,
simplification, depth images, point files and colour maps.

May import numpy, scipy and OpenCV only: every other core subpackage builds on this one.
"""
