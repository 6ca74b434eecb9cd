"""The ROC (verification rate against FAR, log axis) and the CMC (to rank 20) of a matrix evaluation,
one curve per subset, side by side in one PNG (``scripts/_plot.py``)."""

from __future__ import annotations

import math

import numpy as np

import _plot


def save(path, evaluation: dict, title: str = "") -> None:
    """Write the ROC and CMC of ``{subset: SubsetEvaluation}`` (``core.recognition.matrix_eval``)."""
    rocs, cmcs = [], []
    lowest = 1e-1
    for name, sub in evaluation.items():
        if sub.roc_far is not None:
            far = np.asarray(sub.roc_far)
            keep = far >= sub.min_far  # below 1 / impostor trials the ROC says nothing
            lowest = min(lowest, float(far[keep].min()))
            vr = 100 * np.asarray(sub.roc_vr)[keep]
            label = f"{name} (VR@0.001 {100 * sub.vr_at_far[0.001]:.1f} %)"
            rocs.append((label, np.log10(far[keep]), vr))
        if sub.cmc is not None:
            cmcs.append((f"{name} (rank-1 {100 * sub.rank1:.1f} %)", np.arange(1, len(sub.cmc) + 1),
                         100 * np.asarray(sub.cmc)))
    lo = math.floor(math.log10(lowest))
    images = []
    if rocs:
        ymin = _floor10(min(float(r[2].min()) for r in rocs))
        images.append(_plot.line_chart(
            rocs, title=f"ROC {title}".strip(), xlabel="false accept rate", ylabel="verification rate (%)",
            x_range=(lo, 0), y_range=(ymin, 100), x_ticks=list(range(lo, 1)),
            y_ticks=list(np.linspace(ymin, 100, 6)), x_tick_labels=[f"1e{k}" for k in range(lo, 1)]))
    if cmcs:
        ymin = _floor10(min(float(c[2].min()) for c in cmcs))
        n = max(len(c[1]) for c in cmcs)
        images.append(_plot.line_chart(
            cmcs, title=f"CMC {title}".strip(), xlabel="rank", ylabel="identification rate (%)",
            x_range=(0.5, n + 0.5), y_range=(ymin, 100), x_ticks=[1, 5, 10, 15, 20][: 1 + n // 5],
            y_ticks=list(np.linspace(ymin, 100, 6))))
    if images:
        _plot.save_side_by_side(path, images)


def _floor10(x: float) -> float:
    """``x`` (a percentage) down to a multiple of 10, at most 90, so the axis shows the curves' spread."""
    return float(min(90.0, 10 * math.floor(x / 10)))
