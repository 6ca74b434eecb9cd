"""All-vs-all score matrix on Dask: 1 and 2 local workers, the same matrix as in-process Matcher.scores.

Data: a simulated FRGC-like set (``evaluation.frgc_like``) from the ICT face model, ``--scans`` scans
(subjects of 2 neutral, 1 smile, 1 surprise scans), about ``--vertices`` vertices each, in the
canonical frame by the true landmarks (1 deg / 1 mm error); seed 5 (held out: nothing here was tuned
on it). Per worker count: a fresh matrix of every scan against every scan (``scripts/_dask_blocks``,
the engine of ``scripts/all_vs_all.py``) on a LocalCluster, timed from the first block sent to the
last stored (cluster start-up outside), with the workers' CPU seconds. Then the top-left
``--check`` x ``--check`` sub-matrix is computed in this process by ``Matcher.scores`` and compared
bit for bit, and the 2-worker matrix is evaluated (``core.recognition.matrix_eval``: ROC, VR at FAR
0.001 / 0.01, EER, CMC; all, neutral-vs-neutral, neutral-vs-expression) into a JSON and a PNG.

The cost per comparison (worker CPU seconds / comparisons) projects the 300-scan matrix and FRGC v2.

    OPENBLAS_NUM_THREADS=1 python benchmarks/all_vs_all.py [--scans 64] [--vertices 2000] [--workers 1 2]
        [--check 30] [--p-rate 0.8] [--seed 5] [--out benchmarks/out/all_vs_all]
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import shutil
import time
from pathlib import Path

import numpy as np

import _cli
import _dask_blocks
import _matrix_plot

from facerecon.core.recognition.matrix_eval import evaluate_matrix
from facerecon.core.recognition.recognition import Gallery, Matcher, Scoring
from facerecon.core.recognition.score_matrix import MatrixSpec, MatrixStore, auto_block, fingerprint, save_prepared
from facerecon.core.registration.trim import FACE_P_RATE
from facerecon.evaluation.face_model import load_face_model
from facerecon.evaluation.frgc_like import frgc_like_set

ICT = _bootstrap.SHARED_DATA / "ict_face_model" / "ict_face_model.npz"
FRGC_SCANS, FRGC_WORKERS = 4007, 100


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scans", type=int, default=64)
    p.add_argument("--vertices", type=int, default=2000)
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--check", type=int, default=30, help="sub-matrix recomputed in-process by Matcher.scores")
    p.add_argument("--p-rate", type=float, default=FACE_P_RATE)
    p.add_argument("--max-iterations", type=int, default=50)
    p.add_argument("--seed", type=int, default=5)
    p.add_argument("--block", type=int, help="default: automatic for the largest worker count")
    p.add_argument("--out", default="benchmarks/out/all_vs_all")
    return p.parse_args()


def _matrix(folder, rel, spec_args, workers):
    """(scores, run stats, worker CPU seconds) of a fresh matrix on a LocalCluster of ``workers``."""
    from distributed import Client

    shutil.rmtree(folder, ignore_errors=True)
    store = MatrixStore(folder, MatrixSpec(rel, rel, *spec_args))
    with _dask_blocks.local_cluster(workers) as cluster, Client(cluster) as client:
        _dask_blocks.check_workers(client, folder)  # workers up and reading, before the clock starts
        cpu0 = client.run(time.process_time)
        stats = _dask_blocks.run_blocks(client, store, spec_args[0], spec_args[1], progress=True)
        cpu1 = client.run(time.process_time)
    cpu = sum(cpu1[w] - cpu0[w] for w in cpu1 if w in cpu0)
    return np.array(store.scores), stats, cpu


def main():
    args = parse_args()
    out = Path(args.out)
    t0 = time.perf_counter()
    scans = frgc_like_set(load_face_model(ICT), args.scans, seed=args.seed, vertices=args.vertices, workers=2)
    t_gen = time.perf_counter() - t0
    paths = [save_prepared(out / "prepared" / f"{s.name}.npz", s.vertices, s.faces) for s in scans]
    n = len(scans)
    vcount = np.array([len(s.vertices) for s in scans])
    print(f"{n} scans of {n // 4} subjects, {int(np.median(vcount))} vertices (median; {vcount.min()}-{vcount.max()}), "
          f"generated in {t_gen:.0f} s")
    options = {"max_iterations": args.max_iterations}
    block = args.block or auto_block(n, n, max(args.workers))
    spec_args = (args.p_rate, options, block, fingerprint(paths))
    runs, load = {}, {}
    for w in args.workers:
        folder = out / f"matrix-{w}w"
        rel = tuple(os.path.relpath(p, folder) for p in paths)
        runs[w] = _matrix(folder, rel, spec_args, w)
        load[w] = os.getloadavg()[1]  # the machine's 5-minute load during the run (other users' work too)
        print(f"{w} worker(s): {runs[w][1].seconds:.1f} s wall, {runs[w][2]:.1f} s worker CPU, "
              f"{runs[w][1].blocks_computed} blocks of {block} x {block}, load average {load[w]:.1f}")
    base = min(args.workers)
    m = runs[max(args.workers)][0]
    same_across = all(np.array_equal(r[0], runs[base][0]) for r in runs.values())

    k = min(args.check, n)
    meshes = [(s.vertices, s.faces) for s in scans[:k]]
    t0, c0 = time.perf_counter(), time.process_time()
    with Matcher(Gallery(meshes), icp_options=options) as matcher:
        ref = matcher.scores([v for v, _ in meshes], [Scoring(args.p_rate)])[0]
    t_ref, c_ref = time.perf_counter() - t0, time.process_time() - c0
    same_in_process = bool(np.array_equal(ref, m[:k, :k]))

    comparisons = n * n
    cost = runs[base][2] / comparisons  # worker CPU s per comparison (one thread per worker)
    wall = runs[base][1].seconds / comparisons * base  # wall s per comparison of one worker
    speedups = {w: runs[base][1].seconds / r[1].seconds for w, r in runs.items()}
    print()
    print(f"{'workers':>8} {'wall s':>8} {'CPU s':>8} {'ms/comparison (CPU)':>20} {'speed-up':>9} {'cores busy':>11} "
          f"{'load':>5}")
    for w, (_, st, cpu) in runs.items():
        print(f"{w:>8} {st.seconds:>8.1f} {cpu:>8.1f} {1000 * cpu / comparisons:>20.1f} {speedups[w]:>8.2f}x "
              f"{cpu / st.seconds:>11.2f} {load[w]:>5.1f}")
    print(f"matrices of all worker counts identical: {same_across}; {k} x {k} sub-matrix identical to in-process "
          f"Matcher.scores: {same_in_process} (max |diff| {float(np.max(np.abs(ref - m[:k, :k]))):.3g}; in-process "
          f"{1000 * c_ref / (k * k):.1f} ms CPU / comparison)")

    subjects = [f"s{s.subject:02d}" for s in scans]
    expressions = [s.expression for s in scans]
    evaluation = evaluate_matrix(m, subjects, subjects, expressions, expressions, same_scan=np.eye(n, dtype=bool))
    print()
    print(f"{'subset':>22} {'probes':>7} {'rank-1':>7} {'rank-5':>7} {'VR@1e-3':>8} {'VR@1e-2':>8} {'EER':>6} "
          f"{'genuine':>8} {'impostor':>9}")
    for name, e in evaluation.items():
        print(f"{name:>22} {e.probes:>7} {100 * e.rank1:>6.1f}% {100 * e.cmc[4]:>6.1f}% "
              f"{100 * e.vr_at_far[0.001]:>7.1f}% {100 * e.vr_at_far[0.01]:>7.1f}% {100 * e.eer:>5.1f}% "
              f"{e.genuine_trials:>8} {e.impostor_trials:>9}")
    plot = out / "all_vs_all.png"
    _matrix_plot.save(plot, evaluation, f"({n} scans, seed {args.seed})")

    projection = {
        "cost_per_comparison_s": cost,
        "scans_300_hours_1_worker": 300 ** 2 * wall / 3600,
        "scans_300_hours_2_workers": 300 ** 2 * wall / 3600 / speedups.get(2, float("nan")),
        "frgc_hours_100_workers": FRGC_SCANS ** 2 * cost / FRGC_WORKERS / 3600,
    }
    print()
    print(f"cost per comparison {1000 * cost:.1f} ms CPU: 300 scans (90,000 comparisons) "
          f"{projection['scans_300_hours_1_worker']:.2f} h on 1 worker, "
          f"{projection['scans_300_hours_2_workers']:.2f} h on 2 at the measured speed-up; FRGC v2 "
          f"({FRGC_SCANS ** 2:,} comparisons) on {FRGC_WORKERS} workers {projection['frgc_hours_100_workers']:.1f} h")
    _cli.write_json(out / "all_vs_all.json", {
        "scans": n, "subjects": n // 4, "seed": args.seed, "vertices_median": int(np.median(vcount)),
        "p_rate": args.p_rate, "max_iterations": args.max_iterations, "block": block,
        "runs": {w: {"wall_s": st.seconds, "worker_cpu_s": cpu, "speedup": speedups[w], "load_average_5min": load[w]}
                 for w, (_, st, cpu) in runs.items()},
        "identical_across_workers": same_across, "identical_to_matcher_scores": same_in_process, "check": k,
        "in_process_cpu_s_per_comparison": c_ref / (k * k), "in_process_wall_s": t_ref,
        "projection": projection, "evaluation": evaluation, "plot": plot,
    })
    print(f"\nwrote {out / 'all_vs_all.json'} and {plot}")


if __name__ == "__main__":
    main()
