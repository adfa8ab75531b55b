"""Path plan: a coarse whole-path optimum, flown once per path, that the receding-horizon guidance
uses as the target of a terminal cost.

Why: with Table 1's limits the vehicle pushes over along a radius of more than 1 km, so what it
should do now depends on terrain far beyond any preview that fits in N = 20 intervals. The terrain
along the path is known in advance (the terrain server sends all of it), so the best flight over the
whole path can be computed once, on a coarse grid, and its state where the preview ends stands in for
the cost-to-go the preview cannot see. The stage cost (eq 33), the limits and the floor inside the
preview are unchanged; only the end of the preview is pulled towards the plan.

Math names: t_P, X_P the plan's times and states [p_x, h, V_T, gamma]; x_T the terminal target.
The target is taken from where the vehicle is, not from the clock: x_T is the plan's state one
preview T after the plan passed the vehicle's downrange p_x,0. A vehicle that runs early or late
(wind, a late start) so meets the plan's shape at the right place, with the plan's timing from there.

The escape plan (envelope model with guidance.escape): where the plan with the attitude held cannot
keep its floor (h_min + plan_margin_m), the plan is solved again with the pitch free within
guidance.escape_pitch_rad, |dtheta| beyond the pitch band b costing guidance.plan_pitch_excess_weight
per rad (L1) and its floor penalties ESCAPE_FLOOR_SCALE times the guidance's (so it keeps its floor
exactly where the pitch can): it says where, and how far, the pitch must leave the band. Its pitch
offsets dtheta_P (one per interval) open the receding horizon's band ahead (`PlanProfile.pitch_band`,
ocp.py), before the terrain is inside the preview.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..params import Config
from ..vehicle.point_mass import NX

__all__ = ["PlanProfile", "path_plan"]

# The escape plan's floor penalties against the guidance's: the floor dominates any tracking gain.
ESCAPE_FLOOR_SCALE = 100.0
# A plan with the attitude held whose floor slack exceeds this (m) is followed by the escape plan.
ESCAPE_SLACK_M = 0.1
# The escape plan leaves the band where its |dtheta| exceeds the band by more than this (rad): the
# interior-point solve leaves round-off offsets elsewhere.
PITCH_TOL_RAD = 1e-3


@dataclass(frozen=True, eq=False)
class PlanProfile:
    """The plan's states X_P (K, 4) = [p_x, h, V_T, gamma] at times t_P (K,), p_x increasing."""

    t: np.ndarray
    x: np.ndarray
    length_m: float
    success: bool = True     # the plan's solver converged; the guidance ignores a plan that did not
    status: str = ""
    pitch_offset_rad: np.ndarray | None = None  # (K-1,) dtheta_P on each interval; None: attitude held
    u: np.ndarray | None = None   # (K-1, 2) the net forces [u1, u2] (N) of each interval
    escape: bool = False     # the escape plan (module docstring)
    floor_slack_max_m: float = 0.0  # the largest floor slack of the plan's solve

    def __post_init__(self) -> None:
        t = np.array(self.t, dtype=float).reshape(-1)
        x = np.array(self.x, dtype=float).reshape(t.size, -1) if t.size else np.zeros((0, NX))
        if t.size < 2 or x.shape[1] != NX:
            raise ValueError(f"plan needs >= 2 states of {NX} values, got shape {x.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
            raise ValueError("plan times and states must be finite")
        if np.any(np.diff(t) <= 0) or np.any(np.diff(x[:, 0]) <= 0):
            raise ValueError("plan times and downrange must increase")
        for name, a in (("t", t), ("x", x)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        for name, cols in (("pitch_offset_rad", 1), ("u", 2)):
            a = getattr(self, name)
            if a is None:
                continue
            a = np.array(a, dtype=float).reshape(t.size - 1, cols) if np.size(a) == (t.size - 1) * cols else None
            if a is None or not np.all(np.isfinite(a)):
                raise ValueError(f"plan {name}: need {t.size - 1} finite rows of {cols}")
            a = a.reshape(-1) if cols == 1 else a
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def at(self, p_x: float) -> tuple[np.ndarray, np.ndarray, float]:
        """The plan at downrange p_x: its state (linear), the forces and pitch offset of the interval
        there (held; past the end, the last ones; zeros where the plan has none)."""
        X = self.x
        x = np.array([np.interp(p_x, X[:, 0], X[:, i]) for i in range(NX)])
        k = int(np.clip(np.searchsorted(X[:, 0], p_x, side="right") - 1, 0, X.shape[0] - 2))
        u = np.zeros(2) if self.u is None else self.u[k].copy()
        dtheta = 0.0 if self.pitch_offset_rad is None else float(self.pitch_offset_rad[k])
        return x, u, dtheta

    def pitch_band(self, p_x, band_rad: float, lead_m: float, margin_rad: float) -> np.ndarray:
        """The pitch band at each downrange of `p_x`: band_rad, or where the plan's |dtheta| leaves it
        within [p - lead_m, p + lead_m], that |dtheta| plus margin_rad (the receding horizon may reach
        what the plan needs a little early, and a little further)."""
        p_x = np.asarray(p_x, dtype=float)
        if self.pitch_offset_rad is None:
            return np.full(p_x.shape, float(band_rad))
        need = np.abs(self.pitch_offset_rad)
        starts = self.x[:-1, 0]
        lo = np.searchsorted(starts, p_x - lead_m, side="left")
        hi = np.searchsorted(starts, p_x + lead_m, side="right")
        peak = np.array([need[max(a - 1, 0):max(b, a)].max(initial=0.0) for a, b in zip(lo, hi)])
        return np.where(peak > band_rad + PITCH_TOL_RAD, np.maximum(peak + margin_rad, band_rad), band_rad)

    def state_at(self, tau) -> np.ndarray:
        """X_P at plan time tau (linear; beyond the end, straight on at the final state)."""
        tau = float(tau)
        if tau >= self.t[-1]:
            x = self.x[-1].copy()
            x[0] += x[2] * math.cos(x[3]) * (tau - self.t[-1])
            return x
        return np.array([np.interp(tau, self.t, self.x[:, i]) for i in range(NX)])

    def target(self, p_x: float, horizon_s: float) -> np.ndarray:
        """x_T: the plan's state `horizon_s` after it passed downrange p_x."""
        tau0 = float(np.interp(p_x, self.x[:, 0], self.t, left=0.0, right=np.nan))
        if not math.isfinite(tau0):  # beyond the plan's end
            tau0 = self.t[-1] + (p_x - self.x[-1, 0]) / max(self.x[-1, 2], 1e-6)
        return self.state_at(tau0 + horizon_s)


def path_plan(config: Config, terrain, floor=None, clearance_m: float | None = None) -> PlanProfile:
    """The whole-path optimum on a grid of guidance.plan_step_s, from the nominal entry
    [0, h_t(0) + h_c, V_bar, 0] (h_c = clearance_m, default guidance.clearance_m), keeping
    h_min + plan_margin_m above the floor."""
    from .optimum import whole_path_optimum

    g = config.guidance
    h_c = g.clearance_m if clearance_m is None else float(clearance_m)
    config = config.replace(guidance=dataclasses.replace(
        g, clearance_m=h_c, min_clearance_m=g.min_clearance_m + g.plan_margin_m))
    x0 = np.array([0.0, float(terrain.h_t(0.0)) + h_c, config.vehicle.nominal_speed_mps, 0.0])
    floor = floor if g.floor_enabled else None
    log, _ = whole_path_optimum(config, terrain, floor, x0=x0, step_s=g.plan_step_s, tol=1e-6,
                                max_iterations=g.plan_max_iterations)
    plan = _profile(log, terrain)
    held_fails = not plan.success or plan.floor_slack_max_m > ESCAPE_SLACK_M
    if g.escape and g.escape_plan and floor is not None and held_fails:
        escape = _escape_plan(config, terrain, floor, x0)
        if escape.success:
            return escape
    return plan


def _escape_plan(config: Config, terrain, floor, x0) -> "PlanProfile":
    """The escape plan (module docstring) from x0."""
    from .optimum import whole_path_optimum

    g = config.guidance
    config = config.replace(guidance=dataclasses.replace(
        g, floor_weight_l1=ESCAPE_FLOOR_SCALE * g.floor_weight_l1,
        floor_weight_l2=ESCAPE_FLOOR_SCALE * g.floor_weight_l2))
    log, _ = whole_path_optimum(config, terrain, floor, x0=x0, step_s=g.plan_step_s, tol=1e-6,
                                max_iterations=g.plan_max_iterations, escape_band_rad=g.escape_pitch_rad)
    return _profile(log, terrain, escape=True)


def _profile(log, terrain, escape: bool = False) -> "PlanProfile":
    """The PlanProfile of a whole-path optimum's RunLog (its forward part; not a success if it turned
    back), with its largest floor slack."""
    p_x = log.x[:, 0]
    keep = np.concatenate([[True], np.diff(p_x) > 1e-9])  # V_T > 0; guard against round-off
    success, status = bool(log.success.all()), log.status[0] if log.status else ""
    if np.any(np.diff(p_x[keep]) <= 0):
        # The coarse optimum turned back (V_T < 0 between its nodes: terrain steeper than the vehicle
        # can follow). No plan then, as after a failed solve: the guidance flies without it (the
        # guidance node does the same when planning raises); the forward part is kept for the record.
        keep = np.concatenate([[True], p_x[1:] > np.maximum.accumulate(p_x)[:-1]])
        success, status = False, f"the plan's downrange decreases ({status})"
    starts = np.flatnonzero(keep)[:-1]  # each kept interval's inputs: those of the interval leaving its start
    pitch, u, slack = (getattr(log, name, None) for name in ("pitch_offset_rad", "u", "floor_slack_m"))
    return PlanProfile(t=log.t[keep], x=log.x[keep], length_m=float(terrain.length_m), success=success,
                       status=status, pitch_offset_rad=None if pitch is None else np.asarray(pitch)[starts],
                       u=None if u is None else np.asarray(u)[starts], escape=escape,
                       floor_slack_max_m=0.0 if slack is None else float(np.max(slack, initial=0.0)))


def solve_plan(config: Config, terrain, floor=None, clearance_m: float | None = None) -> tuple:
    """(plan or None, log level, text) of one `path_plan`: None when the solve raised (the guidance then
    flies without the terminal cost), the text what the guidance logs."""
    import time

    t0 = time.perf_counter()
    try:
        plan = path_plan(config, terrain, floor, clearance_m)
    except Exception as exc:  # noqa: BLE001 - no plan: the guidance flies without the terminal cost
        return None, "error", f"path plan failed ({type(exc).__name__}: {exc}); flying without it"
    if not plan.success:
        return plan, "warning", f"path plan did not converge ({plan.status}); flying without it"
    return plan, "info", (f"path plan: {plan.t[-1]:.1f} s over {plan.length_m:.0f} m "
                          f"in {time.perf_counter() - t0:.2f} s")


def _serve(conn_in, conn_out) -> None:
    """The plan worker's loop: solve the newest request waiting, send (request, solve_plan result)."""
    while True:
        try:
            msg = conn_in.recv()
            while msg is not None and conn_in.poll():  # requests superseded while the last one was solved
                msg = conn_in.recv()
        except EOFError:  # the guidance is gone
            return
        if msg is None:
            return
        request, args = msg
        conn_out.send((request, solve_plan(*args)))


PLAN_WORKER_NICE = 10


class PlanWorker:
    """Path plans solved in a child process (started on the first request, kept for the next ones, so a
    re-plan of the same problem shape builds nothing).

    Why a process: building the plan's NLP is Python code on CasADi's symbolic graph that holds the
    GIL for tens of ms at a time, for seconds; in a thread of the guidance node it starved the tick
    callbacks (measured on the ridge path under load: state ages at the solve growing to 0.3 s, ticks
    missed, where the same ticks with the plan in another process answered within 0.08 s). The child is
    `python -m tfnmpc_ros.core.guidance.plan FD_IN FD_OUT` (a plain subprocess: unlike multiprocessing's
    spawn it does not import the parent's main script), at nice +PLAN_WORKER_NICE; arguments and the
    PlanProfile go through two pipes, pickled (a few kB).
    `submit(request, args)`; `poll()` -> the newest (request, result) received, or None; `close()`
    ends the process at once (a plan being solved is dropped)."""

    def __init__(self):
        self._proc = None
        self._send = self._recv = None

    def _start(self) -> None:
        import os
        import subprocess
        import sys
        from multiprocessing.connection import Connection

        req_r, req_w = os.pipe()
        res_r, res_w = os.pipe()
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        self._proc = subprocess.Popen([sys.executable, "-m", __name__, str(req_r), str(res_w)],
                                      pass_fds=(req_r, res_w), env=env, stdin=subprocess.DEVNULL)
        os.close(req_r)
        os.close(res_w)
        try:  # from its start (its imports take a second of CPU): on a busy machine the ticks come first
            os.setpriority(os.PRIO_PROCESS, self._proc.pid, PLAN_WORKER_NICE)
        except (AttributeError, OSError):
            pass
        self._send, self._recv = Connection(req_w, readable=False), Connection(res_r, writable=False)

    def submit(self, request: int, args: tuple) -> None:
        if self._proc is None or self._proc.poll() is not None:
            self._start()
        self._send.send((request, args))

    def poll(self):
        out = None
        try:
            while self._recv is not None and self._recv.poll():
                out = self._recv.recv()
        except (EOFError, OSError):  # the worker died: the next request starts another
            self._close_pipes()
            self._proc = None
        return out

    @property
    def busy(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def _close_pipes(self) -> None:
        for conn in (self._send, self._recv):
            if conn is not None:
                conn.close()
        self._send = self._recv = None

    def close(self) -> None:
        if self._proc is not None:
            try:
                self._send.send(None)
            except (OSError, ValueError):
                pass
            try:
                self._proc.wait(0.5)
            except Exception:  # noqa: BLE001 - subprocess.TimeoutExpired: still solving
                self._proc.kill()  # a plan being solved: not worth waiting for
                self._proc.wait(5.0)
        self._close_pipes()
        self._proc = None


if __name__ == "__main__":  # the plan worker process (PlanWorker)
    import sys
    from multiprocessing.connection import Connection

    # through the imported module, so the plans pickle as tfnmpc_ros.core.guidance.plan.PlanProfile
    from tfnmpc_ros.core.guidance import plan as _plan

    _plan._serve(Connection(int(sys.argv[1]), writable=False), Connection(int(sys.argv[2]), readable=False))
