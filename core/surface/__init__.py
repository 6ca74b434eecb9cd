"""``core.surface`` kept importable (a DESIGN.md contract); the module lives in ``core.geometry.surface``.

A package rather than ``core/surface.py`` so that git follows the moved file for branches that change it.
"""

from ..geometry.surface import ClosestPointTracker, Surface, closest_on_triangles  # noqa: F401
