"""Text point files as range scanners and face databases write them: ``.xyz``, ``.txt``, ``.pts``,
``.asc``.

One point per line, ``x y z`` first, separated by whitespace or commas; further columns (normals,
colour, intensity) are ignored. Lines that do not start with three numbers (a header, a point count
as in ``.pts``, comments) are skipped. Coordinates must be finite: a NaN or inf is refused with the
count of bad values, never read as a number.
"""

from __future__ import annotations

import numpy as np

from ..errors import BadMesh

FORMATS = (".xyz", ".txt", ".pts", ".asc")


def _xyz(line: str):
    fields = line.replace(",", " ").split()
    if len(fields) < 3:
        return None
    try:
        return float(fields[0]), float(fields[1]), float(fields[2])
    except ValueError:
        return None


def read_point_text(path) -> np.ndarray:
    """Points (N, 3) float64 of a text point file; ValueError when it holds none or non-finite ones."""
    name = getattr(path, "name", str(path))
    with open(path, "r", encoding="utf-8", errors="replace") as fh:
        rows = [xyz for xyz in map(_xyz, fh) if xyz is not None]
    if not rows:
        raise BadMesh(f"{name}: no 'x y z' lines (a point per line, whitespace or comma separated)")
    points = np.array(rows, dtype=np.float64)
    bad = int((~np.isfinite(points)).sum())
    if bad:
        raise BadMesh(f"{name}: {bad} coordinate(s) are NaN or infinite")
    return points
