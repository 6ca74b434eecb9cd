"""An all-vs-all score matrix on disk, computed block by block and resumable.

The matrix of every probe against every gallery face is cut into blocks (a probe block x a gallery
block). ``compute_block`` scores one block from the prepared faces saved as ``.npz`` files
(``save_prepared``): it builds each gallery face's ``Surface`` once and matches every probe of the
block onto it (``core.recognition.recognition.match_scores``), so a task ships two index ranges, not
arrays. ``MatrixStore`` keeps the results in one folder as memory-mapped ``.npy`` files: the scores,
each pair's ICP status and kept share, and one byte per block that says the block is finished. A
block's values are flushed to disk before its byte is set (and the byte flushed), so a run stopped
at any point leaves only whole blocks marked done; a new run computes the others.

Nothing here needs a task engine: the blocks can be run in a loop, a process pool or a cluster.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..geometry.surface import Surface
from .recognition import Scoring, match_scores

SCORES, STATUS, KEPT, DONE, MANIFEST = "scores.npy", "status.npy", "kept.npy", "done.npy", "manifest.json"
PROBE_LIST, GALLERY_LIST = "probes.txt", "gallery.txt"
MAX_AUTO_BLOCK = 100  # FRGC v2 (4,007 scans) in 41 x 41 = 1,681 tasks


def save_prepared(path, vertices, faces) -> Path:
    """Write a prepared face (canonical frame) as ``.npz`` atomically (a temporary file renamed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, vertices=np.asarray(vertices, dtype=np.float64), faces=np.asarray(faces, dtype=np.int64))
    os.replace(tmp, path)
    return path


def load_prepared(path) -> tuple[np.ndarray, np.ndarray]:
    with np.load(path) as data:
        return data["vertices"], data["faces"]


def auto_block(probes: int, gallery: int, workers: int) -> int:
    """Block side for about 16 tasks per worker (load balance near the end of a run), at most
    ``MAX_AUTO_BLOCK`` (a few thousand tasks for FRGC v2 on any number of workers)."""
    side = math.ceil(math.sqrt(probes * gallery / (16 * max(1, workers))))
    return int(min(MAX_AUTO_BLOCK, max(1, side)))


@dataclass(frozen=True)
class MatrixSpec:
    """What a stored matrix is of: the prepared files (relative to the store), how a pair is scored,
    the block side. A store is resumed only by a run with the same spec."""

    probes: tuple
    gallery: tuple
    p_rate: float | str
    icp_options: dict
    block: int
    fingerprint: str  # hash of the prepared files' bytes, so changed inputs are never mixed in

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.probes), len(self.gallery)

    @property
    def grid(self) -> tuple[int, int]:
        return math.ceil(len(self.probes) / self.block), math.ceil(len(self.gallery) / self.block)


def fingerprint(paths) -> str:
    """SHA-256 over the bytes of ``paths`` in order (prepared faces are small)."""
    h = hashlib.sha256()
    for p in paths:
        h.update(Path(p).read_bytes())
        h.update(b"\0")
    return h.hexdigest()


