"""Blender mesh (and image) <-> numpy: the one place where scene data becomes arrays and back.

Reads give world-space float64 vertices (millimetres, one scene unit = 1 mm) and int64
triangles; writes take numpy arrays and store them as point-domain attributes or new objects
in the "FaceRecon" collection. Only the fast paths are used (``foreach_get``/``foreach_set``
on the ``position`` attribute and on attribute data with float32/int32 buffers): a 1M-vertex
mesh reads and writes in milliseconds.

Every function checks its input before it touches the scene, so a ValueError leaves the
scene as it was.
"""

from __future__ import annotations

import bpy
import numpy as np

COLLECTION_NAME = "FaceRecon"
POINT_COLOR_ATTRIBUTE = "fr_color"
POINT_RADIUS_ATTRIBUTE = "radius"

# Attributes Blender owns; overwriting them through write_attribute would corrupt the mesh.
_RESERVED = frozenset({"position", "sharp_face", "material_index", "radius"})


def _require_mesh_object(obj, what: str = "object"):
    if obj is None:
        raise ValueError(f"no {what} given")
    if getattr(obj, "type", None) != "MESH":
        kind = getattr(obj, "type", type(obj).__name__)
        raise ValueError(f"{what} '{getattr(obj, 'name', obj)}' is a {kind}, not a mesh")
    return obj


def _positions(mesh) -> np.ndarray:
    buf = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.attributes["position"].data.foreach_get("vector", buf)
    return buf.reshape(-1, 3)


_CHUNK = 1 << 14  # rows per block: keeps the transform's temporaries in cache (about 1.7x faster at 1M)


def _affine(points: np.ndarray, matrix: np.ndarray, dtype=np.float64) -> np.ndarray:
    """A new array ``points @ A.T + t`` of ``dtype`` for the affine part (A, t) of a 4x4 matrix.

    The product is computed in float64 block by block, so float32 storage loses nothing more.
    """
    a, t = matrix[:3, :3], matrix[:3, 3]
    if np.array_equal(a, np.eye(3)):
        out = points.astype(dtype)
        if t.any():
            out += t.astype(dtype)
        return out
    out = np.empty((len(points), 3), dtype=dtype)
    a_t = np.ascontiguousarray(a.T)
    for start in range(0, len(points), _CHUNK):
        block = np.dot(points[start:start + _CHUNK].astype(np.float64, copy=False), a_t)
        block += t
        out[start:start + _CHUNK] = block
    return out


def _triangles(mesh) -> np.ndarray:
    """(M, 3) int64 triangles; all-triangle meshes are read straight from the corner array."""
    n_poly, n_loop = len(mesh.polygons), len(mesh.loops)
    corner = mesh.attributes.get(".corner_vert")
    if n_loop == 3 * n_poly and corner is not None:  # every polygon has >= 3 corners: all triangles
        buf = np.empty(n_loop, dtype=np.int32)
        corner.data.foreach_get("value", buf)
    else:
        tris = mesh.loop_triangles
        buf = np.empty(len(tris) * 3, dtype=np.int32)
        tris.foreach_get("vertices", buf)
    return buf.reshape(-1, 3).astype(np.int64)


def world_matrix(obj) -> np.ndarray:
    """The object's world matrix as a float64 (4, 4) array (column-vector convention)."""
    return np.array(obj.matrix_world, dtype=np.float64)


def set_world_matrix(obj, rotation, translation=None) -> None:
    """Set ``obj.matrix_world`` to ``x -> R x + t``; ``rotation`` may also be a full 4x4 matrix."""
    m = np.asarray(rotation, dtype=np.float64)
    if m.shape == (3, 3):
        t = np.zeros(3) if translation is None else np.asarray(translation, dtype=np.float64)
        if t.shape != (3,):
            raise ValueError(f"translation must have shape (3,), got {t.shape}")
        full = np.eye(4)
        full[:3, :3] = m
        full[:3, 3] = t
        m = full
    elif m.shape != (4, 4) or translation is not None:
        raise ValueError(f"expected a (3, 3) rotation and a (3,) translation or one (4, 4) matrix, got {m.shape}")
    if not np.isfinite(m).all():
        raise ValueError("world matrix has NaN or infinite entries")
    from mathutils import Matrix

    obj.matrix_world = Matrix(m.tolist())


