"""A long operator job that ``execute()`` runs at once and the UI steps modally, with progress and Esc.

An operator mixes in ``ModalJob`` and defines three methods:

- ``_prepare(context) -> job``: read the scene, check the input (raise ValueError to cancel);
- ``_steps(job)``: a generator that does the work and yields the fraction done (0..1);
- ``_finish(context, job, seconds)``: write the results and report.

``execute()`` (scripts, background mode, where Blender never calls ``invoke``/``modal``) drains
the generator; ``invoke()`` in the UI steps it from a timer for ``STEP_SECONDS`` per event with a
progress bar, and Esc closes it before ``_finish`` so the scene stays as it was. The job itself
touches bpy only in ``_prepare`` and ``_finish``, on the main thread. While the kernels' warm-up
still compiles, ``invoke()`` first waits for it (``warm_up.WaitsForKernels``): ``_prepare``
already builds surfaces, which runs kernels.
"""

import time

from .warm_up import WaitsForKernels

STEP_SECONDS = 0.05  # work per modal timer event, so the UI stays responsive


class ModalJob(WaitsForKernels):
    job_label = "Job"  # used in the cancel message

    def _start(self, context):
        try:
            return self._prepare(context)
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return None

    def execute(self, context):
        job = self._start(context)
        if job is None:
            return {"CANCELLED"}
        start = time.perf_counter()
        try:
            for _ in self._steps(job):
                pass
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._finish(context, job, time.perf_counter() - start)
        return {"FINISHED"}

    def _when_ready(self, context, event, in_modal):
        """``invoke()`` once no warm-up is running; ``in_modal``: called from the wait's ``modal()``,
        whose handler then steps the job."""
        if context.window is None:  # no UI to step in (background): do it all now
            return self.execute(context)
        self._job = self._start(context)
        if self._job is None:
            return {"CANCELLED"}
        self._gen = self._steps(self._job)
        self._t0 = time.perf_counter()
        wm = context.window_manager
        wm.progress_begin(0, 1000)
        self._timer = wm.event_timer_add(0.01, window=context.window)
        if not in_modal:
            wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _end(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        self._gen.close()

    def _modal_ready(self, context, event):
        if event.type == "ESC":
            self._end(context)
            self.report({"WARNING"}, f"{self.job_label} cancelled; nothing changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        until = time.perf_counter() + STEP_SECONDS
        try:
            while time.perf_counter() < until:
                context.window_manager.progress_update(int(1000 * next(self._gen)))
        except StopIteration:
            self._end(context)
            self._finish(context, self._job, time.perf_counter() - self._t0)
            return {"FINISHED"}
        except ValueError as exc:
            self._end(context)
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"RUNNING_MODAL"}
