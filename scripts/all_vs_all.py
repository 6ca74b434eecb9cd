"""Every scan against every scan (or every probe against a gallery) on Dask, resumable; ROC and CMC.

    python scripts/all_vs_all.py --scans DIR [--probes DIR] --out DIR --json OUT.json [--plot OUT.png]
        [--prepare none|align|align+crop] [--vertices N] [--p-rate P|auto] [--max-iterations N]
        [--scheduler ADDRESS | --workers N] [--block B] [--labels LABELS.csv] [--no-progress]

Scores: partial-ICP E (RMS mm of the kept pairs, lower is better) of each probe's points matched onto
each gallery face; without ``--probes`` the scans of ``--scans`` are both. Each scan is prepared once
(``--prepare``, as ``identify.py``) and cached in ``OUT/prepared/`` in the canonical frame (a changed
file or setting is prepared again). The matrix is computed on Dask distributed: a LocalCluster of
``--workers`` processes, or the cluster at ``--scheduler`` (its workers started with the preload that
``scripts/_dask_blocks.py`` names, seeing OUT at the same path). Tasks are blocks of ``--block`` probes
x ``--block`` gallery faces (default: about 16 tasks per worker, at most 100 x 100; a resumed run keeps
the block of the stored matrix).

``OUT/matrix/`` holds ``scores.npy`` (P x G float64, memory-mapped), ``status.npy`` (int8: 0 converged,
1 max_iterations, 2 no_overlap), ``kept.npy`` (kept share of the pairs), ``done.npy`` (one byte per
block) and the file lists. Blocks are stored as they finish; a run stopped by Ctrl-C (exit 130), a
killed worker or a lost scheduler is resumed by running the same command again: only the blocks not
stored are computed, and the matrix ends as a clean run's.

Labels (for the evaluation): ``--labels`` CSV with columns ``file`` (name or stem) and ``subject``,
and optionally ``expression`` ("neutral" or any other word); or, without it, from file names
``SUBJECT_EXPRESSION_TAKE`` (``s07_smile_2.ply``) or FRGC's ``SUBJECTdNNN`` (``04203d436.abs``,
subject only). The JSON then holds, per subset (all; with expressions neutral-vs-neutral and
neutral-vs-expression, neutral gallery scans), the CMC to rank 20, the verification rate at FAR
0.001 and 0.01, the EER and the sampled ROC (``core.recognition.matrix_eval``); ``--plot`` draws ROC
and CMC into one PNG. A scan is never compared with itself in the evaluation.
"""

import sys, os; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__))); import _bootstrap  # noqa

import csv
import hashlib
import re
import time
from pathlib import Path

import numpy as np

import _cli
import _meshdir

from facerecon.core.recognition.recognition import PREPARE_MODES, PREPARE_VERTICES
from facerecon.core.registration.icp import STATUSES
from facerecon.core.registration.trim import FACE_P_RATE, check_p_rate

FRGC_NAME = re.compile(r"^(?P<subject>\d+)d\d+$")


