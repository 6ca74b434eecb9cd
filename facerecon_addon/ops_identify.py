"""Identify: rank the meshes of a gallery collection by how well the active mesh (the probe) matches them.

Pick the gallery collection in the sidebar's FaceRecon > Identify panel, make the probe the active
object and press Identify. Each gallery mesh is matched by partial ICP (probe points onto the gallery
surface, the panel's p-rate or automatic overlap) and ranked by the final E (mm, lower = better);
the ranking fills the panel's list (``Scene.facerecon_identify.results``) and the best match is
selected beside the probe, which stays active. A probe that belongs to the gallery collection is
left out of its own gallery. Meshes are read in world space, so gallery and probe should already
be in one frame (run Align Face on all of them first; partial ICP refines only small offsets).

In the UI the operator runs modally (``modal_job.ModalJob``), one gallery face per step, with a
progress bar and Esc to cancel (nothing changes when cancelled); ``execute()`` (background mode,
scripts) does the whole job at once.
"""

import bpy
from bpy.props import CollectionProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from . import icp_settings, inputs, modal_job, panel


class FaceReconIdentifyMatch(bpy.types.PropertyGroup):
    """One ranked gallery face: the object's ``name`` and its score."""

    score: FloatProperty(name="E", description="Final partial-ICP registration error (mm), lower = better")
    rank: IntProperty(name="Rank")


class FaceReconIdentifySettings(icp_settings.IcpSettings, bpy.types.PropertyGroup):
    """The Identify panel's settings and the last ranking (``Scene.facerecon_identify``)."""

    steer: icp_settings.steering("KEPT")

    gallery: PointerProperty(
        name="Gallery", type=bpy.types.Collection,
        description="Collection whose meshes (children included) are the enrolled faces",
    )
    results: CollectionProperty(type=FaceReconIdentifyMatch)
    results_index: IntProperty(name="Selected Result", default=0)
    last_probe: StringProperty(name="Probe", options={"SKIP_SAVE"})
    last_seconds: FloatProperty(name="Seconds")


def _settings(context):
    return context.scene.facerecon_identify


class FACERECON_UL_identify_results(bpy.types.UIList):
    """The ranking: rank, gallery object, E."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        row.label(text=f"{item.rank}.")
        row.label(text=item.name, icon="OBJECT_DATA" if item.name in bpy.data.objects else "ERROR")
        row.label(text=f"E = {item.score:.3f} mm")


class FACERECON_OT_identify(modal_job.ModalJob, inputs.ObjectModeOperator, bpy.types.Operator):
    """Rank the gallery collection's meshes by partial-ICP error against the active mesh"""

    bl_idname = "facerecon.identify"
    bl_label = "Identify"
    job_label = "Identify"
    poll_action = "identify a face"

    # ---- the job, as a generator both execute() and modal() drive (modal_job.ModalJob)

    def _prepare(self, context):
        """(probe name, probe points, gallery names, matcher, scoring) or a ValueError."""
        from ..core.geometry.mesh import check_millimetres
        from ..core.recognition.recognition import Gallery, Matcher, Scoring, as_probe
        from . import bridge

        settings = _settings(context)
        probe = inputs.active_mesh(context, "No probe: make the face to identify the active object", "Probe")
        collection = settings.gallery
        if collection is None:
            raise ValueError("No gallery: choose the gallery collection in the Identify panel")
        members = [o for o in collection.all_objects if o.type == "MESH" and o != probe]
        if not members:
            raise ValueError(f"The gallery collection '{collection.name}' holds no mesh (besides the probe)")
        points = as_probe(bridge.read_positions(probe), f"Probe '{probe.name}'")
        check_millimetres(points, f"Probe '{probe.name}'")
        meshes = []
        for obj in members:
            try:
                meshes.append(bridge.read_mesh(obj))
                check_millimetres(meshes[-1][0], "it")
            except ValueError as exc:
                raise ValueError(f"Gallery mesh '{obj.name}': {exc}") from None
        names = [o.name for o in members]
        p_rate = icp_settings.p_rate(settings)
        scoring = Scoring(p_rate if p_rate == "auto" else round(p_rate, 6))
        matcher = Matcher(Gallery(meshes, names=names), icp_options=icp_settings.options(settings))
        return probe.name, points, names, matcher, scoring

    def _steps(self, job):
        """Yield the fraction done after each gallery face; the scores end up in ``self._scores``."""
        import numpy as np

        _, points, names, matcher, scoring = job
        self._scores = np.full(len(names), np.nan)
        for done, (_, sl, block) in enumerate(matcher.iter_blocks([points], [scoring], chunk=1), start=1):
            self._scores[sl] = block[0]
            yield done / len(names)

    def _finish(self, context, job, seconds):
        """Write the ranking, select the best match; the report."""
        import numpy as np

        probe_name, _, names, _, _ = job
        settings = _settings(context)
        order = np.argsort(self._scores, kind="stable")
        settings.results.clear()
        for rank, j in enumerate(order, start=1):
            item = settings.results.add()
            item.name, item.score, item.rank = names[j], float(self._scores[j]), rank
        settings.results_index = 0
        settings.last_probe, settings.last_seconds = probe_name, seconds
        best = bpy.data.objects.get(names[order[0]])
        probe = bpy.data.objects.get(probe_name)
        for o in context.view_layer.objects:
            o.select_set(False)
        for o in (best, probe):
            if o is not None and o.name in context.view_layer.objects:
                o.select_set(True)
        if probe is not None:
            context.view_layer.objects.active = probe
        self.report({"INFO"}, f"'{probe_name}' is closest to '{names[order[0]]}' "
                              f"(E = {self._scores[order[0]]:.3f} mm, {len(names)} gallery faces, {seconds:.1f} s)")


class FACERECON_PT_identify(panel.SubPanel, bpy.types.Panel):
    bl_idname = "FACERECON_PT_identify"
    bl_label = "Identify"

    def draw(self, context):
        layout = self.property_layout()
        settings = _settings(context)
        layout.prop(settings, "gallery")
        icp_settings.draw(layout, settings)
        active = context.active_object
        if active is not None:
            layout.label(text=f"Probe: {active.name}", icon="VIEWZOOM")
        layout.operator(FACERECON_OT_identify.bl_idname, icon="VIEWZOOM")
        if len(settings.results):
            layout.label(text=f"Ranking for {settings.last_probe} ({settings.last_seconds:.1f} s)")
            layout.template_list("FACERECON_UL_identify_results", "", settings, "results", settings,
                                 "results_index", rows=5)


classes = (
    FaceReconIdentifyMatch,
    FaceReconIdentifySettings,
    FACERECON_UL_identify_results,
    FACERECON_OT_identify,
    FACERECON_PT_identify,
)


def register_properties():
    bpy.types.Scene.facerecon_identify = PointerProperty(type=FaceReconIdentifySettings)


def unregister_properties():
    del bpy.types.Scene.facerecon_identify
