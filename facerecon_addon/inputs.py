"""What the operators check before they change anything, with the messages the user sees.

``ObjectModeOperator`` is the operator mixin (undoable, runs in Object Mode only); the selection
checks raise ValueError with a message saying what to select, which the operators report when
they cancel. Not registered by itself (no classes of its own).
"""


class ObjectModeOperator:
    """Mixin for an undoable operator that runs in Object Mode only. ``poll_action`` finishes
    the poll message "Switch to Object Mode to ..." (empty: the message stops at "Mode")."""

    bl_options = {"REGISTER", "UNDO"}
    poll_action = ""

    @classmethod
    def poll(cls, context):
        if context.mode != "OBJECT":
            cls.poll_message_set(f"Switch to Object Mode to {cls.poll_action}" if cls.poll_action
                                 else "Switch to Object Mode")
            return False
        return True


def mesh(obj, role: str = ""):
    """``obj`` when it is a mesh object; ValueError naming it (and its ``role``, e.g. "Probe") otherwise."""
    if obj.type == "POINTCLOUD":
        raise ValueError(f"{role + ' ' if role else ''}'{obj.name}' is a point cloud: convert it to a mesh first "
                         "(Object > Convert > Mesh); loose vertices on a scanner grid are triangulated as a range image")
    if obj.type != "MESH":
        kind = obj.type.lower().replace("_", " ")
        article = "an" if kind[0] in "aeiou" else "a"
        raise ValueError(f"{role + ' ' if role else ''}'{obj.name}' is {article} {kind}, not a mesh")
    return obj


def active_mesh(context, missing: str, role: str = ""):
    """The active object, a mesh; ValueError ``missing`` when there is none."""
    obj = context.active_object
    if obj is None:
        raise ValueError(missing)
    return mesh(obj, role)


def active_and_other_mesh(context, active_role: str, other_role: str):
    """``(active, other)``: the active object and the one other selected object, both meshes
    (select the other, then the active one last); ValueError saying what to select otherwise.
    Roles are lower-case nouns, e.g. ``"reference"``, ``"probe"``."""
    active = context.active_object
    if active is None or not active.select_get():
        raise ValueError(f"Select the {other_role}, then the {active_role} last (the active object)")
    others = [o for o in context.selected_objects if o != active]
    if len(others) != 1:
        raise ValueError(f"Select exactly two meshes ({other_role}, then {active_role} active); "
                         f"{len(others) + 1} selected")
    mesh(active, active_role.capitalize())
    mesh(others[0], other_role.capitalize())
    return active, others[0]


def selected_mesh_pair(context):
    """The ``(active, other)`` pair ``active_and_other_mesh`` would take, or None (for panels)."""
    try:
        return active_and_other_mesh(context, "", "")
    except ValueError:
        return None


def same_vertex_count(obj, count: int, role: str = "") -> None:
    """ValueError unless ``count`` (vertices read after modifiers) is the mesh's own vertex count,
    as per-vertex results written back onto ``obj`` need."""
    if count != len(obj.data.vertices):
        raise ValueError(f"modifiers change the vertex count of {role + ' ' if role else ''}'{obj.name}': "
                         "apply them first")
