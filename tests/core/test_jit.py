"""core.jit: kernels compile with IEEE arithmetic in the written order (the same answer on every CPU)."""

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
