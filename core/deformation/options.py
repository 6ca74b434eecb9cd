"""The deformation recovery's choices and defaults in one place: ``recover_deformation``, the
Recover Deformation operator and ``scripts/recover_deformation.py`` all read them from here.

Plain Python (no numpy or scipy at import), so the add-on can build its properties from it when
Blender registers the extension.
"""

from __future__ import annotations

from dataclasses import dataclass

METHODS = ("cpd-mm", "cpd", "icp")  # the paper's multiscale CPD, single-scale CPD, rigid ICP + closest points
FIELDS = ("surface", "normal")  # the CPD field refined in 3-D on the scan surface, or the EM's normal field alone
WEIGHTS = ("symmetric", "cotangent", "uniform", "distance")  # Laplacian edge weights (core.deformation.harmonics)


@dataclass(frozen=True)
class DeformationOptions:
    """The defaults of ``iter_recover_deformation`` (see there for what each does)."""

    method: str = "cpd-mm"
    bases: int = 30  # low-frequency bases S of cpd-mm
    weight: str = "symmetric"  # the paper's (Vallet-Levy) weight
    beta: float = 0.5  # field kernel width, fraction of the reference's RMS radius
    lam: float = 10.0  # field regularisation
    w: float | str = "auto"  # uniform outlier weight: "auto" estimates it (BCPD), a number fixes it
    rank: int | None = None  # low-rank kernel; None: exact up to 1000 EM points
    max_iterations: int = 150
    tolerance: float = 1e-5  # relative change of the EM objective
    step_tolerance: float = 5e-4  # or: registered points moved less than this share of the scan RMS radius
    min_sigma: float = 0.0
    rounds: int = 1  # field stages; the similarity is refined on the deformed reference between them (2: no gain measured)
    field: str = "surface"  # "normal": the EM's field along the reference's normals only
    fit_beta: float = 0.3  # kernel width of the 3-D surface fit (core.deformation.surface_fit), share of the RMS radius
    fit_lam: float = 1e-4  # its regularisation
    fit_eps: float = 0.001  # its point-to-point share
    sample: int = 1200  # points of each set the EM runs on (0: all); the field is then evaluated everywhere


DEFAULTS = DeformationOptions()
FIXED_W = 0.1  # the paper's fixed outlier weight, for callers that fix w instead of estimating it
