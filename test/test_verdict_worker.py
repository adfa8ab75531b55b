"""The verdict worker (core/mission/verdict_worker.py): the newest request wins, failures are results,
and close() waits for a solve in progress and delivers nothing after it. The verdict itself is replaced
by a stand-in that blocks until the test lets it go, so no ordering depends on timing."""

import threading

import pytest

from tfnmpc_ros.core.mission import verdict as verdict_mod
from tfnmpc_ros.core.mission.verdict_worker import VerdictWorker

pytestmark = pytest.mark.timeout(30)


class Gate:
    """A stand-in verdict: records the path it was asked for, waits for `release`, returns it."""

    def __init__(self):
        self.started = threading.Semaphore(0)
        self.release = threading.Semaphore(0)
        self.asked = []

    def __call__(self, config, fit, floor, suggest=False):
        self.asked.append(fit)
        self.started.release()
        assert self.release.acquire(timeout=20)
        if fit == "bad":
            raise RuntimeError("Infeasible_Problem_Detected")
        return f"verdict of {fit} for {config}"


@pytest.fixture()
def gate(monkeypatch):
    g = Gate()
    monkeypatch.setattr(verdict_mod, "verdict", g)
    return g


def _collector():
    got, arrived = [], threading.Semaphore(0)

    def done(result):
        got.append(result)
        arrived.release()
    return got, arrived, done


def test_a_newer_request_supersedes_a_pending_one(gate):
    got, arrived, done = _collector()
    worker = VerdictWorker(done)
    try:
        worker.submit(1, "c", "path 1", None)
        assert gate.started.acquire(timeout=10)  # 1 is being solved
        worker.submit(2, "c", "path 2", None)    # pending ...
        worker.submit(3, "c", "path 3", None)    # ... replaced before it started
        assert not worker.idle
        gate.release.release()
        assert arrived.acquire(timeout=10) and gate.started.acquire(timeout=10)
        gate.release.release()
        assert arrived.acquire(timeout=10)
        assert gate.asked == ["path 1", "path 3"]
        assert [(r.request, r.verdict, r.error) for r in got] == [(1, "verdict of path 1 for c", ""),
                                                                    (3, "verdict of path 3 for c", "")]
        assert all(r.time_s >= 0.0 for r in got)
        assert worker.idle  # nothing left: 2 was never solved
    finally:
        worker.close()


def test_a_failing_verdict_is_a_result_and_the_worker_goes_on(gate):
    got, arrived, done = _collector()
    worker = VerdictWorker(done)
    try:
        worker.submit(1, "c", "bad", None)
        gate.release.release()
        assert arrived.acquire(timeout=10)
        assert got[0].verdict is None and got[0].error == "RuntimeError: Infeasible_Problem_Detected"
        worker.submit(2, "c", "path 2", None)
        gate.release.release()
        assert arrived.acquire(timeout=10)
        assert got[1].request == 2 and got[1].verdict == "verdict of path 2 for c" and got[1].error == ""
    finally:
        worker.close()


def test_close_waits_for_the_solve_in_progress_and_delivers_nothing_after(gate):
    got, _arrived, done = _collector()
    worker = VerdictWorker(done)
    worker.submit(1, "c", "path 1", None)
    assert gate.started.acquire(timeout=10)
    closed = threading.Event()
    closer = threading.Thread(target=lambda: (worker.close(), closed.set()))
    closer.start()
    assert not closed.wait(0.2)  # still solving: close() waits for it
    gate.release.release()
    assert closed.wait(10)
    closer.join(5)
    assert got == [] and gate.asked == ["path 1"]
    worker.submit(2, "c", "path 2", None)  # after close: ignored
    assert gate.asked == ["path 1"]
