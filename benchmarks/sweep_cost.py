"""Cost of the expression experiment's scoring: the paper's 13 scorings of one probe-face pair, and where it goes.

One pair = ``match_scores`` of one prepared probe onto one gallery face with the paper's sweep (12
p-rates, warm-started from p = 1 down, and the single best pair; tolerance 1e-4, as
``scripts/expression_experiment.py``), index prebuilt. Data: the experiment's own kind,
``evaluation.expression_set`` on the ICT model (``--prepare truth``), ``--subjects`` x 9 scans; the pairs
are the first ``--probes`` probes (every expression) against every gallery face. Printed: CPU per pair
(median, mean), the split per p-rate (CPU and ICP steps) and the 40-subject projection (320 x 40
pairs on 2 workers at the measured 1.98x of ``benchmarks/all_vs_all.py``; at this set's share of genuine
pairs, which cost about a quarter less than impostor ones: 97.5 % of the 40-subject pairs are impostors).

``--baseline REV`` also runs git revision REV's code (``benchmarks/_revision.py``) on the same pairs in
the same process, the two alternating pair by pair, and compares: time ratio, E per scoring (median
and max relative change) and, per probe, whether its gallery order or rank-1 changed. ``--permuted``
compares instead this tree with itself on each probe's points in another order: partial ICP runs on
the points in a canonical order (``core.registration.point_order``), so every score must agree bit
for bit (before that, low p-rates moved by up to 32 %: a probe of more than 2,000 points drew its
coarse subsample by index, and low p-rates end in different local minima from slightly different
paths).

``--grids`` builds each gallery face's candidate grid first (``Surface.prepare_for_queries``, not timed):
in the 40-subject experiment every face meets 160 or more sweeps per worker and builds its own after about 5
(``surface._GRID_AFTER``: 32 certified points per triangle, a sweep certifies 12 x 2,000), while here a face meets only ``--probes`` sweeps and builds it half-way, the
build's 0.1 s inside one pair: with ``--grids`` the pairs cost what nearly all of the experiment's do.

    python benchmarks/sweep_cost.py [--subjects 5] [--seed 7] [--probes 10] [--grids] [--baseline main | --permuted]
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import time
from pathlib import Path

import numpy as np

import _cli

from facerecon.evaluation.expression_set import generate_expression_set, protocol
from facerecon.evaluation.face_model import load_face_model

OUT = Path(__file__).resolve().parent / "out"
ICT = Path(_bootstrap.SHARED_DATA) / "ict_face_model"
TOLERANCE = 1e-4  # the expression experiment's
PAIRS_40 = 320 * 40  # the paper's 40 subjects: 320 probes x 40 gallery faces
SPEEDUP_2 = 1.98  # 2 local workers (README, all-vs-all row)


class Version:
    """One revision's recognition code, its gallery surfaces and a record of its ICP calls."""

    def __init__(self, label, package, meshes, permuted=False, grids=False):
        import importlib

        self.label = label
        self.rec = importlib.import_module(f"{package}.core.recognition.recognition")
        surface = importlib.import_module(f"{package}.core.geometry.surface")
        self.surfaces = [surface.Surface(v, f) for v, f in meshes]
        for s in self.surfaces if grids else ():
            s.prepare_for_queries()
        self.sweep = self.rec.paper_sweep()
        self.permuted = permuted
        self.calls = []  # (p_rate, CPU seconds, steps) of every partial_icp run
        self._inner = self.rec.partial_icp

    def _timed(self, points, surf, p_rate=1.0, **kw):
        start = time.process_time()
        result = self._inner(points, surf, p_rate, **kw)
        self.calls.append((p_rate, time.process_time() - start, result.iterations))
        return result

    def score(self, probe, j):
        if self.permuted:
            probe = probe[np.random.default_rng(len(probe)).permutation(len(probe))]
        self.rec.partial_icp = self._timed  # records this version's runs (the module may be shared)
        try:
            start = time.process_time()
            out = self.rec.match_scores(probe, [self.surfaces[j]], self.sweep, {"tolerance": TOLERANCE},
                                        warm_start=True)[:, 0]
            return out, time.process_time() - start
        finally:
            self.rec.partial_icp = self._inner


def make_pairs(subjects, seed, probes):
    model = load_face_model(ICT)
    scans = generate_expression_set(model, subjects, seed=seed, prepare="truth")
    split = protocol([s.subject for s in scans], [s.expression for s in scans], [s.take for s in scans])
    chosen = split.probe_sets["whole"][:probes]
    gallery = [(scans[i].vertices, scans[i].faces) for i in split.gallery]
    return gallery, [scans[i].vertices for i in chosen], [scans[i].subject for i in chosen], \
        [scans[i].subject for i in split.gallery]


def per_rate(version, rates):
    """{p-rate: (mean CPU ms, mean steps)} over the recorded runs."""
    out = {}
    for p in rates:
        runs = [(t, n) for q, t, n in version.calls if q == p]
        out[p] = (1000 * float(np.mean([t for t, _ in runs])), float(np.mean([n for _, n in runs])))
    return out


