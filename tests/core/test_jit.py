"""core.jit: kernels compile with IEEE arithmetic in the written order (the same answer on every CPU),
and without a writable cache folder they still compile."""

import platform

import numpy as np
import pytest

import numba

from facerecon.core.jit import OPTIONS, kernel


@kernel
def _multiply_add(a, b, c, out):
    total = 0.0
    for i in range(a.shape[0]):
        out[i] = a[i] * b[i] + c[i]
        total += out[i]
    return total


def test_a_kernel_rounds_as_numpy_does_in_order():
    rng = np.random.default_rng(0)
    a, b, c = rng.normal(size=(3, 1001))
    out = np.empty_like(a)
    total = _multiply_add(a, b, c, out)
    assert np.array_equal(out, a * b + c)  # no fused multiply-add
    expected = 0.0
    for x in (a * b + c).tolist():  # a running sum, not numpy's pairwise one: no reassociation
        expected += x
    assert total == expected


@pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"), reason="x86-64 instruction names")
def test_kernels_have_no_fused_multiply_add_instructions():
    fresh = numba.njit(**OPTIONS)(_multiply_add.py_func)  # machine code loaded from the cache has no listing
    out = np.empty(8)
    fresh(np.ones(8), np.ones(8), np.ones(8), out)
    asm = "\n".join(fresh.inspect_asm().values())
    assert "vmulpd" in asm or "vmulsd" in asm or "mulsd" in asm  # the listing is there
    assert "vfmadd" not in asm and "vfmsub" not in asm


def test_without_a_writable_cache_folder_a_kernel_compiles_uncached(monkeypatch):
    # numba raises at decoration when no cache locator applies (a read-only install and no writable
    # user cache folder): the package must still import and run, compiling in each process
    from numba.core import caching

    monkeypatch.setattr(caching.CacheImpl, "_locator_classes", [])
    with pytest.raises(RuntimeError, match="no locator available"):
        numba.njit(cache=True)(_multiply_add.py_func)
    uncached = kernel(_multiply_add.py_func)
    out = np.empty(3)
    assert uncached(np.ones(3), np.full(3, 2.0), np.ones(3), out) == 9.0 and np.array_equal(out, [3.0, 3.0, 3.0])
    assert uncached.stats.cache_path is None and not uncached.stats.cache_hits  # compiled here, nothing cached
