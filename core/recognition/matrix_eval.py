"""Identification and verification figures of a whole score matrix, overall and per expression subset.

The FRGC-style protocol on a (P, G) dissimilarity matrix with subject labels (and, optionally,
expression labels) for its rows and columns; ``same_scan`` (P, G) marks the pairs of a scan with
itself (the diagonal of an all-vs-all matrix), which never count.

- Verification: every other pair of the subset is a trial, genuine when both scans are of one
  subject: ROC, verification rate at FAR 0.001 and 0.01, EER (``core.recognition.metrics``).
- Identification: the gallery holds one scan per subject, the first eligible column of that subject
  (the paper's and FRGC's "first neutral scan"); the probes are the eligible rows of enrolled
  subjects that are not themselves a gallery scan; CMC to rank 20.

Subsets (with expression labels): ``all`` (every scan), ``neutral-vs-neutral`` (neutral probes
against neutral gallery scans) and ``neutral-vs-expression`` (non-neutral probes against neutral
gallery scans). A subset without genuine or impostor trials, or without probes, reports None.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .metrics import cmc, equal_error_rate, roc, verification_rate_at_far

NEUTRAL = "neutral"
CMC_RANKS = 20
FARS = (0.001, 0.01)
ROC_FARS = tuple(float(x) for x in np.logspace(-4, 0, 33))  # where the JSON samples the ROC


@dataclass(frozen=True)
class SubsetEvaluation:
    """The figures of one subset. ``cmc[k-1]``: identification rate at rank <= k (None without
    probes); ``vr_at_far``: FAR -> verification rate; ``roc_far`` / ``roc_vr``: the ROC sampled at
    ``ROC_FARS`` (the highest VR at FAR <= each); ``min_far``: 1 / impostor trials, the smallest FAR
    the subset can resolve (a VR at a smaller FAR is the VR at FAR 0)."""

    name: str
    probes: int
    gallery: int
    genuine_trials: int
    impostor_trials: int
    cmc: tuple | None
    rank1: float | None
    vr_at_far: dict | None
    eer: float | None
    min_far: float | None
    roc_far: tuple | None
    roc_vr: tuple | None


def _identification(row_subj, col_subj, rows, cols, same_scan):
    """(probe rows, gallery columns) of the identification protocol of one subset."""
    gallery = []
    seen = set()
    for j in np.flatnonzero(cols):
        if col_subj[j] not in seen:
            seen.add(col_subj[j])
            gallery.append(j)
    gallery = np.asarray(gallery, dtype=np.int64)
    enrolled = np.isin(row_subj, col_subj[gallery]) if gallery.size else np.zeros(len(row_subj), bool)
    is_gallery = same_scan[:, gallery].any(axis=1) if gallery.size else np.zeros(len(row_subj), bool)
    probes = np.flatnonzero(rows & enrolled & ~is_gallery)
    return probes, gallery


def evaluate_subset(name, scores, row_subj, col_subj, rows, cols, same_scan, max_rank: int = CMC_RANKS):
    """``SubsetEvaluation`` of the rows ``rows`` x columns ``cols`` (bool masks) of ``scores``."""
    trials = rows[:, None] & cols[None, :] & ~same_scan
    genuine = row_subj[:, None] == col_subj[None, :]
    g, i = int((trials & genuine).sum()), int((trials & ~genuine).sum())
    vr = eer = min_far = roc_far = roc_vr = None
    if g and i:
        curve = roc(scores[trials][None, :], genuine[trials][None, :])
        vr = {f: verification_rate_at_far(curve, f) for f in FARS}
        eer = equal_error_rate(curve)
        min_far = 1.0 / i
        roc_far = ROC_FARS
        roc_vr = tuple(verification_rate_at_far(curve, f) for f in ROC_FARS)
    probes, gallery = _identification(row_subj, col_subj, rows, cols, same_scan)
    curve_cmc = rank1 = None
    if probes.size:
        sub = scores[np.ix_(probes, gallery)]
        curve_cmc = tuple(float(x) for x in cmc(sub, row_subj[probes], col_subj[gallery], max_rank))
        rank1 = curve_cmc[0]
    return SubsetEvaluation(name, int(probes.size), int(gallery.size), g, i, curve_cmc, rank1, vr, eer, min_far,
                            roc_far, roc_vr)


def evaluate_matrix(scores, row_subjects, col_subjects, row_expressions=None, col_expressions=None,
                    same_scan=None, max_rank: int = CMC_RANKS) -> dict:
    """``{subset name: SubsetEvaluation}`` of a (P, G) dissimilarity matrix (module docstring).

    ``same_scan`` defaults to none excluded; the expression subsets need both expression arrays.
    ValueError for NaN scores (an unfinished matrix) or label arrays of the wrong length.
    """
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 2 or not s.size:
        raise ValueError(f"scores must be a non-empty (probes, gallery) matrix, got shape {s.shape}")
    if np.isnan(s).any():
        raise ValueError(f"the score matrix holds {int(np.isnan(s).sum())} NaN value(s): is the run finished?")
    rs, cs = np.asarray(row_subjects).astype(str), np.asarray(col_subjects).astype(str)
    if rs.shape != (s.shape[0],) or cs.shape != (s.shape[1],):
        raise ValueError(f"{len(rs)} row and {len(cs)} column subject labels for a {s.shape} matrix")
    same = np.zeros(s.shape, bool) if same_scan is None else np.asarray(same_scan, dtype=bool)
    if same.shape != s.shape:
        raise ValueError(f"same_scan has shape {same.shape}, scores {s.shape}")
    every_row, every_col = np.ones(s.shape[0], bool), np.ones(s.shape[1], bool)
    out = {"all": evaluate_subset("all", s, rs, cs, every_row, every_col, same, max_rank)}
    if row_expressions is not None and col_expressions is not None:
        re_, ce = np.asarray(row_expressions).astype(str), np.asarray(col_expressions).astype(str)
        if re_.shape != rs.shape or ce.shape != cs.shape:
            raise ValueError("expression labels must have one entry per row / column")
        neutral_cols = ce == NEUTRAL
        for name, rows in (("neutral-vs-neutral", re_ == NEUTRAL), ("neutral-vs-expression", re_ != NEUTRAL)):
            out[name] = evaluate_subset(name, s, rs, cs, rows, neutral_cols, same, max_rank)
    return out