def compare(new, old, labels, probe_subjects, gallery_subjects):
    """Rows (label, median |rel change|, max, probes whose order changed, probes whose rank-1 changed)."""
    rel = np.abs(new - old) / np.maximum(np.abs(old), 1e-300)
    rows = []
    for k, label in enumerate(labels):
        order = [not np.array_equal(np.argsort(new[k, i], kind="stable"), np.argsort(old[k, i], kind="stable"))
                 for i in range(new.shape[1])]
        first = [gallery_subjects[int(np.argmin(new[k, i]))] != gallery_subjects[int(np.argmin(old[k, i]))]
                 for i in range(new.shape[1])]
        rows.append((label, float(np.median(rel[k])), float(rel[k].max()), sum(order), sum(first)))
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--subjects", type=int, default=5)
    ap.add_argument("--seed", type=int, default=7, help="data seed (the experiment's own default is 0)")
    ap.add_argument("--probes", type=int, default=10)
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--baseline", help="git revision to compare with, in the same process")
    group.add_argument("--permuted", action="store_true", help="compare with this tree on permuted probe points")
    ap.add_argument("--grids", action="store_true", help="build the faces' candidate grids first (see above)")
    ap.add_argument("--json", default=str(OUT / "sweep_cost.json"))
    args = ap.parse_args()
    gallery, probes, probe_subjects, gallery_subjects = make_pairs(args.subjects, args.seed, args.probes)
    versions = [Version("this tree", "facerecon", gallery, grids=args.grids)]
    if args.baseline:
        from _revision import load_revision

        versions.append(Version(args.baseline, load_revision(args.baseline).__name__, gallery, grids=args.grids))
    elif args.permuted:
        versions.append(Version("permuted", "facerecon", gallery, permuted=True, grids=args.grids))
    labels = [s.label for s in versions[0].sweep]
    scores = [np.empty((len(labels), len(probes), len(gallery))) for _ in versions]
    seconds = [[] for _ in versions]
    versions[0].score(probes[0], 0)  # warm-up
    for v in versions:
        v.calls.clear()
    for i, probe in enumerate(probes):
        for j in range(len(gallery)):
            turn = range(len(versions)) if (i + j) % 2 == 0 else reversed(range(len(versions)))
            for a in turn:
                scores[a][:, i, j], t = versions[a].score(probe, j)
                seconds[a].append(t)
    rates = sorted({s.p_rate for s in versions[0].sweep}, reverse=True)
    pairs = len(probes) * len(gallery)
    print(f"{pairs} probe-face pairs ({len(probes)} probes x {len(gallery)} faces, {args.subjects} ICT subjects, seed "
          f"{args.seed}, prepare truth, median {int(np.median([len(p) for p in probes]))} probe points), "
          f"13 scorings each (12 ICP runs, warm start, tolerance {TOLERANCE:g}"
          f"{', candidate grids prebuilt' if args.grids else ''})")
    report = {"pairs": pairs, "subjects": args.subjects, "seed": args.seed, "grids": args.grids, "versions": {}}
    print(f"{'code':<12} {'median CPU s/pair':>18} {'mean':>7} {'40 subjects, 2 workers':>23}")
    for v, sec in zip(versions, seconds):
        projected = PAIRS_40 * float(np.mean(sec)) / SPEEDUP_2 / 60
        print(f"{v.label:<12} {np.median(sec):18.3f} {np.mean(sec):7.3f} {projected:19.1f} min")
        report["versions"][v.label] = {"median_s": float(np.median(sec)), "mean_s": float(np.mean(sec)),
                                       "projected_40_minutes": projected,
                                       "per_rate": {str(p): r for p, r in per_rate(v, rates).items()}}
    print("\nper p-rate (this tree): mean CPU ms / ICP steps per run")
    print("  ".join(f"{p:g}: {ms:.0f}/{n:.1f}" for p, (ms, n) in per_rate(versions[0], rates).items()))
    if len(versions) > 1:
        ratio = float(np.median(np.array(seconds[0]) / np.array(seconds[1])))
        print(f"\nmedian time ratio this tree / {versions[1].label}: {ratio:.3f}")
        print(f"{'scoring':<14} {'median |dE|/E':>14} {'max':>9} {'order changed':>14} {'rank-1 changed':>15}  (of {len(probes)} probes)")
        rows = compare(scores[0], scores[1], labels, probe_subjects, gallery_subjects)
        for label, med, mx, order, first in rows:
            print(f"{label:<14} {med:14.2e} {mx:9.2e} {order:>14} {first:>15}")
        report["time_ratio"] = ratio
        report["agreement"] = {label: {"median_rel": med, "max_rel": mx, "order_changed": order, "rank1_changed": first}
                               for label, med, mx, order, first in rows}
    _cli.write_json(args.json, report)


if __name__ == "__main__":
    main()
