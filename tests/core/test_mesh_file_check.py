"""Non-finite coordinates and PLY faces out of range are found in the file itself (bpy-free)."""

import numpy as np
import pytest

from facerecon.core.geometry.mesh_file_check import check_mesh_file

V = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 10, 1.0]])
F = np.array([[0, 1, 2], [1, 3, 2]])


def write_ply(path, v, f, binary=True, order="<", quads=False):
    fmt = {"<": "binary_little_endian", ">": "binary_big_endian"}[order] if binary else "ascii"
    header = (f"ply\nformat {fmt} 1.0\nelement vertex {len(v)}\nproperty float x\nproperty float y\n"
              f"property float z\nelement face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    with open(path, "wb") as fh:
        fh.write(header.encode())
        if not binary:
            fh.write("".join(" ".join(repr(float(x)) for x in row) + "\n" for row in v).encode())
            fh.write("".join(f"{len(r)} " + " ".join(str(int(i)) for i in r) + "\n" for r in f).encode())
            return
        fh.write(np.asarray(v, order + "f4").tobytes())
        for r in f:
            fh.write(np.uint8(len(r)).tobytes() + np.asarray(r, order + "i4").tobytes())


def write_obj(path, v, f):
    # float(): numpy 2's repr of a scalar is "np.float64(...)", not a number an OBJ reader parses
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in v]
    lines += ["f " + " ".join(str(i + 1) for i in r) for r in f]
    path.write_text("\n".join(lines) + "\n")


def write_stl(path, v, f, binary=True):
    if binary:
        tri = np.zeros(len(f), np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
        tri["v"] = v[f]
        path.write_bytes(b"\0" * 80 + np.uint32(len(f)).tobytes() + tri.tobytes())
        return
    body = "".join("facet normal 0 0 1\nouter loop\n" + "".join(f"vertex {float(a)!r} {float(b)!r} {float(c)!r}\n" for a, b, c in v[r])
                   + "endloop\nendfacet\n" for r in f)
    path.write_text(f"solid s\n{body}endsolid s\n")


WRITERS = {
    "ply-binary": lambda p, v, f: write_ply(p.with_suffix(".ply"), v, f),
    "ply-binary-big-endian": lambda p, v, f: write_ply(p.with_suffix(".ply"), v, f, order=">"),
    "ply-ascii": lambda p, v, f: write_ply(p.with_suffix(".ply"), v, f, binary=False),
    "obj": lambda p, v, f: write_obj(p.with_suffix(".obj"), v, f),
    "stl-binary": lambda p, v, f: write_stl(p.with_suffix(".stl"), v, f),
    "stl-ascii": lambda p, v, f: write_stl(p.with_suffix(".stl"), v, f, binary=False),
}
SUFFIX = {"obj": ".obj", "stl-binary": ".stl", "stl-ascii": ".stl"}


def _written(tmp_path, kind, v, f):
    WRITERS[kind](tmp_path / "m", v, f)
    return (tmp_path / "m").with_suffix(SUFFIX.get(kind, ".ply"))


@pytest.mark.parametrize("kind", WRITERS)
def test_a_clean_file_passes(tmp_path, kind):
    check_mesh_file(_written(tmp_path, kind, V, F))


@pytest.mark.parametrize("kind", WRITERS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_coordinates_are_refused_with_their_count(tmp_path, kind, bad):
    v = V.copy()
    v[1, 2] = bad
    v[3, 0] = bad
    path = _written(tmp_path, kind, v, F)
    with pytest.raises(ValueError, match="NaN or infinite") as info:
        check_mesh_file(path)
    # an STL repeats a shared corner in every triangle holding it: vertex 1 twice, vertex 3 once
    assert f" {3 if kind.startswith('stl') else 2} vertex coordinate value" in str(info.value)
    assert path.name in str(info.value)


@pytest.mark.parametrize("kind", ["ply-binary", "ply-binary-big-endian", "ply-ascii"])
@pytest.mark.parametrize("index", [-1, 4, 1000])
def test_ply_faces_out_of_range_are_refused(tmp_path, kind, index):
    f = F.copy()
    f[1, 1] = index
    with pytest.raises(ValueError, match=r"1 face\(s\) in the file index vertices outside 0..3"):
        check_mesh_file(_written(tmp_path, kind, V, f))


def test_mixed_polygons_are_read_record_by_record(tmp_path):
    path = tmp_path / "m.ply"
    write_ply(path, V, [[0, 1, 3, 2], [0, 1, 7]])
    with pytest.raises(ValueError, match=r"1 face\(s\)"):
        check_mesh_file(path)
    write_ply(path, V, [[0, 1, 3, 2], [0, 1, 2]])
    check_mesh_file(path)


def test_files_it_cannot_parse_are_left_to_the_importer(tmp_path):
    (tmp_path / "a.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n"
                                     b"property float x\nproperty float y\nproperty float z\nend_header\n\0\0")
    (tmp_path / "b.obj").write_text("v 1 2\nf 1 2 3\n")
    (tmp_path / "c.stl").write_bytes(b"not an stl at all")
    for name in ("a.ply", "b.obj", "c.stl"):
        check_mesh_file(tmp_path / name)
