"""The partial-ICP paper's expression experiment (Wang et al. 2006, sec. 4): rank-1 rate per probe set for
every scoring of a p-rate sweep, and for the PCA depth-image baseline on the same split.

Inputs are prepared scans (aligned, cropped) with subject / expression / take labels; the split is
``evaluation.expression_set.protocol`` (gallery = one neutral scan per subject). Every probe is scored
against every gallery face once per scoring; each probe set's rank-1 rate is read from its rows.
The PCA is trained on all scans (gallery and probes, no labels used), see ``core.recognition.pca_baseline``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..core.recognition.metrics import identification_ranks
from ..core.recognition.pca_baseline import depth_features, fit_pca, pca_scores
from ..core.recognition.recognition import Gallery, Matcher, paper_sweep
from .expression_set import protocol


@dataclass(frozen=True)
class ExperimentResult:
    """Rank-1 rates (fractions) of the sweep and of PCA per probe set, and the raw scores.

    ``rank1[k, s]``: scoring ``labels[k]`` on probe set ``set_names[s]``; ``pca_rank1[s]``;
    ``scores`` (K, P, G) and ``pca_scores`` (P, G) over the probes ``probe_index`` (indices into the
    input scans) and the gallery ``gallery_index``.
    """

    labels: tuple
    set_names: tuple
    set_sizes: np.ndarray
    rank1: np.ndarray
    pca_rank1: np.ndarray
    pca_components: int
    pca_energy: float
    probe_index: np.ndarray = field(repr=False)
    gallery_index: np.ndarray = field(repr=False)
    scores: np.ndarray = field(repr=False)
    pca_scores: np.ndarray = field(repr=False)
    icp_seconds: float
    pca_seconds: float

    def best(self, set_name: str = "whole") -> int:
        """Index of the scoring with the highest rank-1 on ``set_name`` (the first among ties)."""
        return int(np.argmax(self.rank1[:, self.set_names.index(set_name)]))


def _rank1_per_set(scores, probe_subjects, gallery_subjects, probe_sets, probe_pos):
    """(S,) rank-1 rates of one (P, G) score matrix on each probe set."""
    first = identification_ranks(scores, probe_subjects, gallery_subjects) == 1
    return np.array([first[probe_pos[idx]].mean() for idx in probe_sets.values()])


def run_experiment(meshes, subjects, expressions, takes, scorings=None, *, workers: int = 1,
                   icp_options=None, warm_start: bool = True, pca_components: int = 40,
                   progress=None) -> ExperimentResult:
    """Run the protocol on prepared ``meshes`` [(V, F), ...] labelled by the three sequences.

    ``scorings`` default to the paper's sweep; ``progress(done, total)`` is called as probe x
    gallery blocks finish.
    """
    meshes = list(meshes)
    split = protocol(subjects, expressions, takes)
    subjects = np.asarray(subjects)
    if len(meshes) != len(subjects):
        raise ValueError(f"{len(meshes)} meshes but {len(subjects)} labels")
    scorings = tuple(paper_sweep() if scorings is None else scorings)
    probes = split.probe_sets["whole"]
    if probes.size == 0:
        raise ValueError("no probe scans: every scan is in the gallery")
    probe_pos = np.full(len(meshes), -1)
    probe_pos[probes] = np.arange(len(probes))

    start = time.perf_counter()
    gallery = Gallery([meshes[i] for i in split.gallery], labels=subjects[split.gallery])
    scores = np.full((len(scorings), len(probes), len(gallery)), np.nan)
    with Matcher(gallery, workers=workers, icp_options=dict(icp_options or {}), warm_start=warm_start) as m:
        done, total = 0, len(probes) * len(gallery)
        for i, sl, block in m.iter_blocks([meshes[j][0] for j in probes], scorings):
            scores[:, i, sl] = block
            done += len(sl)
            if progress is not None:
                progress(done, total)
    icp_seconds = time.perf_counter() - start

    start = time.perf_counter()
    features = depth_features(meshes)
    pca = fit_pca(features.vectors, n_components=pca_components)
    pca_s = pca_scores(pca, features.vectors[probes], features.vectors[split.gallery])
    pca_seconds = time.perf_counter() - start

    p_subj, g_subj = subjects[probes], subjects[split.gallery]
    rank1 = np.array([_rank1_per_set(s, p_subj, g_subj, split.probe_sets, probe_pos) for s in scores])
    return ExperimentResult(
        labels=tuple(s.label for s in scorings),
        set_names=tuple(split.probe_sets),
        set_sizes=np.array([len(v) for v in split.probe_sets.values()]),
        rank1=rank1,
        pca_rank1=_rank1_per_set(pca_s, p_subj, g_subj, split.probe_sets, probe_pos),
        pca_components=int(pca.components.shape[0]),
        pca_energy=pca.energy,
        probe_index=probes,
        gallery_index=split.gallery,
        scores=scores,
        pca_scores=pca_s,
        icp_seconds=icp_seconds,
        pca_seconds=pca_seconds,
    )
