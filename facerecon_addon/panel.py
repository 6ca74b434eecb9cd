"""The sidebar tab "FaceRecon" in the 3D viewport.

Only the parent panel lives here; each feature module adds its own sub-panel by mixing in
``SubPanel``, so a section exists exactly when its operators do. ``SUB_PANEL_ORDER`` is the one
place that says in which order the sections stand (Blender's ``bl_order``), whatever order the
feature modules register in.
"""

import bpy

PANEL_ID = "FACERECON_PT_main"
CATEGORY = "FaceRecon"

SUB_PANEL_ORDER = (
    "FACERECON_PT_align",
    "FACERECON_PT_match",
    "FACERECON_PT_identify",
    "FACERECON_PT_deformation",
    "FACERECON_PT_photo",
)


class _SidebarTab:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = CATEGORY


class SubPanel(_SidebarTab):
    """Mixin for a feature's sub-panel under the FaceRecon panel; the subclass sets ``bl_idname``
    (listed in ``SUB_PANEL_ORDER``), ``bl_label``, ``draw`` and optionally ``bl_options``."""

    bl_parent_id = PANEL_ID

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.bl_idname not in SUB_PANEL_ORDER:
            raise TypeError(f"sub-panel {cls.bl_idname} is not listed in panel.SUB_PANEL_ORDER")
        cls.bl_order = SUB_PANEL_ORDER.index(cls.bl_idname)

    def property_layout(self):
        """The panel's layout with labels left of the values and no animation decorators."""
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        return layout


class FACERECON_PT_main(_SidebarTab, bpy.types.Panel):
    bl_idname = PANEL_ID
    bl_label = "FaceRecon"

    def draw(self, context):
        layout = self.layout
        meshes = [o for o in context.selected_objects if o.type == "MESH"]
        active = context.active_object
        layout.label(text=f"Selected meshes: {len(meshes)}")
        if active is not None:
            layout.label(text=f"Active: {active.name}", icon="OBJECT_DATA")


classes = (FACERECON_PT_main,)
