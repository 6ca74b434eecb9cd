"""1:N identification time: one probe against galleries of 100 and 1,000 faces of about 2,000 vertices.

Data: ICT-model faces (``evaluation.expression_set.make_scan``): random identities, re-meshed by the virtual
range scanner (2.75 mm pitch, 0.1-0.2 mm noise, small pose), placed in the canonical frame by the
true landmarks with a 1 deg / 1 mm error and cropped. Gallery: neutral scans. Probes: new scans of
randomly chosen gallery subjects with a smile, surprise or sad expression (strength 0.6-1.0).

Per gallery size and probe: the pruned ranking (``core.recognition.recognition.Pruning``: depth prefilter on
all, depth-image registration of the shortlist, full partial ICP on the best few) with 2 workers and with
1, and the exhaustive ranking (full partial ICP on every gallery face) with 2 workers. Reported: the
median wall time per probe, and on every probe whether the pruned rank-1 equals the exhaustive
rank-1 (and whether it is the probe's true subject). Enrolment (surface indexes, depth images, pool
start) happens once per gallery, outside the timing, as for a deployed gallery.

    python benchmarks/identify.py [--sizes 100 1000] [--probes 8] [--exhaustive-probes 8 4]
        [--p-rate 0.5] [--workers 2] [--json benchmarks/out/identify.json]

``--comparisons N`` measures instead the cost of one comparison of the recognition protocol: the
median CPU time (``time.process_time``, one thread) of ``partial_icp``, steered as recognition
steers it (the kept pairs, ``_revision.recognition_icp``), of one prepared probe (about
2,000 vertices) onto one prepared gallery face (its ``Surface`` index built beforehand, as enrolment
does), over N probe x gallery pairs (half of them the probe's own subject), at a fixed p-rate and
with "auto". Faces and probes come from seed 5 / 9 (the held-out split; ``--seed`` picks others,
the tuning used seed 1). ``--baseline REV`` also times git revision REV's ``partial_icp`` on the same
pairs in the same process (``benchmarks/_revision.py``, the two alternating pair by pair) and prints
the median time ratio and how far E moved:

    python benchmarks/identify.py --comparisons 60 [--p-rate 0.5] [--seed 5] [--baseline main]
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import time
from pathlib import Path

import numpy as np

import _cli

from facerecon.core.recognition.recognition import Gallery, Matcher, Pruning, Scoring
from facerecon.evaluation.expression_set import make_scan
from facerecon.evaluation.face_model import load_face_model

OUT = Path(__file__).resolve().parent / "out"
ICT = Path(_bootstrap.SHARED_DATA) / "ict_face_model"


def make_faces(model, count, seed=5):
    identities = [model.random_identity(np.random.default_rng([seed, i])) for i in range(count)]
    meshes = [make_scan(model, identities[i], "neutral", 0.0, np.random.default_rng([seed + 1, i]), "truth")[:2]
              for i in range(count)]
    return identities, meshes


def make_probes(model, identities, count, seed=9):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        subject = int(rng.integers(len(identities)))
        expression = ("smile", "surprise", "sad")[k % 3]
        v = make_scan(model, identities[subject], expression, rng.uniform(0.6, 1.0), rng, "truth")[0]
        out.append((subject, expression, v))
    return out


def timed_ranks(matcher, probes, scoring, pruning):
    rankings = [matcher.rank(v, scoring, pruning) for _, _, v in probes]
    return rankings, float(np.median([r.seconds for r in rankings]))


def comparison_pairs(model, count, seed):
    """``(gallery meshes, pairs)``: faces of ``max(2, count // 4)`` subjects and ``count`` pairs
    ``(probe points, gallery index)``, every other one a genuine pair."""
    subjects = max(2, count // 4)
    identities, meshes = make_faces(model, subjects, seed)
    probes = make_probes(model, identities, count, seed + 4)
    rng = np.random.default_rng(seed)
    return meshes, [(v, s if k % 2 == 0 else int(rng.integers(subjects))) for k, (s, _, v) in enumerate(probes)]


def comparison_cost(model, count, p_rates, seed, baseline=None, grids=True):
    """Median and 90th percentile CPU seconds of one probe-vs-gallery-face ``partial_icp``, per p-rate;
    with ``baseline`` (a git revision) also its code's, and the median time ratio and E change.
    ``grids``: the gallery faces' candidate grids are built first (``Surface.prepare_for_queries``,
    where the code has it), as a face that answers every probe of a protocol builds its own."""
    import importlib

    from _revision import load_revision, recognition_icp

    meshes, pairs = comparison_pairs(model, count, seed)
    packages = ["facerecon"]
    if baseline:
        packages.append(load_revision(baseline).__name__)
    codes = []
    for package in packages:
        surface = importlib.import_module(f"{package}.core.geometry.surface")
        icp = recognition_icp(importlib.import_module(f"{package}.core.registration.icp").partial_icp)
        surfaces = [surface.Surface(v, f) for v, f in meshes]
        if grids and hasattr(surface.Surface, "prepare_for_queries"):
            for s in surfaces:
                s.prepare_for_queries()
        codes.append((icp, surfaces))
        icp(pairs[0][0], codes[-1][1][0], p_rates[0])  # warm-up
    out = {}
    for p_rate in p_rates:
        times, statuses, rms = [[] for _ in codes], [[] for _ in codes], [[] for _ in codes]
        for k, (v, j) in enumerate(pairs):
            for a in (range(len(codes)) if k % 2 == 0 else reversed(range(len(codes)))):
                icp, surfaces = codes[a]
                start = time.process_time()
                result = icp(v, surfaces[j], p_rate)
                times[a].append(time.process_time() - start)
                statuses[a].append(result.status)
                rms[a].append(result.rms)
        row = {"median_ms": 1000 * float(np.median(times[0])), "p90_ms": 1000 * float(np.percentile(times[0], 90)),
               "converged": statuses[0].count("converged"), "count": len(times[0])}
        if baseline:
            change = np.abs(np.array(rms[0]) / np.array(rms[1]) - 1.0)
            row["baseline"] = {"median_ms": 1000 * float(np.median(times[1])),
                               "time_ratio": float(np.median(np.array(times[0]) / np.array(times[1]))),
                               "e_change_median": float(np.median(change)), "e_change_max": float(change.max())}
        out[str(p_rate)] = row
    return out, int(np.median([len(v) for v, _ in pairs])), int(np.median([len(m[0]) for m in meshes]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--probes", type=int, default=8, help="probes timed with pruning per gallery size")
    ap.add_argument("--exhaustive-probes", type=int, nargs="+", default=[8, 4],
                    help="of those, how many are also ranked exhaustively, per size")
    ap.add_argument("--p-rate", type=float, default=0.5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=str(OUT / "identify.json"))
    ap.add_argument("--comparisons", type=int, default=0, help="time N single comparisons instead (see above)")
    ap.add_argument("--seed", type=int, default=5, help="--comparisons: faces from this seed (5: held-out)")
    ap.add_argument("--baseline", help="--comparisons: also time this git revision's code, in the same process")
    ap.add_argument("--no-grids", action="store_true",
                    help="--comparisons: leave the faces' candidate grids unbuilt (a face seen by few probes)")
    args = ap.parse_args()
    model = load_face_model(ICT)
    if args.comparisons:
        cost, probe_n, face_n = comparison_cost(model, args.comparisons, [args.p_rate, "auto"], args.seed,
                                                args.baseline, grids=not args.no_grids)
        print(f"one comparison: probe of {probe_n} points onto a gallery face of {face_n} vertices (index prebuilt"
              f"{'' if args.no_grids else ', candidate grid built'}), "
              f"{args.comparisons} pairs, seed {args.seed}")
        extra = f" {args.baseline + ' ms':>14} {'ratio':>6} {'|dE|/E median / max':>20}" if args.baseline else ""
        print(f"{'p-rate':>8} {'median CPU ms':>14} {'p90 CPU ms':>11} {'converged':>10}" + extra)
        for p_rate, r in cost.items():
            line = f"{p_rate:>8} {r['median_ms']:14.1f} {r['p90_ms']:11.1f} {r['converged']:>6}/{r['count']}"
            if args.baseline:
                b = r["baseline"]
                line += f" {b['median_ms']:14.1f} {b['time_ratio']:6.3f} {b['e_change_median']:9.1e} / {b['e_change_max']:.1e}"
            print(line)
        _cli.write_json(args.json, {"comparison_cost": cost, "probe_points": probe_n, "face_vertices": face_n,
                                    "seed": args.seed})
        return
    scoring, pruning = Scoring(args.p_rate), Pruning()

    t0 = time.perf_counter()
    identities, meshes = make_faces(model, max(args.sizes))
    probes = make_probes(model, identities[: min(args.sizes)], args.probes)
    print(f"{len(meshes)} gallery faces (median {int(np.median([len(m[0]) for m in meshes]))} vertices) and "
          f"{len(probes)} probes generated in {time.perf_counter() - t0:.0f} s", flush=True)

    rows, report = [], {"p_rate": args.p_rate, "pruning": pruning, "sizes": {}}
    for size, n_exhaustive in zip(args.sizes, args.exhaustive_probes + [args.exhaustive_probes[-1]] * len(args.sizes)):
        t0 = time.perf_counter()
        gallery = Gallery(meshes[:size])
        gallery.depth  # noqa: B018 (enrol: made once per gallery)
        enrol = time.perf_counter() - t0
        shortlist, candidates = pruning.counts(size)
        with Matcher(gallery, workers=1) as single, Matcher(gallery, workers=args.workers) as pool:
            t0 = time.perf_counter()
            pool.start()
            started = time.perf_counter() - t0
            pruned, t_pruned = timed_ranks(pool, probes, scoring, pruning)
            _, t_pruned_1 = timed_ranks(single, probes, scoring, pruning)
            full, t_full = timed_ranks(pool, probes[:n_exhaustive], scoring, None)
        agree = [p.best == f.best for p, f in zip(pruned, full)]
        correct = [f.best == s for f, (s, _, _) in zip(full, probes)]
        correct_pruned = [p.best == s for p, (s, _, _) in zip(pruned, probes)]
        rows.append((size, f"pruned ({shortlist} reg., {candidates} full)", args.workers, t_pruned,
                     f"{sum(correct_pruned)}/{len(pruned)}", ""))
        rows.append((size, "pruned", 1, t_pruned_1, "", ""))
        rows.append((size, "exhaustive", args.workers, t_full, f"{sum(correct)}/{len(full)}",
                     f"{sum(agree)}/{len(agree)}"))
        report["sizes"][str(size)] = {
            "enrol_seconds": enrol, "pool_start_seconds": started,
            "pruned_median_seconds": t_pruned, "pruned_1_worker_median_seconds": t_pruned_1,
            "exhaustive_median_seconds": t_full, "speedup": t_full / t_pruned,
            "pruned_rank1_equals_exhaustive": agree, "exhaustive_rank1_correct": correct,
            "pruned_rank1_correct": correct_pruned,
            "probes": [{"subject": s, "expression": e, "pruned_best": p.best,
                        "pruned_seconds": p.seconds} for (s, e, _), p in zip(probes, pruned)],
        }
        print(f"gallery {size}: enrolment {enrol:.1f} s, pool start {started:.1f} s", flush=True)

    print(f"\nOne probe (~2k points) against N gallery faces, partial ICP p = {args.p_rate}; median of probes")
    print(f"{'N':>6}  {'method':<28} {'workers':>7} {'median s':>9} {'rank-1 correct':>15} {'= exhaustive':>13}")
    for size, method, workers, t, correct, agree in rows:
        print(f"{size:>6}  {method:<28} {workers:>7} {t:9.2f} {correct:>15} {agree:>13}")
    for size in args.sizes:
        r = report["sizes"][str(size)]
        print(f"N = {size}: pruned is {r['speedup']:.0f}x faster than exhaustive (same process, same workers)")
    _cli.write_json(args.json, report)


if __name__ == "__main__":
    main()