def parse_args(argv):
    p = _cli.ArgumentParser(description="All-vs-all partial-ICP score matrix on Dask, resumable, with ROC and CMC.")
    p.add_argument("--scans", required=True, help="folder of face meshes (the gallery; also the probes without --probes)")
    p.add_argument("--probes", help="folder of probe meshes (default: the scans themselves)")
    p.add_argument("--out", required=True, help="folder for the prepared scans and the matrix (resumed if present)")
    p.add_argument("--json", required=True, help="write the run and the evaluation here")
    p.add_argument("--plot", help="draw the ROC and CMC into this PNG")
    p.add_argument("--prepare", choices=PREPARE_MODES, default="none")
    p.add_argument("--vertices", type=int, default=PREPARE_VERTICES,
                   help=f"with --prepare align+crop, about this many vertices per face (default {PREPARE_VERTICES})")
    p.add_argument("--p-rate", default=str(FACE_P_RATE), help="kept fraction of pairs in (0, 1], or 'auto'")
    p.add_argument("--max-iterations", type=int, default=50)
    p.add_argument("--scheduler", help="address of a running Dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    p.add_argument("--block", type=int, help="probes and gallery faces per block (default: automatic)")
    p.add_argument("--labels", help="CSV with columns file, subject[, expression]")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    try:
        args.p_rate = check_p_rate(args.p_rate, "--p-rate")
    except ValueError as exc:
        p.error(str(exc))
    if args.vertices < 0 or 0 < args.vertices < 100:
        p.error(f"--vertices must be 0 (keep all) or at least 100, got {args.vertices}")
    for name in ("workers", "max_iterations", "block"):
        value = getattr(args, name)
        if value is not None and value < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    return args


def _prepared_name(source: Path, mode: str, vertices: int) -> str:
    """The cache name of a prepared scan: its stem and a hash of the file's path, size, time and the settings."""
    st = source.stat()
    key = f"{source.resolve()}|{st.st_size}|{st.st_mtime_ns}|{mode}|{vertices if mode == 'align+crop' else ''}"
    return f"{source.stem}-{hashlib.sha1(key.encode()).hexdigest()[:12]}.npz"


def _jobs(files, folder: Path, args):
    """(prepared paths, the prepare jobs of those not cached yet)."""
    paths, jobs = [], []
    for f in files:
        dest = folder / _prepared_name(f, args.prepare, args.vertices)
        paths.append(dest)
        if not dest.exists():
            jobs.append((str(f), str(dest), args.prepare, args.vertices))
    return paths, jobs


def read_labels(files, csv_path=None):
    """``(subjects, expressions or None)`` of ``files``, from the CSV or the names (module doc); None
    when neither gives every file a subject."""
    stems = [Path(f).stem for f in files]
    if csv_path is not None:
        with open(csv_path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        if not rows or "file" not in rows[0] or "subject" not in rows[0]:
            raise ValueError(f"--labels {csv_path}: needs a header with columns file and subject")
        by = {}
        for r in rows:
            by[r["file"]] = r
            by[Path(r["file"]).stem] = r
        missing = [s for s, f in zip(stems, files) if Path(f).name not in by and s not in by]
        if missing:
            raise ValueError(f"--labels {csv_path} has no row for {len(missing)} scan(s), e.g. {missing[0]}")
        rows = [by.get(Path(f).name) or by[s] for s, f in zip(stems, files)]
        expressions = [r.get("expression") for r in rows]
        return [r["subject"] for r in rows], (None if None in expressions or "" in expressions
                                              else [e.lower() for e in expressions])
    from facerecon.evaluation.expression_set import parse_scan_name

    try:
        parsed = [parse_scan_name(s) for s in stems]
        return [p[0] for p in parsed], [p[1] for p in parsed]
    except ValueError:
        pass
    matches = [FRGC_NAME.match(s) for s in stems]
    if all(matches):
        return [m["subject"] for m in matches], None
    return None, None


def main(argv):
    args = parse_args(argv)
    _cli.check_output(args.json, "--json")
    _cli.check_output(args.plot, "--plot", extensions=(".png",))
    _cli.check_output_folder(args.out, "--out")
    gallery_files = _meshdir.mesh_files(args.scans, "--scans")
    probe_files = _meshdir.mesh_files(args.probes, "--probes") if args.probes else gallery_files
    _meshdir.distinct_stems(gallery_files, "--scans")
    _meshdir.distinct_stems(probe_files, "--probes")
    g_labels, p_labels = read_labels(gallery_files, args.labels), read_labels(probe_files, args.labels)
    labels = (p_labels, g_labels) if g_labels[0] is not None and p_labels[0] is not None else None

    out = Path(args.out)
    prepared = out / "prepared"
    g_paths, g_jobs = _jobs(gallery_files, prepared, args)
    p_paths, p_jobs = (g_paths, []) if probe_files is gallery_files else _jobs(probe_files, prepared, args)
    store = None
    try:
        with _client(args) as client:
            import _dask_blocks

            t0 = time.perf_counter()
            _dask_blocks.prepare_scans(client, g_jobs + p_jobs, _read_mesh, progress=not args.no_progress)
            t_prepare = time.perf_counter() - t0
            store = _open_store(out / "matrix", p_paths, g_paths, args, client)
            stats = _dask_blocks.run_blocks(client, store, args.p_rate, {"max_iterations": args.max_iterations},
                                            progress=not args.no_progress)
    except KeyboardInterrupt:
        done = "no block" if store is None else f"{int(store.done.sum())} of {store.done.size} blocks"
        print(f"interrupted: {done} stored in {out}; run the same command again to resume", file=sys.stderr)
        return 130
    report = _report(args, store, stats, t_prepare, len(g_jobs) + len(p_jobs), probe_files, gallery_files)
    if labels is not None:
        report["evaluation"] = _evaluate(store, labels, probe_files, gallery_files, args.plot)
    else:
        report["evaluation"] = None
        print("no labels (no --labels, and the file names follow no known pattern): matrix only, no evaluation",
              file=sys.stderr)
    _cli.write_json(args.json, report)
    return 0


def _read_mesh(path):
    (v, f), = _meshdir.read_meshes([path])
    return v, f


class _client:
    """A Dask client of the scheduler at ``--scheduler``, or of a LocalCluster it closes after use."""

    def __init__(self, args):
        self.args = args
        self.cluster = None

    def __enter__(self):
        from distributed import Client

        import _dask_blocks

        try:
            if self.args.scheduler:
                self.client = Client(self.args.scheduler, timeout="20s")
            else:
                self.cluster = _dask_blocks.local_cluster(self.args.workers)
                self.client = Client(self.cluster)
        except OSError as exc:
            raise OSError(f"no Dask scheduler at {self.args.scheduler}: {exc}") from None
        return self.client

    def __exit__(self, *exc):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _open_store(folder, p_paths, g_paths, args, client):
    from facerecon.core.recognition.score_matrix import MatrixSpec, MatrixStore, auto_block, fingerprint

    workers = len(client.scheduler_info(n_workers=-1)["workers"]) or args.workers
    block = args.block or MatrixStore.stored_block(folder) or auto_block(len(p_paths), len(g_paths), workers)
    rel = [tuple(os.path.relpath(p, folder) for p in paths) for paths in (p_paths, g_paths)]
    unique = list(dict.fromkeys(list(p_paths) + list(g_paths)))
    spec = MatrixSpec(rel[0], rel[1], args.p_rate, {"max_iterations": args.max_iterations}, block,
                      fingerprint(unique))
    return MatrixStore(folder, spec)


def _report(args, store, stats, t_prepare, prepared_now, probe_files, gallery_files):
    status = np.asarray(store.status)
    comparisons = int(status.size)
    return {
        "score": "partial-ICP E (RMS mm of the kept pairs), lower is better",
        "p_rate": args.p_rate, "prepare": args.prepare, "max_iterations": args.max_iterations,
        "probes": [f.name for f in probe_files], "gallery": [f.name for f in gallery_files],
        "comparisons": comparisons, "block": store.spec.block, "grid": list(store.spec.grid),
        "workers": stats.workers, "scheduler": args.scheduler or "local",
        "blocks": {"total": stats.blocks_total, "resumed": stats.blocks_resumed, "computed": stats.blocks_computed},
        "seconds": {"prepare": t_prepare, "matrix": stats.seconds},
        "scans_prepared_now": prepared_now,
        "status_counts": {name: int((status == k).sum()) for k, name in enumerate(STATUSES)},
        "kept_share_median": float(np.median(store.kept)),
        "files": {k: str(store.folder / k) for k in ("scores.npy", "status.npy", "kept.npy", "done.npy")},
    }


def _evaluate(store, labels, probe_files, gallery_files, plot):
    from facerecon.core.recognition.matrix_eval import evaluate_matrix

    (p_subj, p_expr), (g_subj, g_expr) = labels
    same = np.array([f.stem for f in probe_files])[:, None] == np.array([f.stem for f in gallery_files])[None, :]
    result = evaluate_matrix(np.asarray(store.scores), p_subj, g_subj, p_expr, g_expr, same_scan=same)
    for name, sub in result.items():
        vr = sub.vr_at_far
        print(f"{name}: rank-1 {_pct(sub.rank1)} ({sub.probes} probes, {sub.gallery} gallery), "
              f"VR at FAR 0.001 {_pct(vr and vr[0.001])}, at 0.01 {_pct(vr and vr[0.01])}, EER {_pct(sub.eer)} "
              f"({sub.genuine_trials} genuine / {sub.impostor_trials} impostor trials)")
    if plot:
        import _matrix_plot

        _matrix_plot.save(plot, result)
    return {name: sub for name, sub in result.items()}


def _pct(x):
    return "-" if x is None else f"{100 * x:.1f} %"


if __name__ == "__main__":
    _cli.run(main)
