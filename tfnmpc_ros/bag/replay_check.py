"""Replay check: re-fly a recorded run through a fresh guidance and compare the commands flown.

`tfnmpc replay-check BAG [--params FILE]... [--tolerance N]`

The recorded states (those whose stamps the commands carry, in command order) and terrain models go
through the guidance node's own core, built from the params files: core/guidance/session.py (OCP, path
plan, terrain model in force, parameter take-over) and core/guidance/tick.py with the fallback state
machine of core/guidance/fallback.py, tick by tick as the node ran them:
  - states are decoded as the node decodes them (`nodes/convert.odometry_to_state`, via report.load_run);
    the terrain model in force for a command is the last one received before it, with its h_c and floor;
    a *different* model cold starts, drops the fallback's plan and re-plans when node.reset_on_new_terrain
    (true by default; read from the guidance entries of the params files);
  - a failed solve of the node (its tick diagnostic's mode is plan or safe) is a failed solve here: the
    replay flies the fallback's previous plan or safe command and cold starts the next solve, as the node
    did. A failure the replayed solver does not reproduce (an injected fault, a solver time limit on a
    slower machine) is followed and counted (`followed_failures`); a replayed solve that fails where the
    node's did not shows as a mode difference (`mode_mismatches`) and fails the check. A solve the node
    cut off at its tick budget (mode shifted) is followed as a budget cut (the shifted previous solution,
    warm start kept); the replay solves without a time limit, so the warm start after it is the replay's
    converged solve, not the node's cut iterate, and the next commands agree only to the solver
    tolerance;
  - a tick the node solved before its background path plan was ready (diagnostic plan_in_force = 0) is
    solved without the plan here too;
  - in-flight parameter sets of the guidance (its /parameter_events, recorded by default) take over at the
    tick its diagnostics name (`parameter_set`, the number of the set in force) with a new OCP and, when
    the plan depends on them, a new plan. A set in force that the bag lacks makes the replay incomplete
    (`missing_parameter_sets`);
  - with estimator.enabled the guidance node's terrain estimator is replayed too: the bag's states and
    /tfnmpc/range readings feed it, each tick up to the newest reading the node had fused then (its tick
    diagnostic's range_stamp_ns), and the replayed solves fly its estimate as the node did;
  - what is compared is the command flown: each published /tfnmpc/command against the replayed fallback
    decision (made exact by the OCP's input set: clipped into the input box, or projected onto the exact
    thrust limits).
A bag holds no start-up parameters: the design is the params files given (the defaults without any). A
design that needs what the bag lacks (guidance.floor_enabled, the default, over terrain models without a
floor, as in a bag flown with config/paper.yaml) is an input error saying so.

The OCP is deterministic for a given sequence of solves (same warm-start history), so a bag made by the
same code on the same machine gives max |u_replayed - u_recorded| = 0.0; beyond the tolerance below it
means different code, parameters, or a missing state in the bag (which breaks the warm-start chain: such
commands are counted in `missing_states` and the check fails; likewise solves of the node that the bag
lacks, found from the running `solves` count of the guidance diagnostics: `unrecorded_solves`). Ticks the
node flew without a fresh state (the safe command from a predicted state) carry no recorded state and
count as missing states.

Tolerance (`replay_tolerance_n`): the same code on another CasADi, BLAS or CPU gives the same optimum
only to within the solver tolerance. IPOPT stops at a scaled KKT error <= guidance.tolerance (1e-10); the
input error is that times the inverse curvature of the cost in u (1 / (2 w_u) = 312 for w_u = 0.0016),
and it is carried along the warm-start chain. REPLAY_TOLERANCE_FACTOR = 1e4 covers both with a margin:
1e-6 N, six orders below any change a real regression makes (a changed weight or step moves u by
> 1e-3 N). The default --tolerance of the command is this value.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.guidance.solvers import recorded_budget_exceeded
from .report import BagError, BagWarning, load_run

__all__ = ["ReplayResult", "replay_check", "replay_run", "reset_on_new_terrain_setting", "main"]


@dataclass
class ReplayResult:
    bag: str
    num_commands: int               # commands replayed
    max_abs_diff_n: float           # max over commands and both inputs of |u_replayed - u_recorded|
    diffs_n: np.ndarray             # (K, 2) u_replayed - u_recorded (0 where both are NaN)
    abs_diffs_n: np.ndarray         # (K,) max |diff| per command
    stamps_ns: np.ndarray           # (K,) command stamps
    recorded_u: np.ndarray          # (K, 2) the commands the node flew (published)
    replayed_u: np.ndarray          # (K, 2) the commands the replay flies
    worst_index: int                # command with the largest difference (-1 if none)
    terrain_resets: int = 0         # cold starts after a terrain model change
    missing_states: int = 0         # recorded commands that could not be replayed (no state)
    replay_failures: int = 0        # replayed solves that did not succeed
    unrecorded_solves: int = 0      # solves of the node missing from the bag (gaps in its solve count)
    replayed_modes: list = dataclasses.field(default_factory=list)  # (K,) nmpc / plan / safe
    followed_failures: int = 0      # failed solves of the node the replayed solver did not reproduce
    mode_mismatches: int = 0        # commands whose replayed mode differs from the recorded one
    parameter_sets: int = 0         # in-flight parameter sets applied
    missing_parameter_sets: int = 0  # parameter sets in force in the node that the bag does not hold

    @property
    def complete(self) -> bool:
        return self.missing_states == 0 and self.unrecorded_solves == 0 and self.missing_parameter_sets == 0

    def passed(self, tolerance: float = 0.0) -> bool:
        return (self.complete and self.num_commands > 0 and self.max_abs_diff_n <= tolerance
                and self.mode_mismatches == 0)

    def summary(self) -> str:
        lines = [f"replayed {self.num_commands} commands of {self.bag}: max |du| = {self.max_abs_diff_n!r} N"]
        if self.worst_index >= 0 and self.max_abs_diff_n > 0:
            k = self.worst_index
            lines.append(f"  worst at command {k} (stamp {self.stamps_ns[k] * 1e-9:.3f} s): recorded "
                         f"{self.recorded_u[k].tolist()}, replayed {self.replayed_u[k].tolist()}")
            first = int(np.argmax(self.abs_diffs_n > 0))
            lines.append(f"  first difference at command {first} (stamp {self.stamps_ns[first] * 1e-9:.3f} s)")
        fallback = {m: self.replayed_modes.count(m) for m in ("plan", "shifted", "safe") if m in self.replayed_modes}
        if fallback:
            lines.append("  fallback commands: " + ", ".join(f"{n} {m}" for m, n in fallback.items()))
        if self.followed_failures:
            lines.append(f"  {self.followed_failures} failed solve(s) of the node not reproduced by the replayed "
                         "solver (injected faults or time limits): followed as recorded")
        if self.mode_mismatches:
            lines.append(f"  {self.mode_mismatches} command(s) in another mode than the node's (a replayed solve "
                         "failed where the node's did not)")
        if self.parameter_sets:
            lines.append(f"  {self.parameter_sets} in-flight parameter set(s) applied")
        if self.terrain_resets:
            lines.append(f"  {self.terrain_resets} cold start(s) after a terrain model change")
        if self.missing_states:
            lines.append(f"  {self.missing_states} recorded command(s) have no recorded state: replay incomplete")
        if self.unrecorded_solves:
            lines.append(f"  {self.unrecorded_solves} solve(s) of the guidance node are not in the bag (recording "
                         "started late or dropped commands): its warm-start history cannot be reproduced")
        if self.missing_parameter_sets:
            lines.append(f"  {self.missing_parameter_sets} in-flight parameter set(s) of the node are not in the bag "
                         "(/parameter_events not recorded): replay incomplete")
        return "\n".join(lines)


def reset_on_new_terrain_setting(params_files=()) -> bool:
    """node.reset_on_new_terrain of the guidance node from the params files (later wins; default true)."""
    from ..core.params import ConfigError, read_params_file

    value = True
    for path in params_files:
        for node, params in read_params_file(path).items():
            last = node.rstrip("/").split("/")[-1]
            if last not in ("guidance", "**", "*"):
                continue
            if "node.reset_on_new_terrain" in params:
                v = params["node.reset_on_new_terrain"]
                if not isinstance(v, bool):
                    raise ConfigError(f"{path}: node.reset_on_new_terrain must be a bool, got {v!r}")
                value = v
    return value


def _abs_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    both_nan = np.isnan(a) & np.isnan(b)
    d = np.where(both_nan, 0.0, a - b)
    return np.where(np.isnan(d), np.inf, d)  # NaN on one side only: infinitely different


def unrecorded_solves(solve_counts) -> int:
    """Solves the node made that the bag lacks, from its running count (1, 2, ...; -1 = unknown)."""
    known = [int(c) for c in (solve_counts if solve_counts is not None else ()) if c >= 0]
    if not known:
        return 0
    gaps = known[0] - 1
    for a, b in zip(known, known[1:]):
        gaps += max(0, b - a - 1)
    return max(0, gaps)


def guidance_parameter_sets(run) -> list[dict]:
    """The guidance node's accepted in-flight sets in order: {parameter: value} of each (ROS's own
    parameters left out), from the bag's /parameter_events of the node its diagnostics name."""
    from ..nodes.common import is_ros_parameter

    node = run.guidance_node or "/guidance"
    sets = []
    for event in run.parameter_events:
        ours = {k: v for k, v in event.changed.items() if not is_ros_parameter(k)}
        if event.node == node and ours:
            sets.append(ours)
    return sets


