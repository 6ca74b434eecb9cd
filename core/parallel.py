"""Worker processes for the batch jobs (gallery matching, expression-set generation): one rule for
how they start, so every caller gets the same behaviour on every platform; and threads for a
compiled kernel's shares of one query (``threaded``)."""

import multiprocessing
import sys
import threading


def pool_context():
    """fork on Linux (the gallery is inherited, no pickling); spawn on macOS and Windows.

    macOS offers fork, but its system libraries (Accelerate, which numpy uses there; the
    Objective-C runtime bpy loads) are not fork-safe, which is why Python starts with spawn there.
    On Linux fork stays safe after bpy is imported: the workers run numpy/scipy on the inherited
    data and never call bpy, and glibc's allocator and OpenBLAS reset their locks at fork.
    """
    linux = sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if linux else "spawn")


def threaded(fn, shares):
    """``fn(share)`` for each of ``shares``, the first in this thread, each other on a thread of its
    own; returns when all are done. For compiled kernels (``core.jit``: they release the GIL) that
    answer disjoint shares of a query's points, each point on its own: the same for any count."""
    threads = [threading.Thread(target=fn, args=(share,)) for share in shares[1:]]
    for thread in threads:
        thread.start()
    fn(shares[0])
    for thread in threads:
        thread.join()