def _evaluated_source(obj, evaluated: bool, depsgraph):
    """The object whose ``data`` is read: the evaluated copy (after modifiers) or the original."""
    _require_mesh_object(obj)
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    if not evaluated:
        return obj
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    return obj.evaluated_get(depsgraph)


def read_positions(obj, evaluated: bool = True, depsgraph=None) -> np.ndarray:
    """World-space vertex positions (N, 3) float64, without the triangles (see :func:`read_mesh`)."""
    source = _evaluated_source(obj, evaluated, depsgraph)
    if len(source.data.vertices) == 0:
        raise ValueError(f"mesh '{obj.name}' is empty (no vertices)")
    return _affine(_positions(source.data), world_matrix(source))


def read_mesh(obj, evaluated: bool = True, depsgraph=None) -> tuple[np.ndarray, np.ndarray]:
    """World-space vertices (N, 3) float64 and triangles (M, 3) int64 of a mesh object.

    ``evaluated=True`` reads the mesh after modifiers (what the viewport shows); quads and
    n-gons come back triangulated (Blender's own loop triangles). Vertex order is the mesh's,
    so per-vertex results can be written back with :func:`write_attribute` when no modifier
    changes the vertex count. A mesh of loose vertices only (an imported scanner point cloud) is
    triangulated as a range image when its points, in the object's own coordinates (the scanner's),
    lie on a scanner grid (``core.geometry.range_image``). ValueError for a non-mesh object, an empty mesh or
    loose vertices that are no range image.
    """
    source = _evaluated_source(obj, evaluated, depsgraph)
    mesh = source.data
    if len(mesh.vertices) == 0:
        raise ValueError(f"mesh '{obj.name}' is empty (no vertices)")
    local = _positions(mesh)
    if len(mesh.polygons) == 0:
        from ..core.geometry.range_image import range_image_triangles

        try:
            faces = range_image_triangles(local)
        except ValueError:
            raise ValueError(
                f"mesh '{obj.name}' has {len(mesh.vertices)} vertices but no faces (loose vertices only), and they "
                "do not lie on a range scanner's grid to be triangulated as a range image"
            ) from None
        return _affine(local, world_matrix(source)), faces
    return _affine(local, world_matrix(source)), _triangles(mesh)


def read_local_mesh(obj, evaluated: bool = True, depsgraph=None) -> tuple[np.ndarray, np.ndarray]:
    """``read_mesh`` in the object's own (mesh) coordinates instead of world space: a face modelled
    in the canonical frame stays usable however its object is placed."""
    v, f = read_mesh(obj, evaluated, depsgraph)
    inverse = np.linalg.inv(world_matrix(obj))
    return v @ inverse[:3, :3].T + inverse[:3, 3], f


def read_attribute(obj, name: str) -> np.ndarray:
    """A point attribute of the object's own mesh as numpy: (N,) or (N, 3) / (N, 4)."""
    _require_mesh_object(obj)
    attr = obj.data.attributes.get(name)
    if attr is None:
        raise ValueError(f"mesh '{obj.name}' has no attribute '{name}'")
    if attr.domain != "POINT":
        raise ValueError(f"attribute '{name}' of '{obj.name}' is on the {attr.domain} domain, not POINT")
    n = len(obj.data.vertices)
    key, dtype, width = _READ_LAYOUT[attr.data_type]
    buf = np.empty(n * width, dtype=dtype)
    attr.data.foreach_get(key, buf)
    return buf if width == 1 else buf.reshape(n, width)


_READ_LAYOUT = {
    "FLOAT": ("value", np.float32, 1),
    "INT": ("value", np.int32, 1),
    "BOOLEAN": ("value", bool, 1),
    "FLOAT_VECTOR": ("vector", np.float32, 3),
    "FLOAT_COLOR": ("color", np.float32, 4),
    "BYTE_COLOR": ("color", np.float32, 4),
}