def _guidance_with(guidance, changes: dict, where: str):
    """guidance params with the recorded `changes` ({"guidance.<field>": value}) applied (and validated)."""
    from ..core.params import ConfigError

    fields = {f.name for f in dataclasses.fields(guidance)}
    values = {}
    for name, value in changes.items():
        section, _, field = name.partition(".")
        if section != "guidance" or field not in fields:
            raise ConfigError(f"{where}: recorded parameter set {name} = {value!r} is not a guidance parameter")
        values[field] = tuple(value) if isinstance(value, list) else value
    try:
        return dataclasses.replace(guidance, **values)
    except ConfigError as exc:
        raise ConfigError(f"{where}: recorded parameter set {changes}: {exc}") from None


class _Replay:
    """The guidance node's core (session + tick loop) fed the recorded ticks of a bag."""

    def __init__(self, run, config, reset_on_new_terrain: bool, apply_parameter_sets: bool):
        from ..core.guidance.session import GuidanceSession
        from ..core.guidance.tick import TickLoop

        self.run, self.reset_on_new_terrain = run, reset_on_new_terrain
        self.session = GuidanceSession(config)
        # the state filter and the no-state path are not replayed: only the solve ticks' bookkeeping counts
        self.loop = TickLoop(config.vehicle, config.guidance.step_s, 1.0, 1.0)
        self.sets = guidance_parameter_sets(run) if apply_parameter_sets else []
        self.apply_parameter_sets = apply_parameter_sets
        self.model = None
        self.in_force = 0
        self.resets = self.followed = self.missing_sets = self.failures = 0
        self.ranges = _RangeReplay(run, config) if config.estimator.enabled else None

    def terrain(self, model) -> None:
        """The terrain model in force for this command (as the node's terrain model callback)."""
        from ..core.terrain.profile import TerrainModel

        if self.model is not None and model.same_as(self.model):
            return
        terrain = TerrainModel(length_m=model.length_m, coefficients=np.array(model.coefficients))
        changed = self.session.set_terrain(terrain, model.clearance_m, model.floor, self.reset_on_new_terrain)
        if self.ranges is not None and model.floor is not None:
            self.ranges.prior(terrain, model)
        if changed and self.reset_on_new_terrain:
            self.loop.fallback.forget()
            self.resets += self.model is not None
        self.model = model
        if self.session.missing():
            raise BagError(f"{self.run.path}: the bag's terrain model has no clearance floor, but the design "
                           "replayed has guidance.floor_enabled (the default): the run was flown with another "
                           "design (e.g. config/paper.yaml); pass its params files with --params")

    def parameters(self, number: int) -> None:
        """The node's parameter set `number` takes over at this tick (as the node's _swap_ocp)."""
        if not self.apply_parameter_sets or number <= self.in_force:
            return
        if number > len(self.sets):
            self.missing_sets = max(self.missing_sets, number - len(self.sets))
            return
        guidance = self.session.config.guidance
        for changes in self.sets[self.in_force:number]:
            guidance = _guidance_with(guidance, changes, f"{self.run.path}")
        self.session.take_over(self.session.build(guidance), guidance)
        self.in_force = number

    def tick(self, x, stamp: int, recorded_mode: str, plan_in_force: int = -1, recorded_status: str = "",
             range_stamp: int | None = None):
        """One solve tick: the node's solve, its verdict (a recorded failure or budget cut is followed),
        the fallback. plan_in_force 0: the node solved this tick without its path plan; range_stamp: the newest
        range reading the node had fused (the terrain estimator)."""
        s, loop = self.session, self.loop
        loop.state, loop.state_ns = np.asarray(x, dtype=float), int(stamp)
        loop.fallback.path_plan = s.path_plan if s.plan_in_force else None
        if self.ranges is not None:
            s.ground = self.ranges.ground(loop.state_ns, loop.state, range_stamp)
        result = loop.solve(lambda x_: s.solve(x_, use_plan=plan_in_force != 0), s.inputs)
        cut = recorded_mode == "shifted" or (recorded_mode == "track" and recorded_budget_exceeded(recorded_status))
        if result.why is not None:
            self.failures += 1
        elif cut:
            self.followed += 1
            result = dataclasses.replace(result, why="the node's solve was cut off by its tick budget here "
                                                     "(recorded)", budget_cut=True)
        elif recorded_mode in ("plan", "safe", "track"):
            self.followed += 1
            result = dataclasses.replace(result, why="the node's solve failed here (recorded)")
        d = loop.fly_solved(result, s.floor_fn, s.inputs, escape=s.escape.leaves_band(result.sol))
        s.after(d, result.sol, loop.state_ns * 1e-9)
        if self.ranges is not None:
            self.ranges.estimator.pitch_offset_rad = float(d.pitch_offset_rad)
        return d


