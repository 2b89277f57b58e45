"""The daemon's controller runner: each step on a worker thread, waited for at most its budget.

A controller's step is the user's code; one that never returns cannot be interrupted in the
thread that called it. So the daemon runs it on a thread of its own (`ThreadedRunner`, handed to
`racecar.control.pipeline.Pipeline`) and waits for the answer for the step's budget only. When
the budget runs out, the step is abandoned: `StepTimeout` tells `ControllerStep`, which brakes
the car with a reason naming the controller and holds it braked; the worker, still inside the
step, is left behind (a daemon thread: it never holds up the process's exit), and the next
step (a new pipeline's, after a re-arm or a reload) gets a new worker. The event loop waits for
at most the budget per scan, the time the controller was allowed anyway.

A step that hangs in Python code keeps the GIL busy: the loop then runs, at worst, one switch
interval (`sys.getswitchinterval()`, 5 ms) late at each hand-over, but it runs, brakes and
answers signals. A step that hangs in a wait or in I/O costs nothing.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout

from racecar.control.command import DriveCommand
from racecar.control.controller import StepTimeout

_Job = tuple[Callable[[], DriveCommand], "Future[DriveCommand]"]


class ThreadedRunner:
    """A `StepRunner` whose steps run on a worker thread, abandoned past their budget."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self._clock = clock
        self._jobs: queue.SimpleQueue[_Job] | None = None
        self.abandoned = 0  # workers left behind in a step that did not return

    def _worker(self, jobs: queue.SimpleQueue[_Job]) -> None:
        while True:
            step, future = jobs.get()
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(step())
            except BaseException as err:  # noqa: BLE001 - handed to the waiting caller
                future.set_exception(err)

    def __call__(self, step: Callable[[], DriveCommand], budget_s: float) -> DriveCommand:
        if self._jobs is None:
            self._jobs = queue.SimpleQueue()
            threading.Thread(target=self._worker, args=(self._jobs,), name="controller",
                             daemon=True).start()
        future: Future[DriveCommand] = Future()
        started = self._clock()
        self._jobs.put((step, future))
        try:
            wish = future.result(timeout=budget_s)
        except FutureTimeout:
            self._jobs = None  # that worker is stuck in the step: the next one gets a new one
            self.abandoned += 1
            raise StepTimeout(None) from None
        elapsed = self._clock() - started
        if elapsed > budget_s:  # answered, but only after the wait gave up the GIL late
            raise StepTimeout(elapsed)
        return wish
