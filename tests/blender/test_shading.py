"""Result colours reach renders: a shared material reads the colour attribute by name."""

import importlib

import bpy
import numpy as np
import pytest

from helpers import PACKAGE, grid_mesh


def test_material_reads_the_named_colour_attribute(empty_scene, bridge, fr):
    shading = importlib.import_module(f"{PACKAGE}.facerecon_addon.shading")
    v, f = grid_mesh(5)
    a = bridge.new_mesh_object("a", v, f)
    b = bridge.new_mesh_object("b", v, f)
    for obj in (a, b):
        bridge.write_color_attribute(obj, "fr_score_color", np.random.default_rng(0).random((len(v), 4)))
        shading.show_attribute(obj, "fr_score_color")
    assert a.data.materials[0] == b.data.materials[0]  # one material per attribute name
    tree = a.data.materials[0].node_tree
    attr = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeAttribute")
    assert (attr.attribute_type, attr.attribute_name) == ("GEOMETRY", "fr_score_color")
    bsdf = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    assert bsdf.inputs["Base Color"].links[0].from_node == attr
    with pytest.raises(ValueError, match="no attribute"):
        shading.show_attribute(a, "fr_missing")
    assert len(a.data.materials) == 1
