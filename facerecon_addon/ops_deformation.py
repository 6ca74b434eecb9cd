"""Deformation: multiscale nonrigid-deformation recovery and manifold harmonics (Cai and Da 2012).

Recover Deformation: select the scan, then the reference last (active). The deformation that
maps the reference onto the scan (``core.deformation.deformation``) is written on the reference:

- ``fr_deformation`` (FLOAT_VECTOR, mm): the field ``v`` per reference vertex, in the
  reference's object axes (``scan ~ s R (reference + v) + t``).
- ``fr_deformation_mm`` (FLOAT): its length; ``fr_deformation_color``: the length on the
  sequential colour map (the paper's Fig. 6), saturated at the 99th percentile unless a limit is set.
- optionally a new object "<reference> reconstructed" in the FaceRecon collection: the reference
  plus the field, placed on the scan (the paper's reconstructed face).

In the UI the operator runs modally with a progress bar; Esc cancels and leaves the scene as it
was. ``execute()`` (scripts, background mode) does it all at once.

Manifold Harmonics: on the active mesh, writes the k-th eigenfunction ``fr_harmonic`` (FLOAT)
with ``fr_harmonic_color`` (blue-white-red, the paper's Fig. 2) and adds "<mesh> low-pass S", the
shape rebuilt from its S lowest frequencies (Fig. 3).
"""

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty, PointerProperty,
                       StringProperty)

from ..core.deformation.options import DEFAULTS, FIELDS, FIXED_W, METHODS, WEIGHTS  # plain Python: cheap at registration
from . import inputs, panel
from .modal_job import ModalJob

COLOR_PERCENTILE = 99.0

_WEIGHT_TEXT = {  # the UI text of each of core's WEIGHTS
    "symmetric": ("Symmetric", "Vallet-Lévy symmetric cotangent weight with Voronoi areas (manifold harmonics)"),
    "cotangent": ("Cotangent", "Cotangent weight, plain graph eigenproblem"),
    "uniform": ("Uniform", "Uniform (graph) weight"),
    "distance": ("Distance", "Inverse edge length weight"),
}
_METHOD_TEXT = {  # the UI text of each of core's METHODS
    "cpd-mm": ("CPD-MM", "Multiscale: CPD on the low-pass shapes, the detail added back (the paper's method)"),
    "cpd": ("CPD", "Single-scale CPD with scale, rotation, translation and a smooth field"),
    "icp": ("ICP", "Rigid ICP, then closest points (baseline)"),
}
_FIELD_TEXT = {  # the UI text of each of core's FIELDS
    "surface": ("Surface Fit", "The CPD field refined in 3-D on the scan's surface: follows motion along the "
                "surface where the shape shows it"),
    "normal": ("Along Normals", "The EM's field along the reference's normals only"),
}
_WEIGHTS = tuple((w, *_WEIGHT_TEXT[w]) for w in WEIGHTS)
_FIELDS = tuple((f, *_FIELD_TEXT[f]) for f in FIELDS)
_METHODS = tuple((m, *_METHOD_TEXT[m]) for m in METHODS)


class FaceReconDeformationSettings(bpy.types.PropertyGroup):
    """The Deformation panel's settings and the last result (``Scene.facerecon_deformation``)."""

    method: EnumProperty(name="Method", items=_METHODS, default=DEFAULTS.method)
    bases: IntProperty(name="Bases", description="Low-frequency bases S of the multiscale split",
                       default=DEFAULTS.bases, min=1, soft_max=300)
    weight: EnumProperty(name="Weight", items=_WEIGHTS, default=DEFAULTS.weight)
    beta: FloatProperty(name="Beta", description="Kernel width of the smooth field, as a fraction of the "
                        "reference's RMS radius", default=DEFAULTS.beta, min=0.01, soft_max=3.0)
    field: EnumProperty(name="Field", items=_FIELDS, default=DEFAULTS.field)
    lam: FloatProperty(name="Lambda", description="Smoothness regularisation of the field", default=DEFAULTS.lam,
                       min=1e-3, soft_max=100.0)
    outliers: FloatProperty(name="Outliers", description="Weight w of the uniform outlier component "
                            "(used when Estimate Outliers is off)", default=FIXED_W, min=0.0, max=0.9,
                            subtype="FACTOR")
    estimate_outliers: BoolProperty(name="Estimate Outliers", default=DEFAULTS.w == "auto",
                                    description="Estimate w in the EM (partial scans, clutter) instead of fixing it")
    max_iterations: IntProperty(name="Iterations", description="EM iteration limit",
                                default=DEFAULTS.max_iterations, min=1, soft_max=500)
    reconstruct: BoolProperty(name="Reconstructed Face", default=True,
                              description="Add the reference plus the field, placed on the scan, as a new object")
    color_limit: FloatProperty(name="Colour Limit", default=0.0, min=0.0, unit="LENGTH",
                               description="Deformation (mm) shown saturated; 0: the 99th percentile")
    harmonic: IntProperty(name="Eigenfunction", description="Index k of the eigenfunction to show (0 = constant)",
                          default=5, min=0)
    filter_bases: IntProperty(name="Low-pass Bases", description="S for the low-pass filtered shape",
                              default=100, min=1)
    last_reference: StringProperty(options={"SKIP_SAVE"})
    last_scan: StringProperty(options={"SKIP_SAVE"})
    last_scale: FloatProperty()
    last_rotation: FloatProperty()
    last_rms: FloatProperty()
    last_max: FloatProperty()
    last_repetition: FloatProperty()
    last_iterations: IntProperty()
    last_translation: FloatVectorProperty(size=3)
    last_counterparts: FloatProperty()
    last_seconds: FloatProperty()


