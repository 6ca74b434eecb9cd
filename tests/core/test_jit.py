"""core.jit: kernels compile with IEEE arithmetic in the written order (the same answer on every CPU)."""

import platform

import numpy as np
import pytest

from facerecon.core.jit import kernel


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
    asm = "\n".join(_multiply_add.inspect_asm().values())
    assert "vfmadd" not in asm and "vfmsub" not in asm
