"""Make the repository importable as the package ``facerecon`` (scripts, tests, benchmarks).

The repository root is the extension's source directory, so its folder name is arbitrary;
this registers it under the extension id so ``import facerecon.core`` works from a plain
``python`` (bpy module) or ``blender --background --python`` run alike.
"""

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


def load_package(name: str = "facerecon"):
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(
        name, ROOT / "__init__.py", submodule_search_locations=[str(ROOT)]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


load_package()