class _RangeReplay:
    """The guidance node's terrain estimator fed the bag's states and /tfnmpc/range readings: at each tick the
    states up to its stamp and the readings up to the newest one the node had fused (its diagnostic's
    range_stamp_ns), so the estimate is the node's."""

    def __init__(self, run, config):
        from ..core.terrain.estimator import TerrainEstimator

        self.run, self.estimator = run, TerrainEstimator(config)
        self._state, self._reading = 0, 0
        if not run.ranges:
            import warnings

            warnings.warn(f"{run.path}: the design replayed has estimator.enabled but the bag holds no "
                          "/tfnmpc/range readings: the estimate falls back to the DEM", BagWarning, stacklevel=3)

    def prior(self, terrain, model) -> None:
        from ..core.terrain.ground_filter import GroundPrior

        if self.estimator.prior is not None and self.estimator.prior.terrain is terrain:
            return
        dem = model.dem_profile if model.dem_profile is not None else terrain.h_t(model.floor.p_x_m)
        self.estimator.set_prior(GroundPrior(terrain, model.floor, dem))

    def ground(self, stamp: int, x, range_stamp: int | None):
        run, est = self.run, self.estimator
        stamps = run.state_stamps_ns if run.state_stamps_ns is not None else np.zeros(0, dtype=np.int64)
        while self._state < len(stamps) and stamps[self._state] <= stamp:
            est.add_pose(int(stamps[self._state]), run.states[self._state])
            self._state += 1
        upto = stamp if range_stamp is None else min(stamp, int(range_stamp))
        while self._reading < len(run.ranges) and run.ranges[self._reading].stamp_ns <= upto:
            est.add_reading(run.ranges[self._reading])
            self._reading += 1
        return est.estimate(stamp, x) if est.prior is not None else None


