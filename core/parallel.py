"""Worker processes for the batch jobs (gallery matching, expression-set generation): one rule for
how they start, so every caller gets the same behaviour on every platform; and the second thread
that one computation in the main process may share its work with.

The second thread: compiled kernels release the GIL (``core.jit``), so two independent parts of one
computation (the parts of a per-point query, two parts of an index build) can run on two cores at
once. A single registration in the main process is what its user waits for (wall time); a pool's
worker process keeps to one thread, the pool already filling every core. One thread is kept idle
for it (handing it work costs ~20 us; starting a thread ~80 us), made again after a fork. Work the
helper has not started when it is needed is done by the caller: on a loaded machine the helper may
wait milliseconds for a core, and the caller then does not wait for it.
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import sys
import threading

_spare = None  # the helper thread's executor (see beside)
_spare_lock = threading.Lock()
_on_helper = threading.local()  # .yes on the helper thread
THREADS = min(2, os.cpu_count() or 1)  # threads one computation may use in the main process
_PARTS, _PART_POINTS = 8, 64  # share: at most 8 parts, of at least 64 points


def pool_context():
    """fork on Linux (the gallery is inherited, no pickling); spawn on macOS and Windows.

    macOS offers fork, but its system libraries (Accelerate, which numpy uses there; the
    Objective-C runtime bpy loads) are not fork-safe, which is why Python starts with spawn there.
    On Linux fork stays safe after bpy is imported: the workers run numpy/scipy on the inherited
    data and never call bpy, and glibc's allocator and OpenBLAS reset their locks at fork.
    """
    linux = sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if linux else "spawn")


def threads() -> int:
    """Threads one computation may use now: ``THREADS`` (2 on a machine of two cores or more) in
    the main process, 1 in a pool's worker process and on the helper thread itself (work it runs
    never waits for itself)."""
    if multiprocessing.parent_process() is not None or getattr(_on_helper, "yes", False):
        return 1
    return max(int(THREADS), 1)


def beside(fn, *args):
    """Start ``fn(*args)`` on the helper thread when ``threads()`` allows two, else run it now;
    returns a function that waits for its result (and raises what it raised), or runs it itself
    when the helper has not started it by then (a loaded machine may not give the helper a core
    for milliseconds). ``fn`` should spend its time in compiled kernels (they release the GIL)
    for the two to overlap."""
    if threads() < 2:
        out = fn(*args)
        return lambda: out
    future = _executor().submit(fn, *args)
    return lambda: fn(*args) if future.cancel() else future.result()


def share(run, count: int, least: int):
    """``run(start, stop)`` over the index range ``[0, count)`` in up to ``_PARTS`` consecutive
    parts, which this thread and the helper thread take one at a time while any is left, when
    ``threads()`` allows two and ``count >= least``; else in one call. For per-point work that
    writes each point's answer on its own: the same bit for bit whoever runs which part, and no
    wait for a helper that gets no core (this thread then runs every part)."""
    if count < least or threads() < 2:
        run(0, count)
        return
    parts = max(2, min(_PARTS, count // _PART_POINTS))
    bounds = [count * k // parts for k in range(parts + 1)]
    taken = itertools.count()  # (next() holds the GIL: each part goes to one thread)

    def work():
        while (k := next(taken)) < parts:
            run(bounds[k], bounds[k + 1])

    other = _executor().submit(work)
    try:
        work()
    finally:
        if not other.cancel():
            other.result()


def _executor():
    global _spare
    from concurrent.futures import ThreadPoolExecutor

    with _spare_lock:
        if _spare is None:
            _spare = ThreadPoolExecutor(1, thread_name_prefix="facerecon", initializer=_mark_helper)
        return _spare


def _mark_helper():
    _on_helper.yes = True


def _forget():
    """After a fork: the child has none of its parent's threads (a new helper when it needs one)."""
    global _spare, _spare_lock
    _spare, _spare_lock = None, threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget)
