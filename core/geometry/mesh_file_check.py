"""What Blender's mesh importers hide: non-finite coordinates and bad face indices, found in the file.

Blender's PLY, OBJ and STL importers read a NaN or infinite coordinate as 0.0 and drop PLY faces
whose vertex indices are negative or past the last vertex, without a word; the mesh that comes out
is then a different mesh from the file's. :func:`check_mesh_file` reads the file's own numbers
(numpy only, one pass, no bpy) and raises BadMesh (a ValueError) naming how many values are bad, so a
corrupted scan is refused instead of aligned.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import BadMesh

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_FACE_LISTS = ("vertex_indices", "vertex_index")


def check_mesh_file(path) -> None:
    """Raise BadMesh when the .ply/.obj/.stl file at ``path`` holds non-finite vertex
    coordinates (with their count) or, for PLY, faces indexing vertices that do not exist.

    Files this reader cannot parse are left to the importer (no error here)."""
    path = Path(path)
    blob = path.read_bytes()
    ext = path.suffix.lower()
    if ext == ".ply":
        coords, faces = _ply(blob)
    elif ext == ".obj":
        coords, faces = _obj(blob), None
    elif ext == ".stl":
        coords, faces = _stl(blob), None
    else:
        return
    if coords is None:
        return
    bad = int(np.count_nonzero(~np.isfinite(coords)))
    if bad:
        raise BadMesh(f"{path.name}: {bad} vertex coordinate value(s) in the file are NaN or infinite "
                         f"(of {coords.size}); Blender's importer would read them as 0")
    if faces is not None:
        index, n_vertices = faces
        wrong = (index < 0) | (index >= n_vertices)
        if wrong.any():
            rows = int(wrong.any(axis=1).sum()) if wrong.ndim == 2 else int(wrong.sum())
            raise BadMesh(f"{path.name}: {rows} face(s) in the file index vertices outside 0..{n_vertices - 1} "
                             f"(e.g. {int(index[wrong].flat[0])}); Blender's importer would drop them")


def _ply_header(blob: bytes):
    """``(format, elements, data offset)``; elements are ``[name, count, [(prop, type or
    (count type, item type))]]``. None when the header cannot be parsed."""
    match = re.search(rb"end_header\r?\n", blob[:1 << 16])
    if not blob.startswith(b"ply") or match is None:
        return None
    fmt, elements = None, []
    for line in blob[:match.start()].decode("ascii", "replace").splitlines()[1:]:
        words = line.split()
        if not words:
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            elements.append([words[1], int(words[2]), []])
        elif words[0] == "property" and elements:
            if words[1] == "list" and len(words) == 5:
                elements[-1][2].append((words[4], (_PLY_TYPES.get(words[2]), _PLY_TYPES.get(words[3]))))
            elif len(words) == 3:
                elements[-1][2].append((words[2], _PLY_TYPES.get(words[1])))
    types = [t for e in elements for _, t in e[2]]
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian") or any(
            t is None or (isinstance(t, tuple) and None in t) for t in types):
        return None
    return fmt, elements, match.end()


def _ply(blob: bytes):
    """``(coords (N, 3), (face index array, N))`` of a PLY file; ``(None, None)`` if unreadable."""
    header = _ply_header(blob)
    if header is None:
        return None, None
    fmt, elements, offset = header
    records = _ply_ascii(blob[offset:], elements) if fmt == "ascii" else \
        _ply_binary(blob, offset, elements, "<" if fmt == "binary_little_endian" else ">")
    if records is None or "vertex" not in records:
        return None, None
    vertex = records["vertex"]
    if not all(k in vertex for k in "xyz"):
        return None, None
    coords = np.column_stack([np.asarray(vertex[k], dtype=np.float64) for k in "xyz"])
    face = records.get("face", {})
    index = next((face[k] for k in _FACE_LISTS if k in face), None)
    return coords, (None if index is None else (index, len(coords)))


def _ply_binary(blob, offset, elements, order):
    """Per element name, its properties as arrays (a list property as one (M, K) array when every
    record has K items, else a flat array of all items). None when the file is shorter than its header."""
    out = {}
    for name, count, props in elements:
        if all(not isinstance(t, tuple) for _, t in props):
            dtype = np.dtype([(p, order + t) for p, t in props])
            if offset + count * dtype.itemsize > len(blob):
                return None
            data = np.frombuffer(blob, dtype, count=count, offset=offset)
            out[name] = {p: data[p] for p, _ in props}
            offset += count * dtype.itemsize
            continue
        values, offset = _binary_with_lists(blob, offset, count, props, order)
        if values is None:
            return None
        out[name] = values
    return out


def _binary_with_lists(blob, offset, count, props, order):
    """Records with list properties: one vectorised read when all lists have the first record's
    length (triangle meshes), else a record-by-record walk."""
    first = {}
    at = offset
    for p, t in props:  # the first record fixes the candidate layout
        if isinstance(t, tuple):
            n = int(np.frombuffer(blob, order + t[0], 1, at)[0]) if at + np.dtype(t[0]).itemsize <= len(blob) else -1
            if n < 0:
                return None, offset
            first[p] = n
            at += np.dtype(t[0]).itemsize + n * np.dtype(t[1]).itemsize
        else:
            at += np.dtype(t).itemsize
    fields = []
    for p, t in props:
        if isinstance(t, tuple):
            fields += [(p + "#n", order + t[0]), (p, order + t[1], (first[p],))]
        else:
            fields.append((p, order + t))
    dtype = np.dtype(fields)
    if count and offset + count * dtype.itemsize <= len(blob):
        data = np.frombuffer(blob, dtype, count=count, offset=offset)
        if all((data[p + "#n"] == first[p]).all() for p in first):
            return {p: data[p] for p, _ in props}, offset + count * dtype.itemsize
    values = {p: [] for p, _ in props}
    for _ in range(count):
        for p, t in props:
            if isinstance(t, tuple):
                size = np.dtype(t[0]).itemsize
                if offset + size > len(blob):
                    return None, offset
                n = int(np.frombuffer(blob, order + t[0], 1, offset)[0])
                offset += size
                item = np.dtype(t[1]).itemsize
                if n < 0 or offset + n * item > len(blob):
                    return None, offset
                values[p].append(np.frombuffer(blob, order + t[1], n, offset))
                offset += n * item
            else:
                size = np.dtype(t).itemsize
                if offset + size > len(blob):
                    return None, offset
                values[p].append(np.frombuffer(blob, order + t, 1, offset))
                offset += size
    return {p: np.concatenate(v) if v else np.zeros(0) for p, v in values.items()}, offset


def _ply_ascii(body: bytes, elements):
    """ASCII records, one per line: scalar properties by column; the first list property of an
    element as its items (one (M, K) array when every line has K items)."""
    lines = body.decode("ascii", "replace").split("\n")
    lines = [line for line in lines if line.strip()]
    out, at = {}, 0
    for name, count, props in elements:
        rows = [line.split() for line in lines[at:at + count]]
        at += count
        if len(rows) < count:
            return None
        if all(not isinstance(t, tuple) for _, t in props):
            if any(len(r) < len(props) for r in rows):
                return None
            table = _floats([r[:len(props)] for r in rows]).reshape(count, len(props))
            out[name] = {p: table[:, k] for k, (p, _) in enumerate(props)}
        elif isinstance(props[0][1], tuple):  # faces: "n i0 i1 ... " per line
            out[name] = {props[0][0]: _ascii_lists(rows)}
    return out


def _ascii_lists(rows):
    widths = {len(r) for r in rows}
    if len(widths) == 1:
        table = np.array(rows, dtype=np.float64) if rows else np.zeros((0, 1))
        return table[:, 1:int(table[0, 0]) + 1] if len(table) else table[:, 1:]
    return np.array([float(x) for r in rows for x in r[1:int(float(r[0])) + 1]])


def _floats(rows) -> np.ndarray:
    """Values of text tokens as float64 ("nan", "inf" and overflowing exponents included)."""
    return np.array([float(x) for r in rows for x in r], dtype=np.float64)


def _obj(blob: bytes):
    """(N, 3) coordinates of the ``v`` lines of an OBJ file; None when a line is unreadable."""
    rows = [line.split()[1:4] for line in blob.decode("utf-8", "replace").splitlines()
            if line.startswith("v ") or line.startswith("v\t")]
    try:
        return _floats(rows).reshape(-1, 3) if all(len(r) == 3 for r in rows) else None
    except ValueError:
        return None


def _stl(blob: bytes):
    """(3M, 3) corner coordinates of a binary or ASCII STL file; None when it is neither."""
    if len(blob) >= 84:
        count = int(np.frombuffer(blob, "<u4", 1, 80)[0])
        if len(blob) == 84 + 50 * count:
            tri = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
            return np.frombuffer(blob, tri, count, 84)["v"].reshape(-1, 3).astype(np.float64)
    if not blob.lstrip().startswith(b"solid"):
        return None
    rows = re.findall(rb"vertex\s+(\S+)\s+(\S+)\s+(\S+)", blob)
    try:
        return _floats([[x.decode() for x in r] for r in rows]).reshape(-1, 3)
    except ValueError:
        return None