def _settings(context):
    return context.scene.facerecon_deformation


class FACERECON_OT_recover_deformation(ModalJob, inputs.ObjectModeOperator, bpy.types.Operator):
    """Recover the deformation that maps the active reference mesh onto the selected scan mesh"""

    bl_idname = "facerecon.recover_deformation"
    bl_label = "Recover Deformation"
    job_label = "Recover Deformation"

    # ---- the job (``ModalJob``): prepare, a generator of progress, finish

    def _prepare(self, context):
        """(reference name, scan name, progress generator) or a ValueError."""
        from ..core.deformation import deformation
        from ..core.geometry.mesh import check_millimetres
        from . import bridge

        reference, scan = inputs.active_and_other_mesh(context, "reference", "scan")
        ref_v, ref_f = bridge.read_mesh(reference)
        inputs.same_vertex_count(reference, len(ref_v), "reference")
        scan_v, scan_f = bridge.read_mesh(scan)
        check_millimetres(ref_v, f"'{reference.name}'")  # the scan may be in other units: CPD finds the scale
        s = _settings(context)
        steps = deformation.iter_recover_deformation(
            ref_v, ref_f, scan_v, scan_f, method=s.method, bases=s.bases, weight=s.weight, beta=s.beta,
            lam=s.lam, w="auto" if s.estimate_outliers else s.outliers, max_iterations=s.max_iterations,
            field=s.field)
        return reference.name, scan.name, steps, (ref_v, scan_v, scan_f)

    def _steps(self, job):
        """Yield the fraction done; the result ends up in ``self._result``. A field that bends the
        reference into another kind of surface (``core.deformation.deformation.check_plausible``) is a
        ValueError: the operator cancels and writes nothing."""
        from ..core.deformation import deformation

        steps = job[2]
        while True:
            try:
                fraction = next(steps)
            except StopIteration as stop:
                deformation.check_plausible(stop.value, *job[3])
                self._result = stop.value
                return
            yield fraction

    def _finish(self, context, job, seconds):
        import numpy as np

        from ..core.geometry import colormap, rigid
        from . import bridge

        ref_name, scan_name = job[:2]
        res = self._result
        s = _settings(context)
        reference = bpy.data.objects[ref_name]
        # world-space field -> the reference's object axes, lengths kept in mm (object scale ignored)
        basis = bridge.world_matrix(reference)[:3, :3]
        local = res.deformation @ (basis / np.linalg.norm(basis, axis=0))
        magnitude = res.magnitude
        limit = s.color_limit or float(np.percentile(magnitude, COLOR_PERCENTILE)) or 1.0
        bridge.write_attribute(reference, "fr_deformation", local)
        bridge.write_attribute(reference, "fr_deformation_mm", magnitude)
        bridge.write_color_attribute(reference, "fr_deformation_color",
                                     colormap.sequential(magnitude, vmin=0.0, vmax=limit))
        if s.reconstruct:
            bridge.new_mesh_object(f"{ref_name} reconstructed", res.reconstructed_scan,
                                   bridge.read_mesh(reference)[1], collection=bridge.facerecon_collection(context))
        s.last_reference, s.last_scan = ref_name, scan_name
        s.last_scale = res.scale
        s.last_rotation = rigid.rotation_angle_deg(res.rotation)
        s.last_rms = float(np.sqrt(np.mean(magnitude**2)))
        s.last_max = float(magnitude.max())
        s.last_repetition = res.repetition_rate
        s.last_iterations = res.iterations
        s.last_seconds = seconds
        s.last_translation = [float(x) for x in res.translation]
        s.last_counterparts = res.counterpart_share
        message = (f"Deformation of '{ref_name}' onto '{scan_name}': RMS {s.last_rms:.2f} mm, max "
                   f"{s.last_max:.2f} mm; scale {res.scale:.4f}, rotation {s.last_rotation:.2f} deg, translation "
                   f"({', '.join(f'{float(x):.2f}' for x in res.translation)}); "
                   f"{100 * res.counterpart_share:.0f} % of the reference has a counterpart; "
                   f"repetition rate {res.repetition_rate:.3f} ({seconds:.1f} s)")
        self.report({"INFO"} if res.converged else {"WARNING"},
                    message if res.converged else message + " (EM stopped at the iteration limit)")


