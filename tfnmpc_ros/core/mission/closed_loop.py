"""The ROS-free closed loop: a guidance controller flying a vehicle model along one path.

Math names: x (model state), x_g = [p_x, h, V_T, gamma] (the state the guidance sees), u (N), dt (s).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..guidance.trajectory import RunLog, initial_guidance_state
from ..params import Config
from ..vehicle.exact_limits import command_limits, commanded_thrusts
from ..vehicle.simulator import Simulator, VehicleModel, make_model

# (t, x_g) -> (u, GuidanceSolution-like info) or (u, info, fallback.Decision): with the decision the
# log records its mode, whether the flown u is not the solve's own u0, and its pitch offset (the
# vehicle model's attitude reference); without it the tick's mode is not known ("") and the run has no
# counts by mode.
Controller = Callable[[float, np.ndarray], tuple]


# The closed loop's tick budget (`tick_budget`): off (unbounded solves, reproducible), wall (each solve
# stops at guidance.tick_budget_s of wall time, as the node does on the wall clock: the run depends on
# the machine and its load) or emulated (the same budget of emulated work time, solvers/deadline.py
# WorkClock: what the node flies on the calibrated machine, reproducible anywhere).
TICK_BUDGETS = ("off", "wall", "emulated")


def budget_mode(tick_budget) -> str:
    """One of TICK_BUDGETS from a `tick_budget` argument (False / True are off / wall)."""
    mode = ("wall" if tick_budget else "off") if isinstance(tick_budget, bool) else tick_budget
    if mode not in TICK_BUDGETS:
        raise ValueError(f"tick_budget must be one of {TICK_BUDGETS} (or a bool), got {tick_budget!r}")
    return mode


def guidance_controller(config: Config, terrain, floor=None, tick_budget=False, solve=None,
                        ground=None) -> Controller:
    """The guidance node's controller without ROS: a fresh GuidanceOCP built from `config`, the path plan
    of `terrain` and the fallback state machine (core/guidance/fallback.py `Fallback`), judging and flying
    by the OCP's own input set: a failed solve is never flown; the last good solution's plan is, while
    it lasts, then the safe command, and the next solve cold starts. `tick_budget` (TICK_BUDGETS) bounds
    each solve as the node does; bounded, the OCP is first solved from the path's nominal entry without
    a budget, as the node does in the background before the first state (its solution is never flown:
    it is the warm start of the first tick). `solve` (default ocp.solve) is the solver call, with
    ocp.solve's signature (tests wrap it). `ground` (core/mission/ground_run.py GroundGuidance: the terrain
    estimator) gives each tick the ground to fly over: its estimate goes to the solve (`ground=`), its floor
    replaces `floor` in the solve and in the safe command and the path plan is moved onto it, tick by tick."""
    from ..guidance.escape import EscapeMonitor
    from ..guidance.fallback import Fallback, Solved
    from ..guidance.ocp import GuidanceOCP
    from ..guidance.plan import path_plan

    ocp = GuidanceOCP(config.vehicle, config.guidance, config.aero, config.truth.pitch_offset_rad)
    solve = solve or ocp.solve
    plan = path_plan(config, terrain, floor) if config.guidance.plan_enabled else None
    h_min = config.guidance.min_clearance_m
    floor_fn = (lambda p_x: floor.at(p_x) + h_min) if floor is not None else None
    fallback = Fallback(config.vehicle, config.guidance.step_s, inputs=ocp.input_set)
    fallback.path_plan = plan if plan is not None and plan.success else None
    mode = budget_mode(tick_budget)
    budget = {} if mode == "off" else {"budget_s": config.guidance.tick_budget_s, "emulate": mode == "emulated"}
    escape = EscapeMonitor(config.guidance)
    if mode != "off":
        entry = np.array([0.0, float(terrain.h_t(0.0)) + config.guidance.clearance_m,
                          config.vehicle.nominal_speed_mps, 0.0])
        ocp.set_pitch_band(escape.band_rad)
        ocp.solve(entry, terrain, floor=floor, plan=plan)

    def controller(t, x_g):
        ocp.set_pitch_band(escape.band_rad)
        tick_floor, tick_floor_fn, tick_plan, extra = floor, floor_fn, plan, {}
        if ground is not None:  # the estimated ground of this tick, never a new terrain model
            est = extra["ground"] = ground.estimate(t, x_g)
            tick_floor, tick_plan = est.floor, est.shifted_plan(plan)
            tick_floor_fn = lambda p_x: tick_floor.at(p_x) + h_min  # noqa: E731
        sol = solve(x_g, terrain, floor=tick_floor, plan=tick_plan, **budget, **extra)
        d = fallback.tick(t, x_g, Solved.of(sol, ocp.input_set), tick_floor_fn, escape=escape.leaves_band(sol))
        if d.reset_warm_start:
            ocp.reset()
        ocp.pitch_offset_flown = d.pitch_offset_rad
        escape.after(t, d, sol)
        if ground is not None:
            ground.after(d)
        return d.u, sol, d

    controller.ocp, controller.escape = ocp, escape
    return controller


def run_closed_loop(config: Config, terrain, controller: Controller | None = None,
                    model: VehicleModel | None = None, x0=None, end_m: float | None = None,
                    floor=None, tick_budget=False,
                    on_step: Callable[[float, np.ndarray], None] | None = None, sensor=None) -> RunLog:
    """Fly from x0 (default: paper's initial state) until p_x reaches the end of the path.

    `terrain` is a TerrainModel (length_m, coefficients, h_t) and `floor` the clearance floor
    (floor.FloorProfile; needed by the terrain-safe guidance). The default controller is
    `guidance_controller(config, terrain, floor, tick_budget)`. RunLog.modes holds the fallback mode
    of each tick when the controller reports it, RunLog.thrust_n the thrusts each command asks of the
    rotors at the state the controller was given (exact_limits.commanded_thrusts: what the guidance
    node publishes on /tfnmpc/thrust). `on_step(t, x_g)` is called after each step with the
    time and the state reached (progress displays). `sensor` (core/mission/ground_run.py RangeFlight: the
    range sensor in process) integrates each interval in pieces and takes its readings on the way.
    """
    if controller is None:
        controller = guidance_controller(config, terrain, floor, tick_budget)

    model = model or make_model(config)
    dt = config.guidance.step_s
    sim = Simulator(model, dt, config.sim.substeps)
    end_m = float(terrain.length_m if end_m is None else end_m)
    x_g = initial_guidance_state(config, terrain) if x0 is None else np.asarray(x0, dtype=float)
    x = model.initial_state(x_g)
    measure = getattr(model, "measured_state", model.guidance_state)
    limits = command_limits(config.vehicle, config.guidance, config.aero, config.truth.pitch_offset_rad)
    extra_of = getattr(model, "extra_state", None)
    extras = [] if extra_of is None else [extra_of(x)]
    if sensor is not None:
        sensor.start(model, x)
    max_steps = int(math.ceil(config.sim.max_time_s / dt))
    ts, xs, us, times, iters, oks, status = [0.0], [model.guidance_state(x)], [], [], [], [], []
    slacks, modes, adjusted, pitch, works, thrust = [], [], [], [], [], []
    for k in range(max_steps):
        if xs[-1][0] >= end_m:
            break
        seen = measure(x)
        u, info, *decision = controller(k * dt, seen)
        modes.append(decision[0].mode if decision else "")  # "": not known (no metrics by mode)
        adjusted.append(bool(decision[0].mode == "nmpc" and decision[0].adjusted) if decision else False)
        pitch.append(float(decision[0].pitch_offset_rad) if decision else 0.0)
        # the attitude reference goes with the command: the truth model's hold tracks theta_hold + dtheta
        u3 = np.append(np.asarray(u, dtype=float)[:2], pitch[-1])
        x = sim.advance(x, u3, dt) if sensor is None else sensor.advance(sim, x, u3, k, dt)
        if extra_of is not None:
            extras.append(extra_of(x))
        us.append(np.asarray(u, dtype=float))
        thrust.append(commanded_thrusts(config.vehicle, limits, seen, us[-1][:2], pitch[-1]))
        times.append(getattr(info, "solve_time_s", float("nan")))
        works.append(getattr(info, "work_s", float("nan")))
        iters.append(getattr(info, "iterations", -1))
        oks.append(bool(getattr(info, "success", True)))
        status.append(str(getattr(info, "status", "")))
        slacks.append(float(getattr(info, "floor_slack_max_m", 0.0)))
        ts.append((k + 1) * dt)
        xs.append(model.guidance_state(x))
        if on_step is not None:
            on_step(ts[-1], xs[-1])
    return RunLog(t=np.array(ts), x=np.array(xs), u=np.array(us).reshape(-1, 2),
                  solve_time_s=np.array(times), iterations=np.array(iters), success=np.array(oks),
                  floor_slack_m=np.array(slacks), status=status, reached_end=bool(xs[-1][0] >= end_m),
                  extra=np.array(extras) if extra_of is not None else None, modes=modes,
                  adjusted=np.array(adjusted, dtype=bool), pitch_offset_rad=np.array(pitch),
                  thrust_n=np.array(thrust).reshape(-1, 2), work_s=np.array(works))