def replay_run(run, config, reset_on_new_terrain: bool = True, apply_parameter_sets: bool = True) -> ReplayResult:
    """Replay a report.RunData through the guidance node's core built from `config` (module doc).

    apply_parameter_sets=False ignores the recorded in-flight parameter sets (a check that they matter)."""
    replay = _Replay(run, config, reset_on_new_terrain, apply_parameter_sets)
    K = len(run.u)
    modes_rec = run.modes if run.modes is not None else [""] * K
    sets_rec = run.parameter_sets if run.parameter_sets is not None else np.full(K, -1)
    planned_rec = run.plan_in_force if run.plan_in_force is not None else np.full(K, -1)
    fused_rec = run.range_stamps_ns if run.range_stamps_ns is not None else [None] * K
    replayed = np.empty((K, 2))
    modes = []
    for k in range(K):
        replay.terrain(run.terrain_models[run.model_index[k]])
        replay.parameters(int(sets_rec[k]))
        x = run.x[k] if run.solved_x is None else run.solved_x[k]  # what the node solved from
        d = replay.tick(x, run.stamps_ns[k], modes_rec[k], int(planned_rec[k]),
                        run.status[k] if k < len(run.status) else "",
                        None if fused_rec[k] is None else int(fused_rec[k]))
        replayed[k] = d.u
        modes.append(d.mode)
    diffs = _abs_diff(replayed, run.u)
    per_cmd = np.max(np.abs(diffs), axis=1) if K else np.zeros(0)
    worst = int(np.argmax(per_cmd)) if K else -1
    mismatches = sum(1 for a, b in zip(modes, modes_rec) if b and a != b)
    return ReplayResult(bag=str(run.path), num_commands=K, max_abs_diff_n=float(per_cmd[worst]) if K else 0.0,
                        diffs_n=diffs, abs_diffs_n=per_cmd, stamps_ns=run.stamps_ns.copy(),
                        recorded_u=run.u.copy(), replayed_u=replayed, worst_index=worst,
                        terrain_resets=replay.resets, missing_states=run.commands_without_state,
                        replay_failures=replay.failures, unrecorded_solves=unrecorded_solves(run.solve_counts),
                        replayed_modes=modes, followed_failures=replay.followed, mode_mismatches=mismatches,
                        parameter_sets=replay.in_force, missing_parameter_sets=replay.missing_sets)


