"""Add > Mesh > Synthetic Face: a procedural face with known landmarks, at the 3D cursor.

The operator's properties mirror ``core.face.synthetic.FaceIdentity`` and ``FaceExpression``
field by field (defaults and limits are read from the dataclasses, so they stay in one
place); change them in the redo panel. Sizes are millimetres, one scene unit per mm. The
true landmarks are stored on the object as custom properties in object (local) coordinates:
``fr_nose_tip``, ``fr_nose_base`` and ``fr_symmetry_normal``.

New faces go to the active collection and become the active object, as Blender's own
Add-menu primitives do (they are inputs, not analysis results).
"""

from dataclasses import fields

import bpy
from bpy.props import FloatProperty, IntProperty
from bpy_extras.object_utils import AddObjectHelper, object_data_add

from . import inputs

# Imported at load time, unlike other core modules: the properties are built from its dataclasses.
from ..core.face.synthetic import FaceExpression, FaceIdentity

IDENTITY_NAMES = tuple(f.name for f in fields(FaceIdentity))
EXPRESSION_NAMES = tuple(f.name for f in fields(FaceExpression))


def _label(name: str) -> str:
    return name.replace("_", " ").title()


def _annotations() -> dict:
    props = {}
    defaults = FaceIdentity()
    for name in IDENTITY_NAMES:
        lo, hi = FaceIdentity._LIMITS[name]
        props[name] = FloatProperty(
            name=_label(name), description=f"{_label(name)} in millimetres",
            default=getattr(defaults, name), min=lo, max=hi, step=10, precision=1,
        )
    for name in EXPRESSION_NAMES:
        props[name] = FloatProperty(
            name=_label(name), description=f"Strength of the {name} expression",
            default=0.0, min=0.0, max=1.0, subtype="FACTOR",
        )
    props["n_vertices"] = IntProperty(
        name="Vertices", description="Approximate number of mesh vertices",
        default=5000, min=200, max=2_000_000, soft_max=200_000,
    )
    return props


class FACERECON_OT_face_add(inputs.ObjectModeOperator, bpy.types.Operator, AddObjectHelper):
    """Add a procedural face (millimetres, nose tip at the origin, +y up, +z out of the face)"""

    bl_idname = "facerecon.face_add"
    bl_label = "Synthetic Face"
    poll_action = "add a face"
    __annotations__ = _annotations()  # AddObjectHelper adds align, location, rotation

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "n_vertices")
        for title, names in (("Identity", IDENTITY_NAMES), ("Expression", EXPRESSION_NAMES)):
            col = layout.column(align=True)
            col.label(text=title)
            for name in names:
                col.prop(self, name)
        col = layout.column(align=True)
        col.prop(self, "align")
        col.prop(self, "location")
        col.prop(self, "rotation")

    def execute(self, context):
        from ..core.face.synthetic import synthetic_face
        from . import bridge

        try:
            identity = FaceIdentity(**{n: getattr(self, n) for n in IDENTITY_NAMES})
            expression = FaceExpression(**{n: getattr(self, n) for n in EXPRESSION_NAMES})
            face = synthetic_face(identity, expression, n_vertices=self.n_vertices)
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        mesh = bridge.new_mesh("Synthetic Face", face.vertices, face.faces)
        mesh.shade_smooth()
        obj = object_data_add(context, mesh, operator=self)
        obj["fr_nose_tip"] = face.nose_tip.tolist()
        obj["fr_nose_base"] = face.nose_base.tolist()
        obj["fr_symmetry_normal"] = face.symmetry_normal.tolist()
        return {"FINISHED"}


def _menu_entry(self, context):
    self.layout.operator(FACERECON_OT_face_add.bl_idname, text="Synthetic Face", icon="USER")


classes = (FACERECON_OT_face_add,)


def register_properties():
    """Adds the menu entry (this module owns no scene property)."""
    bpy.types.VIEW3D_MT_mesh_add.append(_menu_entry)


def unregister_properties():
    bpy.types.VIEW3D_MT_mesh_add.remove(_menu_entry)
