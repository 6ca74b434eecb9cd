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


def read_meshes(files) -> list:
    """``[(vertices, faces), ...]`` of ``files``; a ValueError names the file that failed."""
    from facerecon.facerecon_addon.mesh_io import load_mesh

    return [load_mesh(f) for f in files]
