"""Partial-ICP settings shared by the panels that run it (Match, Identify): the properties as a
PropertyGroup mixin, their panel rows, and their translation into ``core.registration.icp.partial_icp``
arguments. Not registered by itself (no classes of its own)."""

from bpy.props import EnumProperty, FloatProperty, IntProperty

from ..core.registration.trim import FACE_P_RATE  # numpy only: cheap at registration


def steering(default: str):
    """The ``steer`` property, whose default differs by panel (Match: by the overlap, as
    ``partial_icp``; Identify: the kept pairs, as ``core.recognition``): declared by each settings
    class. The items keep the numbers a .blend file stores (Kept Pairs 0 and Inliers 1 came first)."""
    return EnumProperty(
        name="Steering",
        description="Which point pairs compute each step (E and the kept pairs are the overlap's either way)",
        items=(
            ("OVERLAP", "By Overlap", "Inliers with an automatic overlap (rigid scans of unknown overlap), "
             "the kept pairs with a fixed p-rate", 2),
            ("KEPT", "Kept Pairs", "The kept pairs: the pose that minimises E (faces that may differ in expression)",
             0),
            ("INLIERS", "Inliers", "Every pair within the kept pairs' noise, kept or not: more accurate on rigid "
             "scans of one surface, where the trimming also cuts the noise's tail", 1),
        ),
        default=default,
    )


class IcpSettings:
    """Mixin for a PropertyGroup: kept fraction (fixed p-rate or automatic), step type, iterations;
    with ``steer`` (``steering``) the class's own."""

    overlap: EnumProperty(
        name="Overlap",
        description="How many point pairs partial ICP keeps in every iteration",
        items=(
            ("FIXED", "P-Rate", "Keep the given fraction of the closest pairs"),
            ("AUTO", "Automatic", "Choose the kept fraction in every iteration (trimmed ICP, 0.4 to 1)"),
        ),
        default="FIXED",
    )
    p_rate: FloatProperty(
        name="P-Rate", description="Fraction of the closest point pairs used for the transform and E",
        default=FACE_P_RATE, min=0.01, max=1.0, subtype="FACTOR",
    )
    step: EnumProperty(
        name="Step",
        items=(
            ("POINT_TO_PLANE", "Point to Plane", "Gauss-Newton on point-to-surface distances (fast convergence)"),
            ("POINT_TO_POINT", "Point to Point", "Least-squares fit onto the closest points (the paper's ICP)"),
        ),
        default="POINT_TO_PLANE",
    )
    max_iterations: IntProperty(name="Iterations", description="Most ICP iterations", default=50, min=1, max=1000)


def draw(layout, settings) -> None:
    """The settings' rows (the p-rate row greyed out while the overlap is automatic)."""
    layout.prop(settings, "overlap")
    row = layout.row()
    row.enabled = settings.overlap == "FIXED"
    row.prop(settings, "p_rate")
    layout.prop(settings, "step")
    layout.prop(settings, "steer")
    layout.prop(settings, "max_iterations")


def p_rate(settings):
    """The ``p_rate`` argument: the fraction, or ``"auto"``."""
    return "auto" if settings.overlap == "AUTO" else float(settings.p_rate)


def options(settings) -> dict:
    """The other ``partial_icp`` keyword arguments the settings hold."""
    from ..core.registration.icp import default_steer  # at run time: the kernels' module

    steer = default_steer(p_rate(settings)) if settings.steer == "OVERLAP" else settings.steer.lower()
    return {"step": settings.step.lower(), "steer": steer, "max_iterations": int(settings.max_iterations)}
