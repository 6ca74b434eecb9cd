"""Identification and verification metrics on a probe x gallery score matrix.

Plain functions of ``scores`` (P, G) and label arrays, independent of how the scores were
made (partial ICP, PCA, deformation fields ...). Scores are dissimilarities by default
(lower = better match); pass ``lower_is_better=False`` for similarities.

Ties count against the probe: a gallery entry of another identity that scores exactly as
well as the best genuine entry is ranked before it. A scorer that returns a constant
therefore gets rank G, not rank 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _as_scores(scores, lower_is_better: bool) -> np.ndarray:
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 2 or s.shape[0] == 0 or s.shape[1] == 0:
        raise ValueError(f"scores must be a non-empty (probes, gallery) matrix, got shape {s.shape}")
    if np.isnan(s).any():
        raise ValueError(f"scores hold {int(np.isnan(s).sum())} NaN value(s)")
    return s if lower_is_better else -s


def same_identity_mask(probe_labels, gallery_labels) -> np.ndarray:
    """(P, G) bool: True where probe i and gallery entry j are the same identity (genuine pairs)."""
    p = np.asarray(probe_labels)
    g = np.asarray(gallery_labels)
    if p.ndim != 1 or g.ndim != 1:
        raise ValueError("probe_labels and gallery_labels must be 1-D arrays")
    return p[:, None] == g[None, :]


def _genuine(scores: np.ndarray, probe_labels, gallery_labels) -> np.ndarray:
    mask = same_identity_mask(probe_labels, gallery_labels)
    if mask.shape != scores.shape:
        raise ValueError(
            f"labels give a {mask.shape} probe x gallery grid but scores have shape {scores.shape}"
        )
    return mask


def identification_ranks(scores, probe_labels, gallery_labels, *, lower_is_better: bool = True) -> np.ndarray:
    """Rank (1-based, int (P,)) at which each probe's identity first appears in its sorted gallery.

    Closed-set identification: every probe identity must be enrolled, otherwise ValueError.
    The rank is 1 + the number of other-identity gallery entries scoring at least as well as the
    best same-identity entry (ties count against the probe).
    """
    s = _as_scores(scores, lower_is_better)
    mask = _genuine(s, probe_labels, gallery_labels)
    missing = np.flatnonzero(~mask.any(axis=1))
    if missing.size:
        names = [str(x) for x in np.asarray(probe_labels)[missing[:5]]]
        raise ValueError(
            f"{missing.size} probe(s) have no gallery entry of their identity (e.g. {', '.join(names)})"
        )
    best_genuine = np.where(mask, s, np.inf).min(axis=1)
    better_impostors = (~mask) & (s <= best_genuine[:, None])
    return 1 + better_impostors.sum(axis=1)


def cmc(scores, probe_labels, gallery_labels, max_rank: int | None = None, *,
        lower_is_better: bool = True) -> np.ndarray:
    """Cumulative match characteristic: ``out[k-1]`` = fraction of probes identified at rank <= k.

    Length ``max_rank`` (default: the number of distinct gallery identities, where it reaches 1).
    """
    ranks = identification_ranks(scores, probe_labels, gallery_labels, lower_is_better=lower_is_better)
    if max_rank is None:
        max_rank = len(np.unique(np.asarray(gallery_labels)))
    if max_rank < 1:
        raise ValueError(f"max_rank must be >= 1, got {max_rank}")
    counts = np.bincount(np.minimum(ranks, max_rank + 1), minlength=max_rank + 2)[1:max_rank + 1]
    return np.cumsum(counts) / len(ranks)


def rank_k_rate(scores, probe_labels, gallery_labels, k: int = 1, *, lower_is_better: bool = True) -> float:
    """Fraction of probes whose identity is among the ``k`` best gallery identities (rank-k rate)."""
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    ranks = identification_ranks(scores, probe_labels, gallery_labels, lower_is_better=lower_is_better)
    return float(np.mean(ranks <= k))


@dataclass(frozen=True)
class Roc:
    """Receiver operating characteristic of a verification task.

    ``thresholds`` ascend (dissimilarity accepted when <= threshold; for similarity scores the
    thresholds are negated similarities); ``far[i]`` / ``verification_rate[i]`` are the fractions
    of impostor / genuine pairs accepted at ``thresholds[i]``. The first point is (0, 0) at -inf.
    """

    thresholds: np.ndarray
    far: np.ndarray
    verification_rate: np.ndarray
    genuine_count: int
    impostor_count: int


def roc(scores, genuine_mask, *, lower_is_better: bool = True) -> Roc:
    """ROC from all pairs of a score matrix, ``genuine_mask`` (same shape) marking same-identity pairs.

    Use ``same_identity_mask(probe_labels, gallery_labels)`` for the mask. A genuine and an
    impostor score that are equal are accepted together (one threshold per distinct score).
    """
    s = _as_scores(scores, lower_is_better)
    mask = np.asarray(genuine_mask, dtype=bool)
    if mask.shape != s.shape:
        raise ValueError(f"genuine_mask has shape {mask.shape}, scores have shape {s.shape}")
    gen = np.sort(s[mask])
    imp = np.sort(s[~mask])
    if gen.size == 0 or imp.size == 0:
        raise ValueError(
            f"a ROC needs genuine and impostor pairs; got {gen.size} genuine, {imp.size} impostor"
        )
    thresholds = np.unique(s)
    far = np.searchsorted(imp, thresholds, side="right") / imp.size
    vr = np.searchsorted(gen, thresholds, side="right") / gen.size
    return Roc(
        thresholds=np.concatenate([[-np.inf], thresholds]),
        far=np.concatenate([[0.0], far]),
        verification_rate=np.concatenate([[0.0], vr]),
        genuine_count=int(gen.size),
        impostor_count=int(imp.size),
    )


def verification_rate_at_far(curve: Roc, far: float) -> float:
    """Highest verification rate of the ROC whose false-accept rate does not exceed ``far``."""
    if not 0.0 <= far <= 1.0:
        raise ValueError(f"far must be in [0, 1], got {far}")
    return float(curve.verification_rate[curve.far <= far].max())


def equal_error_rate(curve: Roc) -> float:
    """The ROC's equal error rate: where FAR equals the false-reject rate (1 - VR), interpolated."""
    frr = 1.0 - curve.verification_rate
    diff = curve.far - frr  # rises from -1 to >= 0 along the curve
    i = int(np.argmax(diff >= 0))
    if i == 0 or diff[i] == 0:
        return float(curve.far[i])
    w = -diff[i - 1] / (diff[i] - diff[i - 1])
    return float(curve.far[i - 1] + w * (curve.far[i] - curve.far[i - 1]))
