"""Match Faces: partial ICP of the selected probe mesh onto the active (reference) mesh.

Select the probe, then the reference last (active), and press Match Faces in the sidebar's
FaceRecon > Match panel. The probe is moved onto the reference (its object matrix, when "Apply
Transform" is on; undo restores it) and gets these point attributes, all at the matched pose:

- ``fr_distance`` (float, mm): distance of each probe vertex to the reference surface (exact
  point-to-triangle).
- ``fr_kept`` (boolean): the pairs partial ICP kept; ``fr_kept_color``: kept grey, discarded red
  (the paper's Fig. 1b). It becomes the active colour attribute.
- ``fr_depth_difference`` (float, mm): the deformation image of the paper's Fig. 1a, the signed
  distance along the reference's (smooth) normal, positive where the probe lies in front of the
  reference; ``fr_depth_difference_color``: blue-white-red, saturated at the 99th percentile of
  the absolute values (so a few stray vertices do not wash the image out).

The report gives E, the RMS distance of the kept pairs in mm. Nothing changes when the input is
wrong or the probe has no overlap with the reference (no iteration brings it within reach).
"""

import bpy
from bpy.props import BoolProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from . import icp_settings, inputs, panel, warm_up
from .icp_settings import IcpSettings

DEPTH_COLOR_PERCENTILE = 99.0


class FaceReconMatchSettings(IcpSettings, bpy.types.PropertyGroup):
    """The Match panel's settings and the last match's figures (``Scene.facerecon_match``)."""

    steer: icp_settings.steering("OVERLAP")

    apply_transform: BoolProperty(
        name="Apply Transform", description="Move the probe object onto the reference (its object matrix)",
        default=True,
    )
    last_probe: StringProperty(name="Probe", options={"SKIP_SAVE"})
    last_reference: StringProperty(name="Reference", options={"SKIP_SAVE"})
    last_e: FloatProperty(name="E", description="RMS distance of the kept pairs (mm)")
    last_kept: FloatProperty(name="Kept", subtype="FACTOR", min=0.0, max=1.0)
    last_iterations: IntProperty(name="Iterations")
    last_converged: BoolProperty(name="Converged")
    last_depth_limit: FloatProperty(name="Depth colour limit (mm)")


def _settings(context):
    return context.scene.facerecon_match


class FACERECON_OT_match_faces(warm_up.WaitsForKernels, inputs.ObjectModeOperator, bpy.types.Operator):
    """Match the selected probe mesh onto the active reference mesh by partial ICP"""

    bl_idname = "facerecon.match_faces"
    bl_label = "Match Faces"
    poll_action = "match faces"

    def execute(self, context):
        import numpy as np

        from ..core.geometry import colormap, rigid
        from ..core.geometry.mesh import as_points, check_millimetres
        from ..core.geometry.surface import Surface
        from ..core.registration.icp import partial_icp
        from . import bridge

        settings = _settings(context)
        try:
            reference, probe = inputs.active_and_other_mesh(context, "reference", "probe")
            ref_v, ref_f = bridge.read_mesh(reference)
            points = bridge.read_positions(probe)
            inputs.same_vertex_count(probe, len(points), "probe")
            check_millimetres(ref_v, f"Reference '{reference.name}'")
            check_millimetres(as_points(points, f"Probe '{probe.name}'", min_count=3), f"Probe '{probe.name}'")
            surface = Surface(ref_v, ref_f)
            result = partial_icp(points, surface, icp_settings.p_rate(settings), **icp_settings.options(settings))
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        if not result.overlap:
            self.report(
                {"ERROR"},
                f"'{probe.name}' does not overlap '{reference.name}' (E = {result.rms:.1f} mm): "
                "move it near the reference first",
            )
            return {"CANCELLED"}

        matched = result.transform(points)
        depth = surface.signed_distances(matched)
        limit = float(np.percentile(np.abs(depth), DEPTH_COLOR_PERCENTILE))
        bridge.write_attribute(probe, "fr_distance", result.distances)
        bridge.write_attribute(probe, "fr_depth_difference", depth)
        bridge.write_color_attribute(probe, "fr_depth_difference_color", colormap.diverging(depth, limit=limit), active=False)
        bridge.write_attribute(probe, "fr_kept", result.kept)
        bridge.write_color_attribute(probe, "fr_kept_color", colormap.mask_colors(result.kept))
        if settings.apply_transform:
            moved = rigid.to_matrix4(result.rotation, result.translation) @ bridge.world_matrix(probe)
            bridge.set_world_matrix(probe, moved)

        settings.last_probe, settings.last_reference = probe.name, reference.name
        settings.last_e = result.rms
        settings.last_kept = result.p_rate_used
        settings.last_iterations = result.iterations
        settings.last_converged = result.converged
        settings.last_depth_limit = limit
        message = (
            f"Matched '{probe.name}' to '{reference.name}': E = {result.rms:.3f} mm on "
            f"{100 * result.p_rate_used:.0f}% of pairs, {result.iterations} iterations"
        )
        if result.converged:
            self.report({"INFO"}, message)
        else:
            self.report({"WARNING"}, message + " (stopped at the iteration limit, not converged)")
        return {"FINISHED"}


class FACERECON_PT_match(panel.SubPanel, bpy.types.Panel):
    bl_idname = "FACERECON_PT_match"
    bl_label = "Match"

    def draw(self, context):
        layout = self.property_layout()
        settings = _settings(context)
        icp_settings.draw(layout, settings)
        layout.prop(settings, "apply_transform")
        pair = inputs.selected_mesh_pair(context)
        if pair is not None:
            reference, probe = pair
            layout.label(text=f"{probe.name} onto {reference.name}", icon="SNAP_ON")
        layout.operator(FACERECON_OT_match_faces.bl_idname, icon="SNAP_ON")
        if settings.last_probe:
            box = layout.box()
            box.label(text=f"{settings.last_probe} onto {settings.last_reference}")
            box.label(text=f"E = {settings.last_e:.3f} mm, {100 * settings.last_kept:.0f}% kept")
            state = "converged" if settings.last_converged else "not converged"
            box.label(text=f"{settings.last_iterations} iterations, {state}")
            box.label(text=f"Depth colours: ±{settings.last_depth_limit:.1f} mm")


classes = (FaceReconMatchSettings, FACERECON_OT_match_faces, FACERECON_PT_match)


def register_properties():
    bpy.types.Scene.facerecon_match = PointerProperty(type=FaceReconMatchSettings)


def unregister_properties():
    del bpy.types.Scene.facerecon_match