def _writable_mesh(obj, name: str, count: int):
    """The object's mesh after checking name and length; raises before anything changes."""
    _require_mesh_object(obj)
    if obj.mode == "EDIT":
        raise ValueError(f"'{obj.name}' is in Edit Mode; attributes are written in Object Mode")
    if not isinstance(name, str) or not name or name.startswith(".") or name in _RESERVED:
        raise ValueError(f"'{name}' cannot be used as an attribute name")
    mesh = obj.data
    n = len(mesh.vertices)
    if count != n:
        hint = ""
        if any(m.show_viewport for m in obj.modifiers):
            hint = " (modifiers change the evaluated vertex count; apply them or read with evaluated=False)"
        raise ValueError(f"'{obj.name}' has {n} vertices but {count} values were given{hint}")
    return mesh


def _fresh_attribute(mesh, name: str, data_type: str, color: bool = False):
    """An attribute ``name`` of ``data_type`` on the POINT domain, replacing any other of that name."""
    old = mesh.attributes.get(name)
    if old is not None:
        if old.data_type == data_type and old.domain == "POINT":
            return old
        mesh.attributes.remove(old)
    if color:
        attr = mesh.color_attributes.new(name, data_type, "POINT")
    else:
        attr = mesh.attributes.new(name, data_type, "POINT")
    if attr.name != name:  # cannot happen after the removal above; guards against 'name.001'
        mesh.attributes.remove(attr)
        raise ValueError(f"could not create attribute '{name}'")
    return attr


def write_attribute(obj, name: str, values) -> None:
    """Store per-vertex ``values`` as a POINT attribute ``name`` on the object's mesh.

    bool (N,) -> BOOLEAN, integer (N,) -> INT, float (N,) -> FLOAT, (N, 3) -> FLOAT_VECTOR.
    An existing attribute of the same name is replaced (never ``name.001``).
    """
    arr = np.asarray(values)
    if arr.ndim == 2 and arr.shape[1] == 3:
        data_type, key, buf = "FLOAT_VECTOR", "vector", arr.astype(np.float32).ravel()
    elif arr.ndim == 1 and arr.dtype == bool:
        data_type, key, buf = "BOOLEAN", "value", arr
    elif arr.ndim == 1 and np.issubdtype(arr.dtype, np.integer):
        if arr.size and (arr.min() < np.iinfo(np.int32).min or arr.max() > np.iinfo(np.int32).max):
            raise ValueError(f"attribute '{name}' values do not fit in 32-bit integers")
        data_type, key, buf = "INT", "value", arr.astype(np.int32)
    elif arr.ndim == 1 and np.issubdtype(arr.dtype, np.floating):
        data_type, key, buf = "FLOAT", "value", arr.astype(np.float32)
    else:
        raise ValueError(
            f"attribute '{name}' values must be (N,) bool/int/float or (N, 3) float, got {arr.shape} {arr.dtype}"
        )
    mesh = _writable_mesh(obj, name, arr.shape[0])
    _fresh_attribute(mesh, name, data_type).data.foreach_set(key, buf)
    mesh.update_tag()


def write_color_attribute(obj, name: str, rgba, active: bool = True) -> None:
    """Store per-vertex colours (N, 4) or (N, 3) linear RGB(A) as a FLOAT_COLOR POINT attribute.

    ``active=True`` makes it the active and the render colour attribute, so solid shading in
    'Attribute' colour mode and materials without an explicit name show it.
    """
    arr = np.asarray(rgba, dtype=np.float32)
    if arr.ndim != 2 or arr.shape[1] not in (3, 4):
        raise ValueError(f"colours must have shape (N, 3) or (N, 4), got {arr.shape}")
    if arr.shape[1] == 3:
        arr = np.concatenate([arr, np.ones((len(arr), 1), np.float32)], axis=1)
    mesh = _writable_mesh(obj, name, arr.shape[0])
    attr = _fresh_attribute(mesh, name, "FLOAT_COLOR", color=True)
    attr.data.foreach_set("color", np.ascontiguousarray(arr).ravel())
    if active:
        colors = mesh.color_attributes
        colors.active_color_name = name
        index = list(colors.keys()).index(name)
        colors.render_color_index = index
    mesh.update_tag()


