"""Replay check: re-solve a recorded run and compare with its commands.

`tfnmpc replay-check BAG [--params FILE]... [--tolerance N]`

The recorded states (those whose stamps the commands carry, in command order) and the recorded
terrain models are fed through a fresh `GuidanceOCP` built from the params files, exactly as the
guidance node does it: same state decoding (`nodes/convert.odometry_to_state`, via report.load_run),
same terrain model objects, clearance h_c taken from the terrain model, and a cold start whenever
a *different* terrain model comes into force (the node's `node.reset_on_new_terrain`, true by
default; read from the guidance entries of the params files). The model in force for a command is
the last one received before it. The OCP is deterministic for a given sequence of solves (same
warm-start history), so a bag made by the same code on the same machine gives max |u_replayed -
u_recorded| = 0.0; beyond the tolerance below it means different code, parameters, or a missing
state in the bag (which breaks
the warm-start chain: such commands are counted in `missing_states` and the check fails; likewise
solves of the node that the bag lacks, found from the running `solves` count of the guidance
diagnostics: `unrecorded_solves`).

Tolerance (`replay_tolerance_n`): the same code on another CasADi, BLAS or CPU gives the same optimum
only to within the solver tolerance. IPOPT stops at a scaled KKT error <= guidance.tolerance (1e-10); the
input error is that times the inverse curvature of the cost in u (1 / (2 w_u) = 312 for w_u = 0.0016),
and it is carried along the warm-start chain. REPLAY_TOLERANCE_FACTOR = 1e4 covers both with a margin:
1e-6 N, six orders below any change a real regression makes (a changed weight or step moves u by
> 1e-3 N). The default --tolerance of the command is this value.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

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
    recorded_u: np.ndarray          # (K, 2)
    replayed_u: np.ndarray          # (K, 2)
    worst_index: int                # command with the largest difference (-1 if none)
    terrain_resets: int = 0         # cold starts after a terrain model change
    missing_states: int = 0         # recorded commands that could not be replayed (no state)
    replay_failures: int = 0        # replayed solves that did not succeed
    unrecorded_solves: int = 0      # solves of the node missing from the bag (gaps in its solve count)

    @property
    def complete(self) -> bool:
        return self.missing_states == 0 and self.unrecorded_solves == 0

    def passed(self, tolerance: float = 0.0) -> bool:
        return self.complete and self.num_commands > 0 and self.max_abs_diff_n <= tolerance

    def summary(self) -> str:
        lines = [f"replayed {self.num_commands} commands of {self.bag}: max |du| = {self.max_abs_diff_n!r} N"]
        if self.worst_index >= 0 and self.max_abs_diff_n > 0:
            k = self.worst_index
            lines.append(f"  worst at command {k} (stamp {self.stamps_ns[k] * 1e-9:.3f} s): recorded "
                         f"{self.recorded_u[k].tolist()}, replayed {self.replayed_u[k].tolist()}")
            first = int(np.argmax(self.abs_diffs_n > 0))
            lines.append(f"  first difference at command {first} (stamp {self.stamps_ns[first] * 1e-9:.3f} s)")
        if self.terrain_resets:
            lines.append(f"  {self.terrain_resets} cold start(s) after a terrain model change")
        if self.missing_states:
            lines.append(f"  {self.missing_states} recorded command(s) have no recorded state: replay incomplete")
        if self.unrecorded_solves:
            lines.append(f"  {self.unrecorded_solves} solve(s) of the guidance node are not in the bag (recording "
                         "started late or dropped commands): its warm-start history cannot be reproduced")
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


def replay_run(run, config, reset_on_new_terrain: bool = True) -> ReplayResult:
    """Replay a report.RunData through a fresh GuidanceOCP built from `config`."""
    from ..core.guidance.ocp import GuidanceOCP
    from ..core.guidance.plan import path_plan
    from ..core.terrain.profile import TerrainModel

    ocp = GuidanceOCP(config.vehicle, config.guidance, config.aero, config.truth.pitch_offset_rad)
    K = len(run.u)
    replayed = np.empty((K, 2))
    current = None
    terrain = plan = None
    resets = failures = 0
    for k in range(K):
        model = run.terrain_models[run.model_index[k]]
        if current is None or not model.same_as(current):
            if current is not None and reset_on_new_terrain:
                ocp.reset()
                resets += 1
            current = model
            terrain = TerrainModel(length_m=model.length_m, coefficients=np.array(model.coefficients))
            # the guidance node's plan of this terrain (nodes/guidance.py), made the same way
            plan = (path_plan(config, terrain, current.floor, current.clearance_m)
                    if config.guidance.plan_enabled else None)
        sol = ocp.solve(run.x[k], terrain, clearance_m=current.clearance_m, floor=current.floor, plan=plan)
        replayed[k] = sol.u0
        failures += not sol.success
    diffs = _abs_diff(replayed, run.u)
    per_cmd = np.max(np.abs(diffs), axis=1) if K else np.zeros(0)
    worst = int(np.argmax(per_cmd)) if K else -1
    return ReplayResult(bag=str(run.path), num_commands=K, max_abs_diff_n=float(per_cmd[worst]) if K else 0.0,
                        diffs_n=diffs, abs_diffs_n=per_cmd, stamps_ns=run.stamps_ns.copy(),
                        recorded_u=run.u.copy(), replayed_u=replayed, worst_index=worst,
                        terrain_resets=resets, missing_states=run.commands_without_state,
                        replay_failures=failures, unrecorded_solves=unrecorded_solves(run.solve_counts))


REPLAY_TOLERANCE_FACTOR = 1e4


def replay_tolerance_n(guidance=None) -> float:
    """Largest |du| (N) a replay of the same code may show: REPLAY_TOLERANCE_FACTOR x solver tolerance."""
    from ..core.params import GuidanceParams

    return REPLAY_TOLERANCE_FACTOR * (guidance or GuidanceParams()).tolerance


def replay_check(bag_path, params_files=(), reset_on_new_terrain: bool | None = None) -> ReplayResult:
    """Replay the bag's states through a fresh GuidanceOCP from the params; compare with its commands."""
    from ..core.params import load_config

    config = load_config(list(params_files))
    if reset_on_new_terrain is None:
        reset_on_new_terrain = reset_on_new_terrain_setting(params_files)
    run = load_run(bag_path)
    return replay_run(run, config, reset_on_new_terrain)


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
