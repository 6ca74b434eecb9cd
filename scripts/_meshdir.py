"""Folders of face files for the recognition scripts: every mesh (.ply/.obj/.stl) and point cloud
(.xyz/.txt/.pts/.asc, vertex-only .ply; triangulated as range images), sorted by name.

Files are read through Blender's importers (``facerecon_addon.mesh_io``, file coordinates kept).
"""

from __future__ import annotations

from pathlib import Path


def mesh_files(folder, what: str = "folder") -> list[Path]:
    """The mesh files directly inside ``folder``, sorted; OSError / ValueError when there are none."""
    from facerecon.facerecon_addon.mesh_io import INPUT_FORMATS

    path = Path(folder)
    if not path.is_dir():
        raise FileNotFoundError(f"{what} {folder}: no such folder")
    files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in INPUT_FORMATS)
    if not files:
        raise ValueError(f"{what} {folder} holds no mesh or point files ({', '.join(INPUT_FORMATS)})")
    return files


def read_scans(files, millimetres: bool = True) -> list:
    """``[mesh_io.Scan, ...]`` of ``files``, each a face in millimetres (``millimetres``:
    ``core.geometry.mesh.check_millimetres``); a ValueError names the file that failed."""
    from facerecon.core.geometry.mesh import check_millimetres
    from facerecon.facerecon_addon.mesh_io import load_scan

    scans = []
    for f in files:
        scans.append(load_scan(f))
        if millimetres:
            check_millimetres(scans[-1].vertices, Path(f).name)
    return scans


def read_meshes(files, millimetres: bool = True) -> list:
    """``[(vertices, faces), ...]`` of :func:`read_scans`."""
    return [(s.vertices, s.faces) for s in read_scans(files, millimetres)]


def distinct_stems(files, what: str = "inputs") -> None:
    """ValueError when two of ``files`` share a name without extension (``a/p0.ply`` and
    ``b/p0.ply``, ``good.ply`` and ``good.obj``): their outputs, named after the stem, would
    overwrite each other. Checked before any work."""
    seen = {}
    for f in map(Path, files):
        if f.stem in seen:
            raise ValueError(f"{what} {seen[f.stem]} and {f} share the name '{f.stem}', and their outputs "
                             f"would overwrite each other: rename one")
        seen[f.stem] = f
