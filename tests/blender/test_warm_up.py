"""The kernels' warm-up: enabling the add-on fills their cache in a child process, the operators then
load every kernel and compile none, unregister ends the child, a failing child changes nothing, and an
operator started meanwhile waits for it with the UI live.

The cold run (``first_use.py --warm-up``: a fresh bpy process, an empty ``NUMBA_CACHE_DIR``, every
kernel compiled once by the child, about 14 s on a quiet machine) runs once for the module.
"""

import importlib
import json
import re
import subprocess
import sys
from pathlib import Path

import bpy
import pytest

from helpers import PACKAGE, StandInContext, StandInEvent, modules, select

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def first_use(extension_zip, tmp_path_factory):
    """first_use.py's JSON: install with the warm-up, wait for it, then Match / Identify / Align / Deformation."""
    work = tmp_path_factory.mktemp("first-use")
    run = subprocess.run([sys.executable, str(HERE / "first_use.py"), str(extension_zip), str(work), "--warm-up"],
                         capture_output=True, text=True, timeout=1200)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


@pytest.fixture
def warm_up(fr):
    return importlib.import_module(f"{PACKAGE}.facerecon_addon.warm_up")


def test_enabling_the_add_on_starts_the_warm_up_and_it_fills_the_cache(first_use):
    assert first_use["state_after_enable"] == "running"
    assert first_use["state"] == "done", first_use.get("child_output")
    found = re.fullmatch(r"(\d+) kernels: (\d+) compiled, .*", first_use["child_output"])
    assert found and int(found.group(1)) == int(found.group(2)) >= 31  # an empty cache: it compiled them all
    assert first_use["index_files_before"] >= 31  # one index file per kernel, before any operator ran


def test_the_operators_then_load_every_kernel_and_compile_none(first_use):
    for op in ("match", "identify", "align", "deformation"):
        assert first_use[op] == ["FINISHED"], op
    assert first_use["best"] == "Face 0"
    assert first_use["compiled"] == {}  # no signature missing from the warm-up's
    assert len(first_use["loaded"]) >= 15  # every kernel the four operators call, from the child's files
    assert first_use["index_files_after"] == first_use["index_files_before"]


def test_a_second_child_only_loads_the_filled_cache(first_use):
    assert first_use["rewarm_state"] == "done"
    assert re.fullmatch(r"\d+ kernels: 0 compiled, .*", first_use["rewarm_output"]), first_use["rewarm_output"]


def test_disabling_the_add_on_ends_a_running_child(first_use):
    assert first_use["restarted"] and first_use["child_ended"]
    assert first_use["state_after_disable"] == "stopped"


def _reenable():
    import addon_utils

    addon_utils.disable(PACKAGE, default_set=True)
    addon_utils.enable(PACKAGE, default_set=True)
    assert PACKAGE in bpy.context.preferences.addons


