"""One guidance's solver side without ROS: the OCP, the path plan and the terrain model in force.

The guidance node (nodes/guidance.py) and the replay check (bag/replay_check.py) each hold one
`GuidanceSession`, so a recorded run is replayed through the same steps as it was flown:
  - a *different* terrain model (length, h_c, coefficients or floor) cold starts the OCP when
    `reset_on_change` (the node's node.reset_on_new_terrain) and re-plans the path;
  - parameters set in flight take over at a tick (`take_over`) with a new OCP, so a cold start, and
    with a new path plan when they change what the plan depends on (PLAN_INPUTS);
  - `solve` solves from a state with the terrain model's h_c and floor, the guidance's h_min, the plan,
    within a wall-time budget when one is given (guidance.tick_budget_s: ocp.solve's budget_s);
  - `inputs` is the OCP's input constraint set (the paper's box or the exact thrust rows) that the
    fallback judges each solve by and makes each flown command exact by;
  - `warm` says whether the next solve starts from the previous one (after the fallback's verdict,
    `after`: a failed solve resets the warm start, a flown one keeps it);
  - `escape` (escape.py) sets the pitch band of each solve and, in `after`, leaves it for the escape
    band or comes back.

Path plan in the background (`background_plan`, the node on the wall clock): the whole-path plan
(0.2-2 s, more on a loaded machine) is solved in a worker process (plan.PlanWorker: a thread would
share the GIL with the ticks while it builds its NLP), so no tick waits for it. Until it is ready the
guidance flies without it (the terminal cost off, as without a plan: `plan_in_force` false); `poll`, at
each tick, puts a finished plan in force. A newer plan request (another terrain model, a parameter
set) supersedes one not finished yet: its result is dropped. In the worker, CasADi construction holds
ocp.BUILD_LOCK as everywhere. `close` ends the worker. Without `background_plan` the plan is solved
where it is asked for (the closed loop, the replay check, the node on sim time, where lockstep makes
the run reproducible).
"""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..params import Config, GuidanceParams
from .escape import EscapeMonitor
from .fallback import ESCAPE, NMPC
from .ocp import GuidanceOCP
from .plan import PlanWorker, solve_plan

# Guidance parameters the path plan depends on (a change re-plans).
PLAN_INPUTS = ("min_clearance_m", "weight_speed", "weight_altitude", "weight_u1", "weight_u2",
               "floor_weight_l1", "floor_weight_l2", "speed_weight_l1", "speed_weight_l2")

Log = Callable[[str, str], None]  # (level in "info" / "warning" / "error", text)


def _quiet(_level: str, _text: str) -> None:
    return None


@dataclass
class _ColdStart:
    """A cold start solving in a worker thread (`GuidanceSession.cold_start`)."""

    thread: threading.Thread
    generation: int               # the session's warm-start generation it was started for
    result: dict                  # "sol" or "error", set by the thread


