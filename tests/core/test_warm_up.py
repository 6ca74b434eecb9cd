"""core.warm_up: its calls reach every kernel of core, and a kernel they miss is named."""

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from facerecon.core import warm_up
from facerecon.core.jit import kernel

ROOT = Path(__file__).resolve().parents[2]


@kernel
def _helper(x):
    return 2.0 * x


@kernel
def _caller(a):
    total = 0.0
    for i in range(a.shape[0]):
        total += _helper(a[i])
    return total


@kernel
def _never_called(a):
    return a.shape[0]


def test_run_reaches_every_kernel_of_core():
    done = warm_up.run()
    assert set(done) == set(warm_up.kernels())
    modules = {name.rpartition(".")[0] for name in done}
    assert modules == set(warm_up.kernel_modules())
    assert len(modules) >= 9 and len(done) >= 31  # the kernels core has now
    assert set(done.values()) <= {"compiled", "loaded", "in its caller"}
    assert "geometry.triangle_kernel.closest_on_triangle" in done  # called only from other kernels


def test_a_kernel_only_other_kernels_call_counts_as_reached_and_an_uncalled_one_does_not():
    assert _caller(np.ones(3)) == 6.0
    found = {"caller": _caller, "helper": _helper, "never": _never_called}
    assert warm_up._reached(found) == {"caller", "helper"}


def test_the_script_prints_the_kernels_and_their_cost():
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "warm_up.py")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    found = re.fullmatch(r"(\d+) kernels: (\d+) compiled, (\d+) loaded from the cache, (\d+) only inside others; "
                         r"[\d.]+ s wall, [\d.]+ s CPU", out.stdout.strip())
    assert found, out.stdout
    total, *parts = (int(g) for g in found.groups())
    assert total >= 31 and sum(parts) == total