REPLAY_TOLERANCE_FACTOR = 1e4


def replay_tolerance_n(guidance=None) -> float:
    """Largest |du| (N) a replay of the same code may show: REPLAY_TOLERANCE_FACTOR x solver tolerance."""
    from ..core.params import GuidanceParams

    return REPLAY_TOLERANCE_FACTOR * (guidance or GuidanceParams()).tolerance


def replay_check(bag_path, params_files=(), reset_on_new_terrain: bool | None = None,
                 apply_parameter_sets: bool = True) -> ReplayResult:
    """Replay the bag's states through a fresh guidance from the params; compare with its commands."""
    from ..core.params import load_config

    config = load_config(list(params_files))
    if reset_on_new_terrain is None:
        reset_on_new_terrain = reset_on_new_terrain_setting(params_files)
    run = load_run(bag_path)
    return replay_run(run, config, reset_on_new_terrain, apply_parameter_sets)


def build_parser(prog: str = "tfnmpc replay-check") -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description="Re-solve a recorded run and compare with its commands.")
    ap.add_argument("bag", help="bag: .mcap file or rosbag2 directory")
    ap.add_argument("--params", action="append", default=[], metavar="FILE",
                    help="params files of the run (repeatable)")
    ap.add_argument("--tolerance", type=float, default=None,
                    help="largest accepted |du| in N (default: 1e4 x guidance.tolerance of the params, "
                         "1e-6 N; 0.0 asks for bit-identical)")
    return ap


def main(argv=None) -> int:
    """0 if max |du| <= tolerance and every command was replayed, 1 otherwise, 2 on bad input."""
    from ..core.guidance.ocp import GuidanceError
    from ..core.params import ConfigError

    args = build_parser().parse_args(argv)
    if args.tolerance is not None and not args.tolerance >= 0:
        print("tfnmpc replay-check: error: --tolerance must be >= 0", file=sys.stderr)
        return 2
    with warnings.catch_warnings():
        warnings.simplefilter("always", BagWarning)
        warnings.showwarning = lambda message, *a, **k: print(f"tfnmpc replay-check: warning: {message}",
                                                              file=sys.stderr)
        try:
            result = replay_check(Path(args.bag), args.params)
        except (BagError, ConfigError, GuidanceError) as exc:
            print(f"tfnmpc replay-check: error: {exc}", file=sys.stderr)
            return 2
    if args.tolerance is None:
        from ..core.params import load_config

        args.tolerance = replay_tolerance_n(load_config(args.params).guidance)
    print(result.summary())
    ok = result.passed(args.tolerance)
    print(f"{'PASS' if ok else 'FAIL'}: max |du| = {result.max_abs_diff_n!r} N, tolerance {args.tolerance!r} N")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
