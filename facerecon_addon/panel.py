"""The sidebar tab "FaceRecon" in the 3D viewport.

Only the parent panel lives here; each feature module adds its own sub-panel
(``bl_parent_id = PANEL_ID``), so a section exists exactly when its operators do.
"""

import bpy

PANEL_ID = "FACERECON_PT_main"
CATEGORY = "FaceRecon"


class FACERECON_PT_main(bpy.types.Panel):
    bl_idname = PANEL_ID
    bl_label = "FaceRecon"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = CATEGORY

    def draw(self, context):
        layout = self.layout
        meshes = [o for o in context.selected_objects if o.type == "MESH"]
        active = context.active_object
        layout.label(text=f"Selected meshes: {len(meshes)}")
        if active is not None:
            layout.label(text=f"Active: {active.name}", icon="OBJECT_DATA")


classes = (FACERECON_PT_main,)