class MatrixStore:
    """The folder of one matrix: ``scores.npy`` (float64, NaN until computed), ``status.npy`` (int8,
    index into ``core.registration.icp.STATUSES``, -1 until computed), ``kept.npy`` (float64 kept
    share of the pairs), ``done.npy`` (uint8 per block), ``manifest.json`` (the ``MatrixSpec``) and
    ``probes.txt`` / ``gallery.txt`` (the prepared files, one a line, relative to the folder)."""

    def __init__(self, folder, spec: MatrixSpec):
        self.folder = Path(folder)
        self.spec = spec
        manifest = self.folder / MANIFEST
        if manifest.exists():
            old, new = json.loads(manifest.read_text()), json.loads(json.dumps(asdict(spec)))
            if old != new:
                diff = sorted(k for k in new if old.get(k) != new[k])
                raise ValueError(f"{self.folder} holds the matrix of another run (different {', '.join(diff)}): "
                                 f"use a new output folder, or delete {manifest} to start over")
        else:
            self._create()
        self.scores = np.lib.format.open_memmap(self.folder / SCORES, mode="r+")
        self.status = np.lib.format.open_memmap(self.folder / STATUS, mode="r+")
        self.kept = np.lib.format.open_memmap(self.folder / KEPT, mode="r+")
        self.done = np.lib.format.open_memmap(self.folder / DONE, mode="r+")

    def _create(self):
        """Every file under a temporary name, renamed; the manifest last (it says the store exists)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        shape, grid = self.spec.shape, self.spec.grid
        for name, dtype, fill, size in ((SCORES, np.float64, np.nan, shape), (STATUS, np.int8, -1, shape),
                                        (KEPT, np.float64, np.nan, shape), (DONE, np.uint8, 0, grid)):
            tmp = self.folder / (name + ".tmp")
            array = np.lib.format.open_memmap(tmp, mode="w+", dtype=dtype, shape=size)
            array[...] = fill
            array.flush()
            del array
            os.replace(tmp, self.folder / name)
        for name, paths in ((PROBE_LIST, self.spec.probes), (GALLERY_LIST, self.spec.gallery)):
            _write_atomic(self.folder / name, "\n".join(paths) + "\n")
        _write_atomic(self.folder / MANIFEST, json.dumps(asdict(self.spec), indent=1))

    @staticmethod
    def stored_block(folder) -> int | None:
        """The block side of the matrix stored in ``folder``, None when there is none (a resumed run
        keeps it, whatever its number of workers)."""
        manifest = Path(folder) / MANIFEST
        return int(json.loads(manifest.read_text())["block"]) if manifest.exists() else None

    def blocks(self) -> list[tuple[int, int]]:
        """Every block ``(bi, bj)`` of the grid, row by row."""
        gi, gj = self.spec.grid
        return [(bi, bj) for bi in range(gi) for bj in range(gj)]

    def missing(self) -> list[tuple[int, int]]:
        """The blocks not marked done."""
        return [b for b in self.blocks() if not self.done[b]]

    def ranges(self, bi: int, bj: int) -> tuple[int, int, int, int]:
        """``(r0, r1, c0, c1)``: the probe rows and gallery columns of block ``(bi, bj)``."""
        b = self.spec.block
        p, g = self.spec.shape
        return bi * b, min(bi * b + b, p), bj * b, min(bj * b + b, g)

    def write(self, bi: int, bj: int, scores, status, kept) -> None:
        """Store a finished block: its values flushed first, then its done byte (flushed)."""
        r0, r1, c0, c1 = self.ranges(bi, bj)
        self.scores[r0:r1, c0:c1] = scores
        self.status[r0:r1, c0:c1] = status
        self.kept[r0:r1, c0:c1] = kept
        for array in (self.scores, self.status, self.kept):
            array.flush()
        self.done[bi, bj] = 1
        self.done.flush()

    @property
    def complete(self) -> bool:
        return bool(self.done.all())


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


@lru_cache(maxsize=8)
def _listed(folder: str, name: str, mtime: int) -> tuple[Path, ...]:
    root = Path(folder)
    return tuple(root / line for line in (root / name).read_text().splitlines() if line)


def prepared_paths(folder, name: str) -> tuple[Path, ...]:
    """The prepared files listed in ``folder/name`` (read once per process and list version)."""
    path = Path(folder) / name
    return _listed(str(folder), name, path.stat().st_mtime_ns)


def compute_block(folder, r0: int, r1: int, c0: int, c1: int, p_rate, icp_options=None):
    """``(scores, status, kept)``, each (r1 - r0, c1 - c0), of probes ``r0:r1`` against gallery
    faces ``c0:c1`` of the store in ``folder``; the faces are read from their prepared files.

    Each gallery face's ``Surface`` is built once and every probe of the block matched onto it; the
    values are exactly those of ``Matcher.scores`` on the same faces (the same ``match_scores``).
    """
    probe_files = prepared_paths(folder, PROBE_LIST)[r0:r1]
    gallery_files = prepared_paths(folder, GALLERY_LIST)[c0:c1]
    surfaces = [Surface(*load_prepared(f)) for f in gallery_files]
    scoring = (Scoring(p_rate),)
    scores = np.empty((len(probe_files), len(surfaces)))
    status = np.empty(scores.shape, dtype=np.int8)
    kept = np.empty(scores.shape)
    for i, f in enumerate(probe_files):
        points = load_prepared(f)[0]
        s, st, kp, _ = match_scores(points, surfaces, scoring, icp_options, details=True)
        scores[i], status[i], kept[i] = s[0], st[0], kp[0]
    return scores, status, kept


def worker_check(folder) -> int:
    """The number of prepared files a worker process can read in ``folder`` (an OSError names the
    first it cannot): run on every worker before the blocks are sent."""
    files = prepared_paths(folder, PROBE_LIST) + prepared_paths(folder, GALLERY_LIST)
    for f in (files[0], files[-1]):
        if not f.is_file():
            raise FileNotFoundError(f"prepared file {f} is not readable on this worker")
    return len(files)
