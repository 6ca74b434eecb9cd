"""A simulated FRGC-like set: many subjects, a few scans each, mostly neutral, prepared or raw.

FRGC v2 has 4,007 scans of 466 people, about 60 % of them neutral, the rest with expressions. Here
every subject has ``takes`` scans (default 2 neutral, 1 smile, 1 surprise: half neutral), made by
``evaluation.expression_set`` from a face model (random identity per subject, each scan its own
pose, pixel grid, noise and expression strength), in the canonical frame by the model's true
landmarks with a 1 deg / 1 mm error (``prepare="truth"``) or by the automatic alignment
(``"align"``). ``vertices`` sets the scanner's pitch so a cropped face has about that many vertices
(2.75 mm gives about 2,000, the paper's size). ``write_set`` saves the scans as
``SUBJECT_EXPRESSION_TAKE`` files and a labels CSV, the names ``scripts/all_vs_all.py`` reads.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from .expression_set import ScanSettings, generate_expression_set

FRGC_TAKES = {"neutral": 2, "smile": 1, "surprise": 1}
PAPER_PITCH_MM, PAPER_VERTICES = 2.75, 2000


def pitch_for(vertices: int) -> float:
    """Scanner pitch (mm) giving about ``vertices`` vertices in the crop (they scale as 1 / pitch^2)."""
    if vertices < 100:
        raise ValueError(f"vertices must be >= 100, got {vertices}")
    return PAPER_PITCH_MM * math.sqrt(PAPER_VERTICES / vertices)


def frgc_like_set(model, scans: int, *, takes=None, seed: int = 0, vertices: int = PAPER_VERTICES,
                  prepare: str = "truth", workers: int = 1, progress=None):
    """The first ``scans`` scans (``expression_set.Scan``) of ceil(scans / k) subjects x ``takes``,
    subject by subject; reproducible from ``seed`` whatever ``workers``."""
    takes = dict(FRGC_TAKES if takes is None else takes)
    per = sum(takes.values())
    if scans < 2 * per:
        raise ValueError(f"scans must be >= {2 * per} (two subjects of {per} scans), got {scans}")
    subjects = math.ceil(scans / per)
    settings = ScanSettings(spacing=pitch_for(vertices))
    made = generate_expression_set(model, subjects, takes, seed=seed, prepare=prepare, settings=settings,
                                   workers=workers, progress=progress)
    return made[:scans]


def write_set(folder, scans, save_mesh) -> Path:
    """Write each scan as ``folder/NAME.ply`` with ``save_mesh(path, vertices, faces)`` and the labels
    as ``folder/labels.csv`` (file, subject, expression); returns the CSV's path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for s in scans:
        save_mesh(folder / f"{s.name}.ply", s.vertices, s.faces)
    path = folder / "labels.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["file", "subject", "expression"])
        w.writerows([f"{s.name}.ply", f"s{s.subject:02d}", s.expression] for s in scans)
    return path
