"""Worker processes for the batch jobs (gallery matching, expression-set generation): one rule for
how they start, so every caller gets the same behaviour on every platform."""

import multiprocessing
import sys


def pool_context():
    """fork on Linux (the gallery is inherited, no pickling); spawn on macOS and Windows.

    macOS offers fork, but its system libraries (Accelerate, which numpy uses there; the
    Objective-C runtime bpy loads) are not fork-safe, which is why Python starts with spawn there.
    On Linux fork stays safe after bpy is imported: the workers run numpy/scipy on the inherited
    data and never call bpy, and glibc's allocator and OpenBLAS reset their locks at fork.
    """
    linux = sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if linux else "spawn")
