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
names = [m.name for m in pkgutil.iter_modules(core.__path__)]
for name in names:
    importlib.import_module("facerecon.core." + name)
leaked = [m for m in sys.modules if m.startswith("facerecon.facerecon_addon")]
assert not leaked, leaked
print(len(names))
"""


def test_every_core_module_imports_with_bpy_blocked():
    out = subprocess.run(
        [sys.executable, "-c", PROGRAM, str(ROOT)], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
