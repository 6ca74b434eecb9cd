"""Platform branches, run here with ``sys.platform`` patched: the process-pool start method and a
spawn pool (what macOS and Windows get) giving the serial answer."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from facerecon.core import parallel
from facerecon.core.recognition import recognition

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


@pytest.mark.parametrize("platform, method", [("linux", "fork"), ("darwin", "spawn"), ("win32", "spawn")])
def test_pool_start_method_per_platform(monkeypatch, platform, method):
    monkeypatch.setattr(parallel.sys, "platform", platform)
    if platform == "win32":  # Windows has no fork at all
        monkeypatch.setattr(parallel.multiprocessing, "get_all_start_methods", lambda: ["spawn"])
    assert parallel.pool_context().get_start_method() == method


def test_spawned_workers_give_the_serial_scores(tmp_path):
    """A spawn pool re-imports the package in each worker (as a script run on macOS / Windows
    does through ``_bootstrap``) and must score exactly as in-process."""
    program = tmp_path / "spawn_check.py"
    program.write_text(textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(SCRIPTS)!r})
        import _bootstrap  # noqa: F401  (registers the facerecon package, in the workers too)
        import numpy as np
        from facerecon.core.recognition import recognition
        from facerecon.core.recognition.recognition import Gallery, Matcher, Scoring
        from facerecon.core.face.synthetic import random_identity, synthetic_face

        if __name__ == "__main__":
            sys.platform = "darwin"
            assert recognition.pool_context().get_start_method() == "spawn"
            rng = np.random.default_rng(5)
            faces = [synthetic_face(random_identity(rng), n_vertices=600) for _ in range(3)]
            gallery = Gallery([(f.vertices, f.faces) for f in faces])
            probes = [faces[1].vertices + 0.3, faces[2].vertices]
            options = {{"max_iterations": 5}}
            with Matcher(gallery, workers=1, icp_options=options) as m:
                serial = m.scores(probes, [Scoring(0.8)])
            with Matcher(gallery, workers=2, icp_options=options) as m:
                pooled = m.scores(probes, [Scoring(0.8)])
            np.testing.assert_array_equal(serial, pooled)
            print("spawn ok", serial.shape)
    """))
    out = subprocess.run([sys.executable, str(program)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "spawn ok (1, 2, 3)" in out.stdout


def test_photo_script_reports_memory_on_windows_without_the_resource_module(monkeypatch):
    """``resource`` is POSIX-only: the script imports without it, and on Windows the memory figures
    come from psapi's GetProcessMemoryInfo (a stand-in here; the real call is unverified off Windows)."""
    import ctypes
    import importlib
    from types import SimpleNamespace

    monkeypatch.setitem(sys.modules, "resource", None)  # import resource -> ImportError
    sys.modules.pop("photo_to_points", None)
    script = importlib.import_module("photo_to_points")
    calls = []

    def memory_info(process, counters, size):
        calls.append((process, size))
        counters._obj.WorkingSetSize, counters._obj.PeakWorkingSetSize = 300 * 2**20, 450 * 2**20
        return 1

    monkeypatch.setattr(ctypes, "windll", SimpleNamespace(
        kernel32=SimpleNamespace(GetCurrentProcess=lambda: -1),
        psapi=SimpleNamespace(GetProcessMemoryInfo=memory_info)), raising=False)
    monkeypatch.setattr(script.sys, "platform", "win32")
    assert (script._rss_mb(), script._peak_mb()) == (300.0, 450.0)
    assert calls[0][0] == -1 and calls[0][1] >= 40
    monkeypatch.setattr(script.sys, "platform", "linux")
    assert script._peak_mb() > 0  # /proc on Linux, no resource module needed
