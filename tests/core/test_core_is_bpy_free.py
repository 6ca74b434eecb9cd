"""`core` must import without bpy: it runs headless and in worker processes."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

PROGRAM = r"""
import importlib, pkgutil, sys
sys.modules["bpy"] = None          # any `import bpy` now raises ImportError
sys.modules["mathutils"] = None
sys.path.insert(0, sys.argv[1] + "/scripts")
import _bootstrap
import facerecon.core as core
names = [m.name for m in pkgutil.walk_packages(core.__path__, "facerecon.core.")]
for name in names:
    importlib.import_module(name)
leaked = [m for m in sys.modules if m.startswith(("facerecon.facerecon_addon", "facerecon.evaluation"))]
assert not leaked, leaked
print(len(names))
"""


def test_every_core_module_imports_with_bpy_blocked():
    out = subprocess.run(
        [sys.executable, "-c", PROGRAM, str(ROOT)], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    modules = len(list((ROOT / "core").rglob("*.py"))) - 1  # every file but core/__init__.py
    assert int(out.stdout.split()[-1]) == modules  # every module of every subpackage was imported
