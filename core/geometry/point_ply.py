"""Binary PLY files of coloured point clouds, written and read with numpy alone.

A point cloud has no faces, so Blender's mesh exporter is no help and importing bpy (hundreds
of MB, seconds) for one file would dwarf the work itself: a structured numpy array written
after a short ASCII header is the whole format (little-endian float32 x y z, uint8 red green
blue), and writes 128,000 points in about a millisecond.
"""

from __future__ import annotations

import numpy as np

_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])


def write_point_ply(path, points, colors=None) -> None:
    """Write ``points`` (N, 3) mm and optional ``colors`` (N, 3) in [0, 1] as a binary PLY file.

    The file's records are filled column by column and written straight from that buffer, so a
    write needs about the file's size (15 bytes a point) beyond its inputs.
    """
    from .mesh import as_points

    p = as_points(points, "points", min_count=0)
    data = np.zeros(len(p), _DTYPE)
    data["x"], data["y"], data["z"] = p[:, 0], p[:, 1], p[:, 2]
    if colors is not None:
        c = np.asarray(colors)
        if c.shape != (len(p), 3):
            raise ValueError(f"colors must have shape ({len(p)}, 3), got {c.shape}")
        for k, name in enumerate(("red", "green", "blue")):
            column = np.multiply(c[:, k], 255.0, dtype=np.float64)
            data[name] = np.clip(np.rint(column, out=column), 0, 255, out=column)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment facerecon point cloud, millimetres\n"
        f"element vertex {len(p)}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(memoryview(data).cast("B"))


def read_point_ply(path) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) float64 and colours (N, 3) uint8 of a file written by :func:`write_point_ply`."""
    with open(path, "rb") as fh:
        blob = fh.read()
    end = blob.find(b"end_header\n")
    if not blob.startswith(b"ply\n") or end < 0:
        raise ValueError(f"{path} is not a PLY file")
    header = blob[:end].decode("ascii", "replace").splitlines()
    if "format binary_little_endian 1.0" not in header:
        raise ValueError(f"{path}: only binary little-endian PLY point clouds are read here")
    counts = [line.split() for line in header if line.startswith("element vertex")]
    if len(counts) != 1 or len(counts[0]) != 3 or not counts[0][2].isdigit():
        raise ValueError(f"{path}: the PLY header has no 'element vertex COUNT' line")
    count, offset = int(counts[0][2]), end + len(b"end_header\n")
    if len(blob) - offset < count * _DTYPE.itemsize:
        raise ValueError(f"{path}: the file is shorter than its {count} points (truncated)")
    data = np.frombuffer(blob, dtype=_DTYPE, count=count, offset=offset)
    points = np.c_[data["x"], data["y"], data["z"]].astype(np.float64)
    return points, np.c_[data["red"], data["green"], data["blue"]]
