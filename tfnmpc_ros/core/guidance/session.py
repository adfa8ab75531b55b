"""One guidance's solver side without ROS: the OCP, the path plan and the terrain model in force.

The guidance node (nodes/guidance.py) and the replay check (bag/replay_check.py) each hold one
`GuidanceSession`, so a recorded run is replayed through the same steps as it was flown:
  - a *different* terrain model (length, h_c, coefficients or floor) cold starts the OCP when
    `reset_on_change` (the node's node.reset_on_new_terrain) and re-plans the path;
  - parameters set in flight take over at a tick (`take_over`) with a new OCP, so a cold start, and
    with a new path plan when they change what the plan depends on (PLAN_INPUTS);
  - `solve` solves from a state with the terrain model's h_c and floor, the guidance's h_min, the plan;
  - `inputs` is the OCP's input constraint set (the paper's box or the exact thrust rows) that the
    fallback judges each solve by and makes each flown command exact by;
  - `warm` says whether the next solve starts from the previous one (after the fallback's verdict,
    `after`: a failed solve resets the warm start, a flown one keeps it).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np

from ..params import Config, GuidanceParams
from .ocp import GuidanceOCP
from .plan import path_plan

# Guidance parameters the path plan depends on (a change re-plans).
PLAN_INPUTS = ("min_clearance_m", "weight_speed", "weight_altitude", "weight_u1", "weight_u2",
               "floor_weight_l1", "floor_weight_l2", "speed_weight_l1", "speed_weight_l2")

Log = Callable[[str, str], None]  # (level in "info" / "warning" / "error", text)


def _quiet(_level: str, _text: str) -> None:
    return None


class GuidanceSession:
    def __init__(self, config: Config, log: Log | None = None):
        self.config = config
        self.log = log or _quiet
        self.ocp = self.build(config.guidance)
        self.terrain = None              # core.terrain.profile.TerrainModel in force
        self.clearance_m = config.guidance.clearance_m  # h_c: comes with the terrain model
        self.floor = None                # core.terrain.floor.FloorProfile of the terrain model, or None
        self.path_plan = None            # core.guidance.plan.PlanProfile (guidance.plan_enabled)
        self.warm = False
        self.parameter_updates = 0

    def build(self, guidance: GuidanceParams) -> GuidanceOCP:
        """A new OCP for `guidance` (the vehicle and aerodynamics stay)."""
        c = self.config
        return GuidanceOCP(c.vehicle, guidance, c.aero, c.truth.pitch_offset_rad)

    def take_over(self, ocp: GuidanceOCP, guidance: GuidanceParams) -> None:
        """Parameters set in flight: `ocp` (built by `build(guidance)`) is used from now on, cold."""
        old = self.config.guidance
        self.ocp = ocp
        self.config = dataclasses.replace(self.config, guidance=guidance)
        if any(getattr(old, n) != getattr(guidance, n) for n in PLAN_INPUTS):
            self.make_plan()  # the plan keeps h_min + margin: a new h_min needs a new plan
        self.warm = False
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
        0.2-2 s); without a plan (a failed plan solve) the guidance flies without the terminal cost."""
        self.path_plan = None
        if not self.config.guidance.plan_enabled or self.missing():
            return
        t0 = time.perf_counter()
        try:
            plan = path_plan(self.config, self.terrain, self.floor, self.clearance_m)
        except Exception as exc:  # noqa: BLE001 - no plan: the guidance flies without the terminal cost
            self.log("error", f"path plan failed ({type(exc).__name__}: {exc}); flying without it")
            return
        if not plan.success:
            self.log("warning", f"path plan did not converge ({plan.status}); flying without it")
        else:
            self.log("info", f"path plan: {plan.t[-1]:.1f} s over {plan.length_m:.0f} m "
                             f"in {time.perf_counter() - t0:.2f} s")
        self.path_plan = plan

    def required_altitude(self, p_x):
        """h_floor(p_x) + h_min of the floor in force: the floor function of the safe command."""
        return self.floor.at(p_x) + self.config.guidance.min_clearance_m

    @property
    def floor_fn(self):
        return self.required_altitude if self.floor is not None else None

    @property
    def inputs(self):
        """The input set of the OCP in force (input_set.py): what the fallback judges and flies by."""
        return self.ocp.input_set

    def solve_ocp(self, x, terrain, **kwargs):
        """ocp.solve with the plan in force (the solver call the node's solve_fn hook wraps)."""
        return self.ocp.solve(x, terrain, plan=self.path_plan, **kwargs)

    def solve(self, x, solve_fn=None):
        """Solve from x with the terrain model in force (h_c and floor from it, h_min of the guidance)."""
        return (solve_fn or self.solve_ocp)(x, self.terrain, clearance_m=self.clearance_m, floor=self.floor,
                                             min_clearance_m=self.config.guidance.min_clearance_m)

    def reset(self) -> None:
        """Forget the warm start."""
        self.ocp.reset()
        self.warm = False

    def after(self, decision) -> None:
        """The fallback's verdict of this tick (core/guidance/fallback.Decision) on the warm start."""
        if decision.reset_warm_start:
            self.reset()
        elif decision.mode == "nmpc":
            self.warm = True
