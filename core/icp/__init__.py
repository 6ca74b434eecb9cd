"""``core.icp`` kept importable (a DESIGN.md contract); the module lives in ``core.registration.icp``.

A package rather than ``core/icp.py`` so that git follows the moved file for branches that change it.
"""

from ..registration.icp import STATUSES, STEPS, IcpResult, partial_icp  # noqa: F401
