"""The blocks of a ``core.recognition.score_matrix.MatrixStore`` computed on a Dask distributed cluster.

One task per missing block; a task carries the store folder and two index ranges, the worker reads
the prepared faces from disk (``compute_block``), so the graph holds no arrays. The client writes
each block into the store as it arrives, so a stopped run (Ctrl-C, a killed scheduler) keeps every
finished block and the next run sends only the others. A killed worker is Dask's to handle: its
tasks go to the other workers (and to the worker the nanny restarts).

Workers must import the package ``facerecon``: a ``local_cluster`` runs ``scripts/_bootstrap.py`` in
each worker (restarted ones too); workers of an existing cluster are started with
the ``--preload`` text ``PRELOAD`` (``dask worker ADDRESS --preload "import sys; sys.path.insert(0,
'/path/to/scripts'); import _bootstrap, _dask_blocks; _dask_blocks.worker_setup()"``) and must see the store folder at
the same path (a shared file system).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from facerecon.core.recognition.score_matrix import compute_block, worker_check

SCRIPTS = str(Path(__file__).resolve().parent)
# A preload given as source text runs where it is (a preload file would be copied into the worker's
# scratch folder, where _bootstrap.py could no longer find the repository beside it). It puts scripts/
# on the path too, so the workers can run this module's functions (preparing scans).
PRELOAD = f"import sys; sys.path.insert(0, {SCRIPTS!r}); import _bootstrap, _dask_blocks; _dask_blocks.worker_setup()"
MMAP_THRESHOLD = 32 << 20  # bytes


def worker_setup() -> None:
    """Run in every worker when it starts: glibc's mmap threshold up to 32 MiB.

    Dask's nanny starts workers with ``MALLOC_TRIM_THRESHOLD_`` set, which pins glibc's mmap threshold
    at 128 KiB: every numpy temporary above it (a 2,000-point probe's arrays are) is then a fresh
    mmap and page faults, and a comparison costs 1.7x the CPU it costs in a plain process (measured:
    about 110 against 65 ms). Elsewhere than glibc, nothing to do."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        ctypes.CDLL("libc.so.6").mallopt(-3, MMAP_THRESHOLD)  # M_MMAP_THRESHOLD
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        pass


def local_cluster(workers: int, processes: bool = True):
    """A ``distributed.LocalCluster`` of ``workers`` single-threaded workers (processes, each with one
    BLAS thread, or threads of this process with ``processes=False``), no dashboard."""
    from distributed import LocalCluster

    kwargs = {"preload": [PRELOAD]} if processes else {}
    # no dashboard; the scheduler's small HTTP server on a free port, not on 8787 (another cluster's)
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=processes, dashboard_address=None,
                        scheduler_kwargs={"dashboard_address": ":0"}, silence_logs=40, **kwargs)


@dataclass(frozen=True)
class RunStats:
    """What one run did: blocks found done, blocks computed, wall seconds, workers seen at start."""

    blocks_total: int
    blocks_resumed: int
    blocks_computed: int
    seconds: float
    workers: int


def check_workers(client, folder) -> int:
    """Number of workers; ValueError when one cannot import facerecon or read the store's files (run
    on every worker before any block is sent)."""
    try:
        answers = client.run(worker_check, str(folder))
    except Exception as exc:  # ModuleNotFoundError on the worker, or the OSError worker_check raises
        raise ValueError(f"a Dask worker cannot score blocks ({type(exc).__name__}: {exc}); start workers with "
                         f"--preload \"{PRELOAD}\" and give them the output folder at the same path") from None
    if not answers:
        raise ValueError("the Dask cluster has no workers")
    return len(answers)


def prepare_arrays(mesh, dest, mode: str, vertices: int) -> int:
    """Prepare one read mesh ``(vertices, faces)`` (``core.recognition.recognition.prepare_face``) and
    save it to ``dest`` (``save_prepared``); its vertex count."""
    from facerecon.core.recognition.recognition import prepare_face
    from facerecon.core.recognition.score_matrix import save_prepared

    try:
        v, f = prepare_face(*mesh, mode, vertices)
    except ValueError as exc:
        raise ValueError(f"{Path(dest).name.rsplit('-', 1)[0]}: {exc}") from None
    save_prepared(dest, v, f)
    return len(v)


def prepare_scans(client, jobs, read, progress: bool = True, window: int = 64) -> None:
    """Prepare every ``(source, dest, mode, vertices)`` job: ``read(source)`` gives the mesh here (the
    file readers need Blender's importers, the workers do not), the workers align and crop it (a
    second or so a scan). At most ``window`` meshes are on their way at a time."""
    from distributed import as_completed

    bar = _bar(len(jobs), 0, "scans prepared", "scan") if progress and jobs else None
    pending = as_completed()
    try:
        for source, dest, mode, vertices in jobs:
            mesh = client.scatter(read(source), direct=True)  # worker memory, not the graph
            pending.add(client.submit(prepare_arrays, mesh, dest, mode, vertices, pure=False))
            while pending.count() >= window:
                _one_prepared(pending, bar)
        while pending.count():
            _one_prepared(pending, bar)
    finally:
        if bar is not None:
            bar.close()


def _one_prepared(pending, bar):
    next(pending).result()
    if bar is not None:
        bar.update(1)


def run_blocks(client, store, p_rate, icp_options=None, *, progress: bool = True, on_block=None) -> RunStats:
    """Compute every missing block of ``store`` on ``client``'s cluster, writing each as it finishes.

    ``on_block(bi, bj, futures)`` is called after each block is stored (``futures``: block -> the
    Future of every block not yet stored). ``progress``: a tqdm bar on stderr with the ETA.
    """
    from distributed import as_completed

    start = time.perf_counter()
    total = len(store.blocks())
    missing = store.missing()
    workers = check_workers(client, store.folder)
    folder = str(store.folder)
    futures = {}
    for bi, bj in missing:
        r0, r1, c0, c1 = store.ranges(bi, bj)
        futures[(bi, bj)] = client.submit(compute_block, folder, r0, r1, c0, c1, p_rate, dict(icp_options or {}),
                                          key=f"block-{bi}-{bj}-{store.spec.fingerprint[:12]}", pure=False)
    by_future = {f.key: b for b, f in futures.items()}
    bar = _bar(total, total - len(missing), f"blocks (<= {store.spec.block ** 2} pairs each)", "block") \
        if progress else None
    try:
        for fut in as_completed(list(futures.values())):
            block = by_future[fut.key]
            store.write(*block, *fut.result())
            del futures[block]
            fut.release()
            if bar is not None:
                bar.update(1)
            if on_block is not None:
                on_block(*block, futures)
    finally:
        for fut in futures.values():
            fut.cancel()
        if bar is not None:
            bar.close()
    return RunStats(total, total - len(missing), len(missing), time.perf_counter() - start, workers)


def _bar(total, initial, what, unit):
    """A tqdm bar on stderr: done / total, rate and the ETA of what is left."""
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit=unit, desc=what, smoothing=0.1, dynamic_ncols=True)