def write_positions(obj, vertices) -> None:
    """Move the object's own mesh vertices to world-space ``vertices`` (N, 3).

    Changes the user's mesh in place: call it only where the user asked for that.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must have shape (N, 3), got {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError("vertices have NaN or infinite coordinates")
    _require_mesh_object(obj)
    if obj.mode == "EDIT":
        raise ValueError(f"'{obj.name}' is in Edit Mode; vertices are written in Object Mode")
    mesh = obj.data
    if len(v) != len(mesh.vertices):
        raise ValueError(f"'{obj.name}' has {len(mesh.vertices)} vertices but {len(v)} positions were given")
    m = world_matrix(obj)
    local = _affine(v, np.linalg.inv(m), dtype=np.float32)
    mesh.attributes["position"].data.foreach_set("vector", local.ravel())
    mesh.update()


def read_image(image) -> np.ndarray:
    """An image datablock's pixels as (H, W, 3 or 4) float32, top row first, display (sRGB) values
    (float images in a linear colour space are converted); ValueError when it has no pixels."""
    from ..core.geometry.colormap import linear_to_srgb

    w, h = image.size
    if w == 0 or h == 0:
        raise ValueError(f"image '{image.name}' has no pixels (is its file missing?)")
    buf = np.empty(w * h * image.channels, dtype=np.float32)
    image.pixels.foreach_get(buf)
    px = buf.reshape(h, w, image.channels)[::-1]
    if image.channels == 1:
        px = np.repeat(px, 3, axis=2)
    elif image.channels == 2:
        px = np.dstack([np.repeat(px[:, :, :1], 3, axis=2), px[:, :, 1:]])
    if image.is_float and image.colorspace_settings.name in ("Linear Rec.709", "Linear", "Non-Color"):
        px = np.dstack([linear_to_srgb(px[:, :, :3], np.float32), px[:, :, 3:]])  # float images store linear light
    return np.ascontiguousarray(px[:, :, : 4 if px.shape[2] >= 4 else 3])


def write_image(name: str, rgb) -> "bpy.types.Image":
    """The packed image datablock ``name`` holding ``rgb`` (H, W, 3) uint8, top row first; an
    existing one of the same size is overwritten, one of another size replaced."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"image pixels must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    h, w = rgb.shape[:2]
    image = bpy.data.images.get(name)
    if image is not None and tuple(image.size) != (w, h):
        bpy.data.images.remove(image)
        image = None
    if image is None:
        image = bpy.data.images.new(name, w, h, alpha=False)
    rgba = np.concatenate([rgb[::-1].astype(np.float32) / 255.0, np.ones((h, w, 1), np.float32)], axis=2)
    image.pixels.foreach_set(rgba.ravel())
    image.pack()
    return image


def facerecon_collection(context_or_scene=None):
    """The scene's "FaceRecon" collection (created and linked under the scene when missing)."""
    if context_or_scene is None:
        context_or_scene = bpy.context
    scene = getattr(context_or_scene, "scene", context_or_scene)
    root = scene.collection
    for child in root.children:
        if child.name == COLLECTION_NAME:
            return child
    coll = bpy.data.collections.get(COLLECTION_NAME)
    if coll is None or coll.library is not None:
        coll = bpy.data.collections.new(COLLECTION_NAME)
    root.children.link(coll)
    return coll


def _mesh_data(name: str, vertices: np.ndarray, faces: np.ndarray | None):
    """A new mesh datablock from checked arrays (float64 positions are stored as float32)."""
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.attributes["position"].data.foreach_set("vector", vertices.astype(np.float32).ravel())
    if faces is not None and len(faces):
        n_faces = len(faces)
        mesh.loops.add(n_faces * 3)
        mesh.loops.foreach_set("vertex_index", faces.astype(np.int32).ravel())
        mesh.polygons.add(n_faces)
        mesh.polygons.foreach_set("loop_start", np.arange(0, n_faces * 3, 3, dtype=np.int32))
    mesh.update(calc_edges=True)
    return mesh


def _link_new_object(name: str, data, collection):
    if collection is None:
        collection = facerecon_collection(bpy.context)
    obj = bpy.data.objects.new(name, data)
    collection.objects.link(obj)
    return obj


def new_mesh(name: str, vertices, faces):
    """A new mesh datablock (not linked to any object) from a checked triangle mesh (V, F)."""
    from ..core.geometry.mesh import validate_mesh

    v, f = validate_mesh(vertices, faces, name=name)
    return _mesh_data(name, v, f)


