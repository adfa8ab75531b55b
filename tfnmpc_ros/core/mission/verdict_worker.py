"""The flyability verdict (verdict.py) in a background thread, for a caller that must not wait for it.

The verdict takes seconds of CPU (one whole-path optimum with IPOPT, two when the held attitude does not
keep h_min). `submit(request, config, fit, floor)` hands the worker one path: a request not started yet
is replaced by a newer one (only the newest model's verdict matters), one being solved runs to its end
(IPOPT is not stopped midway) and its result is delivered like any other, so the caller drops it by its
request number. `done(result)` is called in the worker thread with a VerdictResult; an exception in the
verdict becomes a result with `error` set, never an exception that ends the thread.

Solver construction holds ocp.BUILD_LOCK (optimum.py), so a build here never races one elsewhere in the
process; evaluating a built solver does not need it. CasADi releases the GIL while IPOPT iterates, so
the caller's thread keeps running. On Linux, where nice is per thread, the worker runs at nice
+PLAN_WORKER_NICE like the guidance's plan worker: on a small machine the guidance's ticks come first.
`close` waits for a verdict being solved: an interpreter that exits under a thread inside CasADi aborts.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable

from ..guidance.plan import PLAN_WORKER_NICE
from . import verdict as verdict_mod


@dataclass(frozen=True)
class VerdictResult:
    request: int                     # the number the caller submitted it with
    verdict: object | None           # verdict.Verdict, None when it failed
    error: str                       # "" or the exception that stopped it ("TypeName: message")
    time_s: float                    # wall time of the verdict


class VerdictWorker:
    """One background thread computing the verdict of the newest submitted path (module docstring)."""

    def __init__(self, done: Callable[[VerdictResult], None], name: str = "tfnmpc-verdict"):
        self._done = done
        self._cond = threading.Condition()
        self._job: tuple | None = None
        self._busy = False
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, request: int, config, fit, floor) -> None:
        """Compute the verdict of `fit` (with its clearance floor) for `config`; supersedes a pending one."""
        with self._cond:
            if self._closed:
                return
            self._job = (request, config, fit, floor)
            self._cond.notify()

    @property
    def idle(self) -> bool:
        """Nothing pending and nothing being solved."""
        with self._cond:
            return self._job is None and not self._busy

    def close(self) -> None:
        """Drop a pending request, wait for one being solved (its result is not delivered), end the thread."""
        with self._cond:
            self._closed = True
            self._job = None
            self._cond.notify()
        if self._thread is not threading.current_thread():
            self._thread.join()

    def _run(self) -> None:
        _lower_priority()
        while True:
            with self._cond:
                while self._job is None and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                job, self._job, self._busy = self._job, None, True
            result = _solve(*job)
            with self._cond:
                self._busy = False
                if self._closed:
                    return
                self._done(result)  # under the lock: never called once close() has returned


def _solve(request: int, config, fit, floor) -> VerdictResult:
    t0 = time.perf_counter()
    try:
        v = verdict_mod.verdict(config, fit, floor)
    except Exception as exc:  # noqa: BLE001 - a solver failure is a result to report, not a crash
        return VerdictResult(request, None, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0)
    return VerdictResult(request, v, "", time.perf_counter() - t0)


def _lower_priority() -> None:
    """nice +PLAN_WORKER_NICE for this thread only (Linux: a thread id is a task id; elsewhere
    PRIO_PROCESS would renice the whole process or another one, so nothing is done)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + PLAN_WORKER_NICE))
    except (AttributeError, OSError):
        pass
