"""Fill the compiled kernels' on-disk cache in a child process once the add-on is enabled.

After an install or an upgrade the kernels (``core/jit.py``) compile at their first call, about
14 s in all: the first Match / Identify / Align would freeze the UI that long. ``start()`` (called
by ``register()``) runs ``core.warm_up`` in a child process of Blender's own Python
(``sys.executable`` with ``bpy.app.python_args``, ``-I``, as Blender's own extension manager starts
``blender_ext.py``: the bundled ``python3.x`` of a Blender build, since 2.92 no longer the Blender
binary; the venv's interpreter with the bpy module) so the operators later load the kernels from
the cache (about 0.3 s) instead.

- A process, not a thread: numba's compiler is Python code that holds the GIL (a thread would make
  the UI stutter for the whole compile, and an operator started meanwhile would wait on numba's
  compiler lock anyway); a process runs beside Blender at a lower priority, can be ended at
  ``unregister()`` and needs nothing joined at exit.
- The same cache: numba keys a kernel by its source file's path and stamp, its name, line, type
  signature and CPU (the cache folder follows the file's path), so the child loads the very files
  Blender imported (the package folder; under the package's own name too, so whatever numba records
  by module name matches) with Blender's ``sys.path`` (the extension's bundled wheels) and its
  environment (``NUMBA_CACHE_DIR``).
- Not in background mode (``blender --background``, the bpy module): a batch script compiles what
  it uses, and a child would only take a core from it. ``FACERECON_WARM_UP=1`` starts it there too
  (the tests), ``=0`` never.
- A failing child (no interpreter, an import error, a read-only cache) changes nothing: the
  kernels compile at their first use, as without the warm-up; ``state()`` says why.

``WaitsForKernels`` is the operators' side: while the child still runs, ``invoke()`` waits modally
(the UI stays live, a status-bar line, Esc cancels) and runs the operator when the child is done.
"""

import os
import subprocess
import sys
import tempfile

ENV = "FACERECON_WARM_UP"
WAITING = "FaceRecon: compiling its kernels for their first use after an install (once, about 15 s); Esc cancels"

# Run by the child: load the package from its folder under its own name (``bl_ext.<repo>.<id>``: empty
# parent packages first, as ``from . import x`` looks up the top one), then core.warm_up.main().
CHILD = r"""
import importlib, importlib.util, os, sys, types
name, folder, paths = sys.argv[1], sys.argv[2], sys.argv[3]
sys.path.extend(p for p in paths.split(os.pathsep) if p and p not in sys.path)
try:
    os.nice(10)  # below Blender's UI
except (AttributeError, OSError):
    pass
parts = name.split(".")
for i in range(1, len(parts)):
    parent = sys.modules.setdefault(".".join(parts[:i]), types.ModuleType(".".join(parts[:i])))
    parent.__path__ = getattr(parent, "__path__", [])
spec = importlib.util.spec_from_file_location(name, os.path.join(folder, "__init__.py"),
                                              submodule_search_locations=[folder])
package = importlib.util.module_from_spec(spec)
sys.modules[name] = package
spec.loader.exec_module(package)
sys.exit(importlib.import_module(name + ".core.warm_up").main())
"""

_child = None  # the running or finished subprocess.Popen
_log = None  # its stdout + stderr (a temporary file)
_why = "not started"  # state() when there is no child


def _package():
    """(the extension's package name, its folder), as Blender imported it."""
    name = __package__.rpartition(".")[0]
    return name, os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _reason_not_to_start():
    import bpy

    wanted = os.environ.get(ENV, "")
    if wanted == "0":
        return f"off ({ENV}=0)"
    if bpy.app.background and wanted != "1":
        return "off in background mode (the kernels compile at their first use)"
    if not os.path.basename(sys.executable).lower().startswith("python"):
        return f"no Python interpreter to run it (sys.executable = {sys.executable!r})"
    return None