class GuidanceSession:
    def __init__(self, config: Config, log: Log | None = None, background_plan: bool = False):
        self.config = config
        self.log = log or _quiet
        self.background_plan = background_plan
        self._plan_request = 0            # number of the latest plan asked for
        self._worker = None               # plan.PlanWorker (background plans)
        self._waiting = False             # the latest plan is being solved in the background
        self._done = None                 # its result (plan.solve_plan), received, not yet in force
        self.ocp = self.build(config.guidance)
        self.escape = EscapeMonitor(config.guidance)  # the pitch band of each solve (escape.py)
        self.terrain = None              # core.terrain.profile.TerrainModel in force
        self.clearance_m = config.guidance.clearance_m  # h_c: comes with the terrain model
        self.floor = None                # core.terrain.floor.FloorProfile of the terrain model, or None
        # the terrain estimator's ground for the next solve (core/terrain/ground_filter.py GroundEstimate), set
        # by the caller each tick; None: the DEM. Never a new terrain model: no cold start, no re-plan.
        self.ground = None
        self.path_plan = None            # core.guidance.plan.PlanProfile (guidance.plan_enabled)
        self.warm = False
        self.parameter_updates = 0
        self._cold: _ColdStart | None = None  # a cold start in the background
        self._generation = 0              # bumped when the OCP's warm start is dropped or the OCP replaced

    def build(self, guidance: GuidanceParams) -> GuidanceOCP:
        """A new OCP for `guidance` (the vehicle and aerodynamics stay)."""
        c = self.config
        return GuidanceOCP(c.vehicle, guidance, c.aero, c.truth.pitch_offset_rad)

    def take_over(self, ocp: GuidanceOCP, guidance: GuidanceParams) -> None:
        """Parameters set in flight: `ocp` (built by `build(guidance)`) is used from now on, cold."""
        old = self.config.guidance
        self.ocp = ocp
        self.escape = EscapeMonitor(guidance)
        self.config = dataclasses.replace(self.config, guidance=guidance)
        if any(getattr(old, n) != getattr(guidance, n) for n in PLAN_INPUTS):
            self.make_plan()  # the plan keeps h_min + margin: a new h_min needs a new plan
        self.warm = False
        self._generation += 1
        self.parameter_updates += 1

    def differs(self, terrain, clearance_m: float, floor) -> bool:
        """Whether (terrain, h_c, floor) is another model than the one in force."""
        old, c = self.terrain, np.asarray(terrain.coefficients)
        return (old is None or terrain.length_m != old.length_m or clearance_m != self.clearance_m
                or c.shape != old.coefficients.shape or not np.array_equal(c, old.coefficients)
                or (floor is None) != (self.floor is None)
                or (floor is not None and not np.array_equal(floor.values, self.floor.values)))

    def set_terrain(self, terrain, clearance_m: float, floor, reset_on_change: bool = True) -> bool:
        """Put a terrain model in force; True if it differs from the previous one (then the caller drops
        the fallback's plan too when `reset_on_change`)."""
        changed = self.differs(terrain, clearance_m, floor)
        if changed and reset_on_change:
            self.reset()
        self.terrain, self.clearance_m, self.floor = terrain, clearance_m, floor
        if changed or self.path_plan is None:
            self.make_plan()
        return changed

    def missing(self) -> list[str]:
        """What the guidance still lacks to solve: "terrain model", "clearance floor"."""
        if self.terrain is None:
            return ["terrain model"]
        if self.config.guidance.floor_enabled and self.floor is None:
            return ["clearance floor"]
        return []

    def make_plan(self) -> None:
        """The whole-path plan of the current terrain (core/guidance/plan.py): one plan solve (typically
        0.2-2 s), here or in the background (module doc); without a plan (a failed plan solve) the
        guidance flies without the terminal cost."""
        self.path_plan = None
        self._plan_request += 1
        self._waiting, self._done = False, None
        if not self.config.guidance.plan_enabled or self.missing():
            return
        args = (self.config, self.terrain, self.floor, self.clearance_m)
        if not self.background_plan:
            self._put_in_force(solve_plan(*args))
            return
        if self._worker is None:
            self._worker = PlanWorker()
        self._worker.submit(self._plan_request, args)
        self._waiting = True

    def close(self) -> None:
        """End the background plan worker (a plan being solved is dropped) and wait for a cold start in
        the background (an interpreter that exits under a thread inside CasADi aborts)."""
        if self._cold is not None:
            self._cold.thread.join()
            self._cold = None
        if self._worker is not None:
            self._worker.close()
            self._worker = None
        self._waiting, self._done = False, None

    def _put_in_force(self, done: tuple) -> None:
        plan, level, text = done
        self.path_plan = plan
        self.log(level, text)

    def _finished(self):
        """The worker's result for the latest request, once it came (kept until `poll` takes it)."""
        if self._worker is not None and self._waiting:
            done = self._worker.poll()
            if done is not None and done[0] == self._plan_request:  # else superseded by a later request
                self._done = done[1]
        return self._done

    def poll(self) -> bool:
        """Put a finished background plan in force (at a tick); True if one came into force now."""
        done = self._finished()
        if done is None:
            return False
        self._waiting, self._done = False, None
        self._put_in_force(done)
        return True

    @property
    def plan_pending(self) -> bool:
        """Whether the plan asked for last is still being solved in the background."""
        if self._finished() is not None:
            return False
        if self._waiting and not self._worker.busy:
            self._waiting = False  # the worker died: no plan (the guidance flies without it)
        return self._waiting

    @property
    def plan_in_force(self) -> bool:
        """Whether the solve uses a path plan now (a converged one; the OCP ignores one that did not)."""
        return self.path_plan is not None and self.path_plan.success

    def required_altitude(self, p_x):
        """h_floor(p_x) + h_min of the floor in force (the estimated ground's when there is one): the floor
        function of the safe command."""
        floor = self.floor if self.ground is None else self.ground.floor
        return floor.at(p_x) + self.config.guidance.min_clearance_m

    @property
    def floor_fn(self):
        return self.required_altitude if self.floor is not None else None

    @property
    def inputs(self):
        """The input set of the OCP in force (input_set.py): what the fallback judges and flies by."""
        return self.ocp.input_set

    def solve_ocp(self, x, terrain, use_plan: bool = True, **kwargs):
        """ocp.solve with the plan in force (the solver call the node's solve_fn hook wraps); with an
        estimated ground (`ground`) the plan is moved onto it."""
        plan = self.path_plan if use_plan else None
        if kwargs.get("ground") is not None:
            plan = kwargs["ground"].shifted_plan(plan)
        return self.ocp.solve(x, terrain, plan=plan, **kwargs)

    def solve(self, x, solve_fn=None, budget_s: float | None = None, use_plan: bool = True):
        """Solve from x with the terrain model in force (h_c and floor from it, h_min of the guidance),
        within `budget_s` wall seconds when given; `use_plan` False solves without the path plan (the
        replay of a tick the node flew before its plan was ready)."""
        kwargs = {} if use_plan else {"use_plan": False}
        self.ocp.set_pitch_band(self.escape.band_rad)  # the band, or the escape's
        if budget_s is not None:
            kwargs["budget_s"] = budget_s
        floor = self.floor
        if self.ground is not None:  # the estimated ground: its floor, and its offset on h_r
            floor, kwargs["ground"] = self.ground.floor, self.ground
        return (solve_fn or self.solve_ocp)(x, self.terrain, clearance_m=self.clearance_m, floor=floor,
                                             min_clearance_m=self.config.guidance.min_clearance_m, **kwargs)

    def reset(self) -> None:
        """Forget the warm start."""
        self.ocp.reset()
        self.warm = False
        self._generation += 1

    def cold_start(self, x=None, solve_fn=None) -> str:
        """Bounded ticks, a cold start that did not fit a tick's budget (15-30 IPOPT iterations, 0.03-0.3 s;
        more on steep terrain or a busy machine): solved from x in a worker thread, unbounded, while the
        ticks go on without a solve (IPOPT works outside the GIL). The first call (with x) starts it
        ("started"); the next ones (at the ticks, without x) answer "running", "ready" (solved: the OCP
        is warm, solve this tick as usual) or "failed" (a failed solve, or one that outlived its OCP's
        warm start: reset, new terrain, parameters taken over; the next tick solves cold again)."""
        if self._cold is None:
            def work(box: dict):
                try:
                    box["sol"] = self.solve(x, solve_fn)
                except Exception as exc:  # noqa: BLE001 - a failed cold start is retried
                    box["error"] = exc

            result: dict = {}
            thread = threading.Thread(target=work, args=(result,), name="guidance_cold_start")  # close() joins it
            self._cold = _ColdStart(thread, self._generation, result)
            thread.start()
            return "started"
        cold = self._cold
        if cold.thread.is_alive():
            return "running"
        self._cold = None
        if cold.generation != self._generation:
            self.ocp.reset()  # solved for a warm start that is gone: drop what it left
            return "failed"
        sol = cold.result.get("sol")
        if sol is None or not getattr(sol, "success", False):
            self.reset()
            return "failed"
        self.warm = True
        return "ready"

    @property
    def cold_start_pending(self) -> bool:
        """A background cold start was started and not yet answered "ready" or "failed"."""
        return self._cold is not None

    @property
    def cold_start_running(self) -> bool:
        return self._cold is not None and self._cold.thread.is_alive()

    def after(self, decision, sol=None, t_s: float = 0.0):
        """The fallback's verdict of this tick (core/guidance/fallback.Decision) on the warm start, the
        pitch offset flown (the next solve's pitch-rate rows start there) and the escape (escape.py;
        `sol` the tick's solution, at time t_s): the escape's Transition, or None."""
        self.ocp.pitch_offset_flown = decision.pitch_offset_rad
        change = self.escape.after(t_s, decision, sol)
        good = decision.mode in (NMPC, ESCAPE)
        if decision.reset_warm_start:
            self.reset()
        elif good or decision.budget_cut:
            self.warm = True  # a cut solve's iterate is the next solve's start
        return change
