"""Show a result colour attribute in renders and Material Preview: one shared material per attribute.

The material reads the attribute with a ``ShaderNodeAttribute`` (type GEOMETRY), so every
object that carries an attribute of that name shows its own values through the same material.
Solid shading shows the active colour attribute without any material ('Attribute' colour mode).
"""

from __future__ import annotations

import bpy


def attribute_material(attribute: str, roughness: float = 0.55):
    """The material "FaceRecon <attribute>" whose base colour is the colour attribute ``attribute``."""
    name = f"FaceRecon {attribute}"
    mat = bpy.data.materials.get(name)
    if mat is not None and mat.library is None:
        return mat
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender 4.x; 5.0 gives new materials a node tree (use_nodes is deprecated)
        mat.use_nodes = True
    tree = mat.node_tree
    tree.nodes.clear()
    source = tree.nodes.new("ShaderNodeAttribute")
    source.attribute_type = "GEOMETRY"
    source.attribute_name = attribute
    source.location = (-400, 0)
    bsdf = tree.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Roughness"].default_value = roughness
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    output.location = (300, 0)
    tree.links.new(source.outputs["Color"], bsdf.inputs["Base Color"])
    tree.links.new(bsdf.outputs["BSDF"], output.inputs["Surface"])
    return mat


def show_attribute(obj, attribute: str) -> None:
    """Give ``obj`` the material of ``attribute`` as its only material."""
    if attribute not in obj.data.attributes:
        raise ValueError(f"'{obj.name}' has no attribute '{attribute}'")
    obj.data.materials.clear()
    obj.data.materials.append(attribute_material(attribute))
