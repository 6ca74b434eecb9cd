"""The FaceRecon sidebar tab as registered in Blender: the feature sub-panels hang under the
FaceRecon panel in a fixed order, whatever order their modules register in."""

import bpy

MAIN = "FACERECON_PT_main"
SIDEBAR_ORDER = ["Align & Crop", "Match", "Identify", "Deformation", "Photo"]


def test_sub_panels_stand_under_the_facerecon_panel_in_order(fr):
    panels = [getattr(bpy.types, n) for n in dir(bpy.types) if n.startswith("FACERECON_PT_")]
    subs = [p for p in panels if getattr(p, "bl_parent_id", "") == MAIN]
    assert sorted(p.bl_label for p in subs) == sorted(SIDEBAR_ORDER)
    orders = [p.bl_order for p in subs]
    assert len(set(orders)) == len(orders), orders  # no ties: the order does not depend on registration
    assert [p.bl_label for p in sorted(subs, key=lambda p: p.bl_order)] == SIDEBAR_ORDER
    for p in subs + [bpy.types.FACERECON_PT_main]:
        assert (p.bl_space_type, p.bl_region_type, p.bl_category) == ("VIEW_3D", "UI", "FaceRecon"), p.__name__
