"""The import layers of ``core/``: each subpackage imports only the ones below it, nothing in core
imports ``evaluation`` or ``facerecon_addon``, and no import runs back up (no cycle).

Read from the source (every ``import`` statement, module level or inside a function), so a lazy
import counts as much as one at the top.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CORE = ROOT / "core"

# subpackage -> the subpackages it may import (besides itself); the README's Development table in code
ALLOWED = {
    "geometry": set(),
    "registration": {"geometry"},
    "face": {"geometry", "registration"},
    "deformation": {"geometry", "registration"},
    "photo": {"geometry", "face"},
    "recognition": {"geometry", "registration", "face"},
    "surface": {"geometry"},  # the alias packages kept for old callers
    "icp": {"registration"},
}
TOP_MODULES = {"errors", "parallel", "jit"}  # error classes, the worker-process rule, compiled kernels: importable by every subpackage
ENTRY_MODULES = {"warm_up"}  # at the top, importing subpackages (the kernels' warm-up): no subpackage imports them


def _imported_modules(path: Path, root: Path = ROOT) -> set[str]:
    """Absolute dotted names below ``facerecon`` that ``path`` imports (``core.geometry.mesh``...)."""
    package = list(path.relative_to(root).parent.parts)
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1] + (node.module.split(".") if node.module else [])
            elif node.module and node.module.split(".")[0] == "facerecon":
                base = node.module.split(".")[1:]
            else:
                continue
            names.update(".".join(base + [alias.name]) for alias in node.names)
            names.add(".".join(base))
        elif isinstance(node, ast.Import):
            names.update(".".join(a.name.split(".")[1:]) for a in node.names if a.name.split(".")[0] == "facerecon")
    return {n for n in names if n}


def _graph():
    """subpackage -> the other subpackages (or top-level packages) its modules import."""
    graph = {}
    for path in sorted(CORE.rglob("*.py")):
        parts = path.relative_to(CORE).parts
        if len(parts) < 2:
            continue  # core/__init__.py
        own = parts[0]
        for name in _imported_modules(path):
            top = name.split(".")
            target = top[1] if top[0] == "core" and len(top) > 1 else top[0]
            if target != own:
                graph.setdefault(own, set()).add(target)
    return graph


def test_every_subpackage_is_listed():
    found = {p.name for p in CORE.iterdir() if (p / "__init__.py").exists()}
    assert found == set(ALLOWED)
    assert {p.stem for p in CORE.glob("*.py")} == {"__init__"} | TOP_MODULES | ENTRY_MODULES  # no other module at the top


def test_core_imports_only_downward_and_never_evaluation_or_the_addon():
    graph = _graph()
    for package, targets in graph.items():
        assert targets <= ALLOWED[package] | TOP_MODULES, (package, targets - ALLOWED[package] - TOP_MODULES)
    assert not any({"evaluation", "facerecon_addon"} & t for t in graph.values())


def test_the_allowed_layers_have_no_cycle():
    done, visiting = set(), set()

    def visit(node, path):
        assert node not in visiting, " -> ".join(path + [node])
        if node in done:
            return
        visiting.add(node)
        for nxt in ALLOWED[node]:
            visit(nxt, path + [node])
        visiting.discard(node)
        done.add(node)

    for node in ALLOWED:
        visit(node, [])


def test_the_check_sees_a_wrong_import(tmp_path):
    """The parser finds a lazy relative import of evaluation inside a function."""
    module = tmp_path / "core" / "geometry" / "x.py"
    module.parent.mkdir(parents=True)
    module.write_text("def f():\n    from ...evaluation.scanner import range_scan\n")
    assert "evaluation.scanner" in _imported_modules(module, tmp_path)


def test_the_old_surface_and_icp_paths_still_import():
    """DESIGN.md's contract: ``core.surface.Surface`` and ``core.icp.partial_icp`` are the moved objects."""
    from facerecon.core.geometry.surface import Surface
    from facerecon.core.icp import IcpResult, partial_icp
    from facerecon.core.registration import icp
    from facerecon.core.surface import Surface as OldSurface

    assert OldSurface is Surface and partial_icp is icp.partial_icp and IcpResult is icp.IcpResult


def test_the_add_ons_module_level_core_imports_load_neither_scipy_nor_opencv():
    """facerecon_addon/__init__.py's promise: what the feature modules import from core at module
    level (read when Blender registers the extension) is plain Python or numpy only."""
    import subprocess
    import sys

    modules = set()
    for path in sorted((ROOT / "facerecon_addon").glob("*.py")):
        for node in ast.parse(path.read_text()).body:  # module level only: lazy imports are fine
            if isinstance(node, ast.ImportFrom) and node.level == 2 and (node.module or "").startswith("core"):
                modules.add("facerecon." + node.module)
    assert modules  # the properties do read core defaults
    program = ("import sys; sys.path.insert(0, sys.argv[1] + '/scripts'); import _bootstrap, importlib\n"
               f"for m in {sorted(modules)!r}: importlib.import_module(m)\n"
               "print(sorted(m for m in ('scipy', 'cv2') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", program, str(ROOT)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", (sorted(modules), out.stdout)