def _match_works(bridge):
    """Match Faces still runs: its kernels compile (or load) in this process as without a warm-up."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    face = modules("core.face.synthetic")["synthetic"].synthetic_face(n_vertices=400)
    reference = bridge.new_mesh_object("Reference", face.vertices, face.faces)
    probe = bridge.new_mesh_object("Probe", face.vertices + [0.3, -0.2, 0.1], face.faces)
    select(probe, reference)
    assert bpy.ops.facerecon.match_faces() == {"FINISHED"}


def test_background_mode_starts_no_child_unless_asked(warm_up, monkeypatch):
    monkeypatch.delenv(warm_up.ENV, raising=False)
    _reenable()
    assert warm_up.state().startswith("off in background mode") and not warm_up.running()
    monkeypatch.setenv(warm_up.ENV, "0")
    _reenable()
    assert warm_up.state() == f"off ({warm_up.ENV}=0)"


def test_a_failing_child_leaves_the_add_on_working(warm_up, bridge, monkeypatch, tmp_path):
    monkeypatch.setenv(warm_up.ENV, "1")
    monkeypatch.setattr(sys, "executable", str(tmp_path / "missing" / "python3"))
    _reenable()
    assert warm_up.state().startswith("failed to start:") and not warm_up.running()
    _match_works(bridge)
    broken = tmp_path / "python3-broken"
    broken.write_text("#!/bin/sh\necho 'no module numba' >&2\nexit 3\n")
    broken.chmod(0o755)
    monkeypatch.setattr(sys, "executable", str(broken))
    _reenable()
    assert warm_up.wait(60) == "failed (exit 3): no module numba"
    _match_works(bridge)
    monkeypatch.undo()
    _reenable()
    assert not warm_up.running()


# ---- an operator started while the child compiles waits for it (the UI path, with stand-ins)

class _Waiting:
    """An operator of the mixin that records when it ran."""

    bl_label = "Test"

    def __init__(self):
        self.reports, self.ran = [], []

    def report(self, kind, message):
        self.reports.append((kind, message))


def _operators(warm_up, modal_job):
    class Plain(_Waiting, warm_up.WaitsForKernels):
        def execute(self, context):
            self.ran.append("execute")
            return {"FINISHED"}

    class Job(_Waiting, modal_job.ModalJob):
        def _prepare(self, context):
            self.ran.append("prepare")
            return 2

        def _steps(self, job):
            for i in range(job):
                yield (i + 1) / job

        def _finish(self, context, job, seconds):
            self.ran.append("finish")

    return Plain, Job


@pytest.fixture
def child_running(warm_up, monkeypatch):
    """``warm_up.running()`` answers from ``state["running"]``."""
    state = {"running": True}
    monkeypatch.setattr(warm_up, "running", lambda: state["running"])
    return state


def test_an_operator_waits_for_the_warm_up_then_runs(warm_up, child_running, fr):
    Plain, _ = _operators(warm_up, importlib.import_module(f"{PACKAGE}.facerecon_addon.modal_job"))
    op, ctx = Plain(), StandInContext()
    assert op.invoke(ctx, StandInEvent("NONE")) == {"RUNNING_MODAL"}
    assert op.ran == [] and ctx.workspace.status == [warm_up.WAITING] and ctx.window_manager.handlers == [op]
    assert op.modal(ctx, StandInEvent("MOUSEMOVE")) == {"PASS_THROUGH"}  # the UI stays live
    assert op.modal(ctx, StandInEvent("TIMER")) == {"PASS_THROUGH"} and op.ran == []
    child_running["running"] = False
    assert op.modal(ctx, StandInEvent("TIMER")) == {"FINISHED"} and op.ran == ["execute"]
    assert ctx.workspace.status[-1] is None and ctx.window_manager.timers == []
    op, ctx = Plain(), StandInContext()
    cursors = []
    op.execute = lambda context: cursors.append(list(context.window.cursors)) or {"FINISHED"}
    assert op.invoke(ctx, StandInEvent("NONE")) == {"FINISHED"}  # nothing to wait for: at once,
    assert cursors == [["WAIT"]] and ctx.window.cursors == []  # with the wait cursor: no warm-up done
    child_running["running"] = True
    op, ctx = Plain(), StandInContext()
    op.invoke(ctx, StandInEvent("NONE"))
    assert op.modal(ctx, StandInEvent("ESC")) == {"CANCELLED"} and op.ran == []
    assert "cancelled" in op.reports[-1][1] and ctx.window_manager.timers == []
    ctx.window = None  # background: no waiting
    assert Plain().invoke(ctx, StandInEvent("NONE")) == {"FINISHED"}


def test_a_modal_job_prepares_only_after_the_wait_in_the_same_handler(warm_up, child_running, fr):
    _, Job = _operators(warm_up, importlib.import_module(f"{PACKAGE}.facerecon_addon.modal_job"))
    op, ctx = Job(), StandInContext()
    assert op.invoke(ctx, StandInEvent("NONE")) == {"RUNNING_MODAL"} and op.ran == []
    child_running["running"] = False
    assert op.modal(ctx, StandInEvent("TIMER")) == {"RUNNING_MODAL"} and op.ran == ["prepare"]
    state = {"RUNNING_MODAL"}
    while state == {"RUNNING_MODAL"}:
        state = op.modal(ctx, StandInEvent("TIMER"))
    assert state == {"FINISHED"} and op.ran == ["prepare", "finish"]
    assert ctx.window_manager.handlers == [op] and ctx.window_manager.timers == [] and ctx.window_manager.ended
