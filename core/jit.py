"""Compiled kernels: ``kernel`` is numba's ``njit`` with the project's settings.

For the loops numpy cannot vectorise without a call per step: a walk over a mesh, a per-point
candidate search, a running sum over pairs. At a few thousand points a numpy call costs about as
much as the arithmetic it does, so partial ICP's steps (~100 calls each) were bound by call
overhead rather than by work.

Why numba: a well-kept compiler for numpy code that ships wheels (numba + llvmlite) for
every platform of the manifest (linux-x64, windows-x64, macos-arm64, macos-x64) on both Python ABIs
of the Blender lines (3.11, 3.13), against their numpy (1.26, 2.3); the extension bundles them.

Settings: ``cache=True`` (machine code cached on disk beside the module, or in the user's cache
folder where that is read-only: a kernel compiles once per install, not per process or pool
worker; where neither is writable, a read-only install in a sandbox, no cache: the kernels then
compile in every process instead of the package failing at import); ``error_model="numpy"`` (a
division by zero gives inf or nan, as in numpy, not an exception); ``nogil=True`` (threads run
beside it: cKDTree's passes, a host application's own); no ``fastmath`` and no ``parallel``: IEEE
arithmetic in the written order (no reassociation, no fused multiply-add), so a kernel gives the
same answer bit for bit on every x86-64 CPU, any thread count.
"""

import numba

OPTIONS = {"nogil": True, "error_model": "numpy"}  # besides the cache: what the machine code depends on


def kernel(fn):
    """``fn`` compiled by ``numba.njit`` with ``OPTIONS``, its machine code cached on disk; not
    cached where numba finds no writable folder for it (it raises at decoration then)."""
    try:
        return numba.njit(cache=True, **OPTIONS)(fn)
    except RuntimeError as exc:
        if "no locator available" not in str(exc):
            raise
        return numba.njit(**OPTIONS)(fn)