def new_mesh_object(name: str, vertices, faces, collection=None):
    """A new object holding triangle mesh (V, F) with world-space vertices, identity transform."""
    return _link_new_object(name, new_mesh(name, vertices, faces), collection)


def new_point_cloud_object(name: str, points, colors=None, radius=0.5, collection=None):
    """A new point-cloud object with a ``radius`` attribute and, given ``colors``, ``fr_color``.

    Blender 5.1+ fills a PointCloud directly (``PointCloud.resize``). 5.0 cannot resize one from
    Python, so there the points go into a vertices-only mesh that ``object.convert`` turns into a
    point cloud; custom attributes carry over. ``radius`` is a scalar or (N,) array in mm.
    """
    from ..core.geometry.mesh import as_points

    p = as_points(points, f"{name} points")
    r = np.broadcast_to(np.asarray(radius, dtype=np.float32), (len(p),)) if np.ndim(radius) == 0 \
        else np.asarray(radius, dtype=np.float32)
    if r.shape != (len(p),) or not np.isfinite(r).all() or (r < 0).any():
        raise ValueError(f"radius must be a non-negative scalar or ({len(p)},) array")
    rgba = None
    if colors is not None:
        rgba = np.asarray(colors, dtype=np.float32)
        if rgba.ndim != 2 or rgba.shape[0] != len(p) or rgba.shape[1] not in (3, 4):
            raise ValueError(f"colors must have shape ({len(p)}, 3) or ({len(p)}, 4), got {rgba.shape}")
        if rgba.shape[1] == 3:
            rgba = np.concatenate([rgba, np.ones((len(p), 1), np.float32)], axis=1)

    if "resize" in bpy.types.PointCloud.bl_rna.functions:
        data = bpy.data.pointclouds.new(name)
        data.resize(len(p))
        data.attributes["position"].data.foreach_set("vector", p.astype(np.float32).ravel())
    else:
        data = _mesh_data(name, p, None)
    data.attributes.new(POINT_RADIUS_ATTRIBUTE, "FLOAT", "POINT").data.foreach_set("value", np.ascontiguousarray(r))
    if rgba is not None:
        data.color_attributes.new(POINT_COLOR_ATTRIBUTE, "FLOAT_COLOR", "POINT").data.foreach_set(
            "color", np.ascontiguousarray(rgba).ravel()
        )
    obj = _link_new_object(name, data, collection)
    if isinstance(data, bpy.types.Mesh):
        _convert_to_point_cloud(obj)
    obj.data.name = obj.name
    return obj


def remove_unused_data(data) -> None:
    """Delete a mesh or point-cloud datablock that no object uses any more (nothing for None or
    data still in use), so replaced or deleted results leave no orphan data behind."""
    if data is None or data.users:
        return
    if isinstance(data, bpy.types.Mesh):
        bpy.data.meshes.remove(data)
    elif isinstance(data, bpy.types.PointCloud):
        bpy.data.pointclouds.remove(data)


def remove_object(obj) -> None:
    """Delete ``obj``, and its data when no other object uses it."""
    data = obj.data
    bpy.data.objects.remove(obj)
    remove_unused_data(data)


def _convert_to_point_cloud(obj) -> None:
    """Turn a vertices-only mesh object into a point cloud, leaving selection and no orphan mesh."""
    view_layer = bpy.context.view_layer
    previous_active = view_layer.objects.active
    previous_selected = [o for o in view_layer.objects if o.select_get()]
    mesh = obj.data
    try:
        with bpy.context.temp_override(
            active_object=obj, object=obj, selected_objects=[obj], selected_editable_objects=[obj]
        ):
            result = bpy.ops.object.convert(target="POINTCLOUD")
        if "FINISHED" not in result or obj.type != "POINTCLOUD":
            raise RuntimeError(f"Blender could not convert '{obj.name}' to a point cloud")
    except Exception:
        remove_object(obj)
        raise
    remove_unused_data(mesh)
    obj.data.name = obj.name
    for o in view_layer.objects:
        o.select_set(o in previous_selected)
    view_layer.objects.active = previous_active