class FACERECON_OT_manifold_harmonics(inputs.ObjectModeOperator, bpy.types.Operator):
    """Show the k-th manifold harmonic of the active mesh and add its low-pass filtered shape"""

    bl_idname = "facerecon.manifold_harmonics"
    bl_label = "Manifold Harmonics"

    def execute(self, context):
        import numpy as np

        from ..core.deformation import harmonics
        from ..core.geometry import colormap
        from . import bridge

        s = _settings(context)
        try:
            obj = inputs.active_mesh(context, "No active mesh: make the mesh to analyse the active object")
            v, f = bridge.read_mesh(obj)
            inputs.same_vertex_count(obj, len(v))
            count = max(s.harmonic + 1, s.filter_bases)
            mh = harmonics.manifold_harmonics(v, f, count, s.weight)
            low = mh.low_pass(v, s.filter_bases)
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        h = mh.bases[:, s.harmonic]
        bridge.write_attribute(obj, "fr_harmonic", h)
        bridge.write_color_attribute(obj, "fr_harmonic_color", colormap.diverging(h))
        # the filtered shape in the object's own frame, same object matrix
        inv = np.linalg.inv(bridge.world_matrix(obj))
        local = low @ inv[:3, :3].T + inv[:3, 3]
        new = bridge.new_mesh_object(f"{obj.name} low-pass {s.filter_bases}", local, f,
                                     collection=bridge.facerecon_collection(context))
        new.matrix_world = obj.matrix_world.copy()
        self.report({"INFO"}, f"'{obj.name}': eigenfunction {s.harmonic} (eigenvalue "
                              f"{mh.eigenvalues[s.harmonic]:.3g}), low-pass shape from {s.filter_bases} bases")
        return {"FINISHED"}


class FACERECON_PT_deformation(panel.SubPanel, bpy.types.Panel):
    bl_idname = "FACERECON_PT_deformation"
    bl_label = "Deformation"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.property_layout()
        s = _settings(context)
        layout.prop(s, "method")
        col = layout.column()
        col.enabled = s.method == "cpd-mm"
        col.prop(s, "bases")
        layout.prop(s, "weight")
        col = layout.column()
        col.enabled = s.method != "icp"
        col.prop(s, "beta")
        col.prop(s, "lam")
        col.prop(s, "field")
        col.prop(s, "estimate_outliers")
        sub = col.row()
        sub.active = not s.estimate_outliers
        sub.prop(s, "outliers")
        layout.prop(s, "max_iterations")
        layout.prop(s, "reconstruct")
        layout.prop(s, "color_limit")
        pair = inputs.selected_mesh_pair(context)
        if pair is not None:
            reference, scan = pair
            layout.label(text=f"{reference.name} onto {scan.name}", icon="MOD_SIMPLEDEFORM")
        layout.operator(FACERECON_OT_recover_deformation.bl_idname, icon="MOD_SIMPLEDEFORM")
        if s.last_reference:
            box = layout.box()
            box.label(text=f"{s.last_reference} onto {s.last_scan}")
            box.label(text=f"RMS {s.last_rms:.2f} mm, max {s.last_max:.2f} mm")
            box.label(text=f"scale {s.last_scale:.4f}, rotation {s.last_rotation:.2f}°")
            box.label(text="translation " + ", ".join(f"{x:.1f}" for x in s.last_translation) + " mm")
            box.label(text=f"{100 * s.last_counterparts:.0f} % of the reference has a counterpart")
            box.label(text=f"repetition {s.last_repetition:.3f}, {s.last_iterations} it, {s.last_seconds:.1f} s")
        layout.separator()
        layout.prop(s, "harmonic")
        layout.prop(s, "filter_bases")
        layout.operator(FACERECON_OT_manifold_harmonics.bl_idname, icon="FORCE_HARMONIC")


classes = (FaceReconDeformationSettings, FACERECON_OT_recover_deformation, FACERECON_OT_manifold_harmonics,
           FACERECON_PT_deformation)


def register_properties():
    bpy.types.Scene.facerecon_deformation = PointerProperty(type=FaceReconDeformationSettings)


def unregister_properties():
    del bpy.types.Scene.facerecon_deformation