def start(python=None):
    """Start the child, unless ``_reason_not_to_start``; ``python``: that interpreter instead of
    ``sys.executable``, started in any mode (tests)."""
    global _child, _log, _why
    stop()
    _why = _reason_not_to_start() if python is None else None
    if _why is not None:
        return
    import bpy

    name, folder = _package()
    flags = getattr(subprocess, "CREATE_NO_WINDOW", 0) | getattr(subprocess, "BELOW_NORMAL_PRIORITY_CLASS", 0)
    command = [python or sys.executable, *bpy.app.python_args, "-c", CHILD, name, folder, os.pathsep.join(sys.path)]
    _log = tempfile.TemporaryFile()
    try:
        _child = subprocess.Popen(command,
                                  stdin=subprocess.DEVNULL, stdout=_log, stderr=subprocess.STDOUT,
                                  creationflags=flags)
    except OSError as exc:
        _why = f"failed to start: {exc}"
        _close_log()


def running() -> bool:
    """True while the child compiles."""
    return _child is not None and _child.poll() is None


def state() -> str:
    """"running", "done" or why not (not started, off, failed: its last output line)."""
    if _child is None:
        return _why
    code = _child.poll()
    if code is None:
        return "running"
    if code == 0:
        return "done"
    return f"failed (exit {code}): {output()}"


def output() -> str:
    """The child's last output line (its summary, or the error)."""
    if _log is None:
        return ""
    _log.seek(0)
    lines = _log.read().decode("utf-8", "replace").strip().splitlines()
    return lines[-1] if lines else ""


def wait(timeout=None) -> str:
    """Wait for the child (tests, scripts); its ``state()``."""
    if _child is not None:
        try:
            _child.wait(timeout)
        except subprocess.TimeoutExpired:
            pass
    return state()


def stop():
    """End a running child (``unregister()``); a half-filled cache is fine: numba writes each file whole."""
    global _child, _why
    if _child is not None and _child.poll() is None:
        _child.terminate()
        try:
            _child.wait(2.0)
        except subprocess.TimeoutExpired:
            _child.kill()
            _child.wait()
        _why = "stopped"
        _child = None
    elif _child is not None:
        _why = state()
        _child = None
    _close_log()


def _close_log():
    global _log
    if _log is not None:
        _log.close()
        _log = None


class WaitsForKernels:
    """Operator mixin: ``invoke()`` waits while the warm-up child still compiles, modally (the UI
    stays live, ``WAITING`` in the status bar, Esc cancels), then calls ``self._when_ready(context,
    event, in_modal)``; ``modal()`` passes the events of the operator's own modal work to
    ``self._modal_ready(context, event)``. Without a window (background) or a running child it
    goes straight on, with the wait cursor when no warm-up finished (failed, off: the kernels may
    compile now)."""

    _wait_timer = None

    def invoke(self, context, event):
        self._wait_timer = None
        if context.window is None:
            return self._when_ready(context, event, False)
        if not running():
            if state() == "done":
                return self._when_ready(context, event, False)
            context.window.cursor_modal_set("WAIT")  # no warm-up done: this run may compile
            try:
                return self._when_ready(context, event, False)
            finally:
                context.window.cursor_modal_restore()
        wm = context.window_manager
        self._wait_timer = wm.event_timer_add(0.2, window=context.window)
        wm.modal_handler_add(self)
        context.workspace.status_text_set(WAITING)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if self._wait_timer is None:
            return self._modal_ready(context, event)
        if event.type == "ESC":
            self._stop_waiting(context)
            self.report({"WARNING"}, f"{self.bl_label} cancelled; nothing changed")
            return {"CANCELLED"}
        if event.type != "TIMER" or running():
            return {"PASS_THROUGH"}
        self._stop_waiting(context)
        return self._when_ready(context, event, True)

    def _stop_waiting(self, context):
        context.window_manager.event_timer_remove(self._wait_timer)
        self._wait_timer = None
        context.workspace.status_text_set(None)

    def _when_ready(self, context, event, in_modal):
        return self.execute(context)

    def _modal_ready(self, context, event):
        return {"PASS_THROUGH"}
