"""Figures and metrics of a recorded run: `tfnmpc report BAG [--out DIR] [--params FILE]...`.

`load_run(bag)` decodes a bag (our recorder's MCAP or rosbag2's; a single `.mcap` file or a rosbag2
directory; a truncated file without summary is read up to its last intact chunk) into arrays sampled
at the guidance ticks: the k-th tick is the k-th /tfnmpc/command (in receive order), its state the
/tfnmpc/state whose stamp equals the command's stamp, plus the final state one guidance interval
after the last command when it was recorded. Messages are decoded with rclpy's own CDR
deserializer and the nodes' conversions (`nodes/convert.py`), so the numbers are exactly those the
nodes saw.

`report(bag, out_dir, params_files)` writes fig2_terrain.png / fig3_tracking.png / fig4_inputs.png,
metrics.json and flight.{geojson,kml,gpx} (the path and the flown track coloured by clearance error,
lon/lat WGS 84; core/mission/gis_export.py) into out_dir, prints the metrics table and returns the metrics
dict, computed by the
one definition `core.metrics.compute_metrics` over `RunData.flown()` (the ticks up to the first state
at or past the end of the path, as the core closed loop counts them):
  h_r    reference_altitude() with the /tfnmpc/terrain_model in force at each tick (the last model
         received before the command; the first model for commands recorded before any model),
  h_dem  the true DEM elevation under the vehicle, dem_elevation_along() on the fit rebuilt from the
         params files (the bag has no DEM); with truth.ground_* in the params the true ground the sim flew
         over is rebuilt too (core/terrain/ground.py) and clearance and sensor height are measured against it
         (and, as *_dem keys, against the DEM). The rebuilt coefficients are checked against the bag's
         last terrain model (1e-9); a mismatch is warned about (BagWarning): fig 2 and h_dem then
         describe another path than the one flown.
Errors (unreadable file, missing states / commands / terrain model) raise BagError naming the file
and the topic.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.guidance.solvers import SUCCESS_STATUSES, recorded_solved  # noqa: F401 - SUCCESS_STATUSES is re-exported
from .ticks import pair_commands, per_stamp, with_final_state

__all__ = ["BagError", "BagWarning", "TerrainModelMsg", "RunData", "load_run", "report", "main",
           "SUCCESS_STATUSES", "TERRAIN_MATCH_TOL"]

# Rebuilt terrain fit vs the bag's terrain model.
TERRAIN_MATCH_TOL = 1e-9
MCAP_MAGIC = b"\x89MCAP0\r\n"

EXPECTED_TYPES = {
    "/tfnmpc/state": "nav_msgs/msg/Odometry",
    "/tfnmpc/command": "geometry_msgs/msg/WrenchStamped",
    "/tfnmpc/thrust": "geometry_msgs/msg/WrenchStamped",
    "/tfnmpc/reference_path": "nav_msgs/msg/Path",
    "/tfnmpc/terrain_model": "std_msgs/msg/Float64MultiArray",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/parameter_events": "rcl_interfaces/msg/ParameterEvent",
}


class BagError(ValueError):
    """The bag cannot be used: unreadable, or lacking a topic. The message names file and topic."""


class BagWarning(UserWarning):
    """Something in the bag is suspicious but the report can still be made."""


@dataclass(frozen=True)
class TerrainModelMsg:
    """One /tfnmpc/terrain_model message: data = [L, h_c, c_0 .. c_n] (+ [ds, floor] if it has one)."""

    log_time_ns: int
    length_m: float
    clearance_m: float
    coefficients: np.ndarray
    floor: object = None  # core.floor.FloorProfile or None
    dem_profile: np.ndarray | None = None  # the DEM at the floor's samples (the terrain estimator's prior)
    leg: object = None  # core.mission.leg path in the map frame (node.legs, map odometry), or None

    def same_as(self, other: "TerrainModelMsg | None") -> bool:
        def floor_key(m):
            return None if m.floor is None else (m.floor.spacing_m, m.floor.values.tobytes())

        return (other is not None and self.length_m == other.length_m
                and self.clearance_m == other.clearance_m
                and self.coefficients.shape == other.coefficients.shape
                and bool(np.array_equal(self.coefficients, other.coefficients))
                and floor_key(self) == floor_key(other))


@dataclass(frozen=True)
class ParameterEventMsg:
    """One /parameter_events message: the parameters a node changed in one accepted set."""

    log_time_ns: int
    stamp_ns: int
    node: str          # fully qualified node name
    changed: dict      # {name: value} of its changed_parameters


@dataclass
class RunData:
    """A recorded run at the guidance ticks. K = number of commands with a recorded state."""

    path: Path
    stamps_ns: np.ndarray          # (K,) command stamps = stamps of the states they were computed from
    command_log_ns: np.ndarray     # (K,) receive times of the commands
    x: np.ndarray                  # (K + f, 4) states [p_x, h, V_T, gamma] at the stamps (+ final, f = 0/1)
    t_s: np.ndarray                # (K + f,) state times relative to the first tick
    u: np.ndarray                  # (K, 2) commands [u1, u2]
    thrust: np.ndarray             # (K, 2) [T_R, T_F] published with each command (NaN if not recorded)
    solve_time_s: np.ndarray       # (K,) from the guidance diagnostics (NaN if not recorded)
    iterations: np.ndarray         # (K,) (-1 if not recorded)
    status: list                   # (K,) solver return status ("" if not recorded)
    terrain_models: list           # TerrainModelMsg in receive order
    model_index: np.ndarray        # (K + f,) index into terrain_models of the model in force at each tick
    reference_path: np.ndarray | None = None  # (P, 2) [p_x, h_r] of the last /tfnmpc/reference_path
    reached_end: bool | None = None  # from the sim's final diagnostic, None if not recorded
    end_stamp_ns: int | None = None  # sim time at which the sim finished (final diagnostic's stamp)
    has_final_state: bool = False
    commands_without_state: int = 0  # commands whose state was not recorded (left out above)
    solve_counts: np.ndarray | None = None  # (K,) the guidance's running solve count ("solves"), -1 unknown
    floor_slack_m: np.ndarray | None = None  # (K,) largest floor slack of each solve (NaN if not recorded)
    num_states: int = 0              # /tfnmpc/state messages in the bag
    survey_legs: int = 0             # a survey's leg count (the sim's node.legs), 0 for one path
    modes: list | None = None        # (K,) the guidance's mode per command (nmpc / plan / shifted / safe; "" unknown)
    plan_in_force: np.ndarray | None = None  # (K,) 1/0: the tick's solve used the path plan, -1 unknown
    parameter_sets: np.ndarray | None = None  # (K,) number of the in-flight parameter set in force, -1 unknown
    guidance_node: str | None = None  # the guidance node's name from its diagnostics (None: not recorded)
    parameter_events: list = field(default_factory=list)  # ParameterEventMsg in receive order
    attitude_rad: np.ndarray | None = None  # (K,) the attitude reference theta_ref of each command (NaN: none)
    adjusted: np.ndarray | None = None  # (K,) bool: a good solve flown with another u0 (command_adjusted)
    # the terrain estimator's inputs (a run with estimator.enabled): every /tfnmpc/range reading in receive order,
    # every state (stamps, [p_x, h, V_T, gamma]) and, per tick, the newest reading stamp it had fused (range_stamp_ns
    # of the guidance diagnostic; NO_STAMP when unknown)
    ranges: list = field(default_factory=list)
    state_stamps_ns: np.ndarray | None = None
    states: np.ndarray | None = None
    range_stamps_ns: np.ndarray | None = None
    # (K, 4) the state each tick solved from, where the guidance flew on map-frame odometry (node.state_input =
    # map: its diagnostics carry cross_track_m): the recorded odometry projected onto the path in force, as the
    # node projects it (it may differ from the sim's path-frame state, x, in the last bits); None: x itself
    solved_x: np.ndarray | None = None
    warnings: list = field(default_factory=list)

    @property
    def terrain(self) -> TerrainModelMsg:
        """The last terrain model of the bag."""
        return self.terrain_models[-1]

    @property
    def success(self) -> np.ndarray:
        return np.array([recorded_solved(s) for s in self.status], dtype=bool)

    @property
    def p_x(self) -> np.ndarray:
        return self.x[:, 0]

    def flown(self) -> "RunData":
        """The run as the core closed loop counts it: up to the tick at which the sim finished (its
        final diagnostic), else up to the first tick state with p_x >= L.

        The guidance may still answer the sim's last state; such commands were never applied and
        are not steps. That state becomes the final state.
        """
        if self.end_stamp_ns is not None:
            past = np.flatnonzero(self.stamps_ns >= self.end_stamp_ns - 1000)
        else:
            L = np.array([self.terrain_models[i].length_m for i in self.model_index])
            past = np.flatnonzero(self.x[:, 0] >= L)
        if past.size == 0 or past[0] >= len(self.u):
            return self
        e = int(past[0])
        cut = {name: getattr(self, name)[:e] for name in
               ("stamps_ns", "command_log_ns", "u", "thrust", "solve_time_s", "iterations", "status")}
        for name in ("solve_counts", "floor_slack_m", "modes", "parameter_sets", "plan_in_force", "adjusted",
                     "range_stamps_ns", "solved_x"):
            cut[name] = None if getattr(self, name) is None else getattr(self, name)[:e]
        return dataclasses.replace(self, x=self.x[: e + 1], t_s=self.t_s[: e + 1],
                                   model_index=self.model_index[: e + 1], has_final_state=True, **cut)


# --- reading ----------------------------------------------------------------------------------
def _bag_files(bag_path: Path) -> list[Path]:
    if bag_path.is_dir():
        files = sorted(bag_path.glob("*.mcap"))
        if not files:
            raise BagError(f"{bag_path}: directory holds no .mcap file")
        return files
    if not bag_path.exists():
        raise BagError(f"{bag_path}: no such bag file")
    return [bag_path]


def _check_mcap(path: Path) -> None:
    try:
        with open(path, "rb") as fh:
            magic = fh.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise BagError(f"{path}: cannot read bag: {exc.strerror}") from None
    if magic != MCAP_MAGIC:
        raise BagError(f"{path}: not an MCAP bag (bad magic bytes); only MCAP storage is supported")


def read_messages(bag_path, topics) -> dict[str, list]:
    """{topic: [(log_time_ns, message object)]} for `topics`, in receive order.

    Types are checked against the topic contract; objects are rclpy messages.
    """
    from rclpy.serialization import deserialize_message

    from .reader import read_bag
    from .recorder import import_message_type

    bag_path = Path(bag_path)
    out: dict[str, list] = {t: [] for t in topics}
    classes: dict[str, type] = {}
    for file in _bag_files(bag_path):
        _check_mcap(file)
        try:
            for m in read_bag(file, topics=topics):
                expected = EXPECTED_TYPES.get(m.topic)
                if expected and m.msg_type != expected:
                    raise BagError(f"{file}: topic {m.topic} has type {m.msg_type or '(no schema)'}, "
                                   f"expected {expected}")
                cls = classes.get(m.msg_type)
                if cls is None:
                    cls = classes[m.msg_type] = import_message_type(m.msg_type)
                out[m.topic].append((m.log_time_ns, deserialize_message(m.data, cls)))
        except BagError:
            raise
        except Exception as exc:  # corrupt records beyond what the tolerant reader skips
            raise BagError(f"{file}: cannot read bag: {type(exc).__name__}: {exc}") from None
    for msgs in out.values():
        msgs.sort(key=lambda item: item[0])  # several files of one directory bag
    return out


def _require(bag_path, messages: dict, topic: str, what: str) -> list:
    if not messages.get(topic):
        raise BagError(f"{bag_path}: bag has no {what} (topic {topic})")
    return messages[topic]


def decode_terrain_models(bag_path, msgs: list) -> list[TerrainModelMsg]:
    from ..nodes import convert as cv

    models = []
    for log_ns, msg in msgs:
        try:
            L, h_c, c = cv.decode_terrain_model(msg)
            floor = cv.decode_terrain_floor(msg)
            dem = cv.decode_terrain_dem_profile(msg)
            leg = cv.decode_terrain_leg(msg)
        except ValueError as exc:
            warnings.warn(f"{bag_path}: skipping invalid {cv.TERRAIN_MODEL_TOPIC} message: {exc}",
                          BagWarning, stacklevel=3)
            continue
        c.setflags(write=False)
        models.append(TerrainModelMsg(int(log_ns), L, h_c, c, floor, dem, leg))
    if not models:
        raise BagError(f"{bag_path}: bag has no valid terrain model (topic {cv.TERRAIN_MODEL_TOPIC})")
    return models


def decode_parameter_events(msgs: list) -> list[ParameterEventMsg]:
    """The changed parameters of each /parameter_events message (declarations and deletions left out)."""
    from rclpy.parameter import parameter_value_to_python

    from ..nodes import convert as cv

    events = []
    for log_ns, msg in msgs:
        changed = {p.name: parameter_value_to_python(p.value) for p in msg.changed_parameters}
        if changed:
            events.append(ParameterEventMsg(int(log_ns), cv.time_to_ns(msg.stamp), msg.node, changed))
    return events


def models_in_force(models: list[TerrainModelMsg], log_times_ns) -> np.ndarray:
    """Index of the last model received at or before each time (the first model before any)."""
    received = np.array([m.log_time_ns for m in models], dtype=np.int64)
    idx = np.searchsorted(received, np.asarray(log_times_ns, dtype=np.int64), side="right") - 1
    return np.maximum(idx, 0)


def _estimator_inputs(messages, states: dict, fused: list, cv) -> dict:
    """RunData's terrain-estimator fields: the readings, every state by stamp, the newest reading fused per tick."""
    stamps = sorted(states)
    return {"ranges": [cv.range_to_reading(m) for _l, m in messages[cv.RANGE_TOPIC]
                       if m.header.frame_id in cv.RANGE_FRAMES],
            "state_stamps_ns": np.array(stamps, dtype=np.int64),
            "states": np.array([states[k] for k in stamps]).reshape(-1, 4),
            "range_stamps_ns": np.array(fused, dtype=np.int64)}


def _map_solved_states(messages, c, models, model_index, cv) -> np.ndarray | None:
    """RunData.solved_x: each map-input tick's recorded map odometry (same stamp) projected onto the path of
    the model in force; None when no tick solved from map odometry or the odometry was not recorded."""
    odometry = messages.get(cv.MAP_ODOMETRY_TOPIC) or []
    if not any(c.map_input) or not odometry:
        return None
    measured = {}
    for _log_ns, msg in odometry:
        r, v, stamp = cv.odometry_to_map_state(msg)
        measured[stamp] = (r, v)  # the newest of a stamp, as the node keeps it
    out = np.array(c.xs, dtype=float).reshape(-1, 4)
    for k, (stamp, on_map) in enumerate(zip(c.stamps, c.map_input)):
        leg = models[model_index[k]].leg
        if on_map and leg is not None and stamp in measured:
            out[k] = leg.project(*measured[stamp]).x
    return out


def load_run(bag_path) -> RunData:
    """Decode a bag into RunData (see the module doc). Raises BagError."""
    from ..nodes import convert as cv

    bag_path = Path(bag_path)
    topics = [cv.STATE_TOPIC, cv.COMMAND_TOPIC, cv.THRUST_TOPIC, cv.ATTITUDE_REFERENCE_TOPIC,
              cv.TERRAIN_MODEL_TOPIC, cv.REFERENCE_PATH_TOPIC, cv.DIAGNOSTICS_TOPIC, cv.PARAMETER_EVENTS_TOPIC,
              cv.RANGE_TOPIC, cv.MAP_ODOMETRY_TOPIC]
    messages = read_messages(bag_path, topics)
    state_msgs = _require(bag_path, messages, cv.STATE_TOPIC, "vehicle states")
    command_msgs = _require(bag_path, messages, cv.COMMAND_TOPIC, "guidance commands")
    _require(bag_path, messages, cv.TERRAIN_MODEL_TOPIC, "terrain model")
    models = decode_terrain_models(bag_path, messages[cv.TERRAIN_MODEL_TOPIC])
    notes: list[str] = []

    # The guidance keeps the newest state; for a repeated stamp the last one received wins.
    states: dict[int, np.ndarray] = {}
    for _log_ns, msg in state_msgs:
        x, stamp = cv.odometry_to_state(msg)
        states[stamp] = x

    thrusts, diags, (reached_end, end_stamp, guidance_node, survey_legs), lacking = per_stamp(messages, cv)
    c = pair_commands(command_msgs, states, thrusts, diags, cv)
    stamps, missing = c.stamps, c.missing
    if not stamps:
        raise BagError(f"{bag_path}: none of the {len(command_msgs)} commands ({cv.COMMAND_TOPIC}) has its "
                       f"state ({cv.STATE_TOPIC}, same stamp) in the bag")
    if missing:
        notes.append(f"{missing} of {len(command_msgs)} commands have no recorded state with their stamp "
                     "and are left out")
    if lacking:  # a writer that lost a key (or a bag of another version): say so, never a silent column
        notes.append("guidance diagnostics lack key(s) " + ", ".join(f"{k} ({n} ticks)" for k, n in lacking.items())
                     + ": those columns are unknown (NaN / -1 / '') there")

    stamps_a = np.array(stamps, dtype=np.int64)
    logs_a = np.array(c.logs, dtype=np.int64)
    model_index = models_in_force(models, logs_a)
    xs, stamps_x, model_index, has_final = with_final_state(states, stamps_a, c.xs, model_index, cv)

    reference = None
    if messages[cv.REFERENCE_PATH_TOPIC]:
        points = cv.path_to_points(messages[cv.REFERENCE_PATH_TOPIC][-1][1])
        reference = points[:, [0, 2]]
    run = RunData(path=bag_path, stamps_ns=stamps_a, command_log_ns=logs_a, x=np.array(xs).reshape(-1, 4),
                  t_s=(stamps_x - stamps_a[0]) * 1e-9, u=np.array(c.us).reshape(-1, 2),
                  thrust=np.array(c.ths).reshape(-1, 2), solve_time_s=np.array(c.times, dtype=float),
                  iterations=np.array(c.iters, dtype=int), status=c.stats, terrain_models=models,
                  model_index=model_index, reference_path=reference, reached_end=reached_end, end_stamp_ns=end_stamp,
                  has_final_state=has_final, commands_without_state=missing, num_states=len(state_msgs),
                  solve_counts=np.array(c.counts, dtype=int), floor_slack_m=np.array(c.slacks, dtype=float),
                  warnings=notes, survey_legs=max(survey_legs, 0), modes=c.modes,
                  parameter_sets=np.array(c.sets, dtype=int), guidance_node=guidance_node,
                  plan_in_force=np.array(c.planned, dtype=int), attitude_rad=np.array(c.attitudes, dtype=float),
                  adjusted=np.array(c.adjusted, dtype=bool), **_estimator_inputs(messages, states, c.fused, cv),
                  solved_x=_map_solved_states(messages, c, models, model_index, cv),
                  parameter_events=decode_parameter_events(messages[cv.PARAMETER_EVENTS_TOPIC]))
    for note in notes:
        warnings.warn(f"{bag_path}: {note}", BagWarning, stacklevel=2)
    return run


# --- metrics and figures ----------------------------------------------------------------------
def reference_along(run: RunData) -> np.ndarray:
    """h_r at every tick state, with the terrain model in force at that tick."""
    from ..core.guidance.transcription import reference_altitude

    h_r = np.empty(len(run.x))
    for i, model in enumerate(run.terrain_models):
        sel = run.model_index == i
        if np.any(sel):
            h_r[sel] = reference_altitude(run.x[sel, 0], model.length_m, model.clearance_m,
                                          model.coefficients)
    return h_r


def check_terrain(run: RunData, fit, config) -> list[str]:
    """Differences between the rebuilt fit and the bag's last terrain model (empty if they agree)."""
    model = run.terrain
    problems = []
    if abs(fit.model.length_m - model.length_m) > TERRAIN_MATCH_TOL:
        problems.append(f"path length L: rebuilt {fit.model.length_m!r} m, bag {model.length_m!r} m")
    c_fit = np.asarray(fit.model.coefficients, dtype=float)
    if c_fit.shape != model.coefficients.shape:
        problems.append(f"number of coefficients: rebuilt {c_fit.size}, bag {model.coefficients.size}")
    else:
        diff = float(np.max(np.abs(c_fit - model.coefficients)))
        if not diff <= TERRAIN_MATCH_TOL:
            problems.append(f"coefficients differ by up to {diff:.3g} m")
    if abs(config.guidance.clearance_m - model.clearance_m) > TERRAIN_MATCH_TOL:
        problems.append(f"clearance h_c: params {config.guidance.clearance_m} m, bag {model.clearance_m} m")
    return problems


def run_metrics(run: RunData, config, h_dem, h_ground=None) -> dict:
    """compute_metrics of a RunData, plus solver_failures, reached_end, flight_time_s (as metrics_for_run);
    with `h_ground` (the true ground of truth.ground_* under each tick) clearance and sensor height are measured
    against it and, as *_dem keys, against the DEM."""
    from ..core.guidance.model import has_pitch_input
    from ..core.mission.metrics import (
        GROUND_KEYS,
        compute_metrics,
        constrained_inputs,
        dem_key,
        held_pitch,
        soft_speed_max,
        status_counts,
    )

    pitch = None  # the pitch offsets flown, when the guidance had them and the bag has its references
    if has_pitch_input(config.guidance) and run.attitude_rad is not None and np.isfinite(run.attitude_rad).all():
        pitch = run.attitude_rad - held_pitch(config)
    # the bound metrics on what the guidance commanded: u, or the thrusts it published (/tfnmpc/thrust)
    b = constrained_inputs(config, run.x, run.u, pitch, run.thrust)

    def measured(ground):
        return compute_metrics(run.x[:, 0], run.x[:, 1], run.x[:, 2], b.values, reference_along(run), ground,
                               run.solve_time_s, b.lo, b.hi, config.vehicle.min_speed_mps,
                               clearance_m=run.terrain.clearance_m, min_clearance_m=config.guidance.min_clearance_m,
                               floor_slack_m=None if run.floor_slack_m is None or np.all(np.isnan(run.floor_slack_m))
                               else np.nan_to_num(run.floor_slack_m), modes=run.modes, adjusted=run.adjusted,
                               pitch_offset_rad=pitch, pitch_band_rad=config.guidance.pitch_band_rad,
                               input_names=b.names, V_max=soft_speed_max(config))

    m = measured(h_dem if h_ground is None else h_ground)
    if h_ground is not None:
        on_dem = measured(h_dem)
        m.update({dem_key(k): on_dem[k] for k in GROUND_KEYS if k in on_dem})
    m.update(status_counts(run.success, run.status))
    m["reached_end"] = bool(run.reached_end) if run.reached_end is not None else \
        bool(run.x[-1, 0] >= run.terrain_models[run.model_index[-1]].length_m)
    m["flight_time_s"] = float(run.t_s[-1])
    return m


def report(bag_path, out_dir, params_files=(), *, figures: bool = True, quiet: bool = False) -> dict:
    """Figures (fig2/3/4 PNG), metrics.json and the printed metrics table of a bag; returns the metrics."""
    from ..core.mission.metrics import format_metrics
    from ..core.params import load_config
    from ..core.terrain.dem import DemError
    from ..core.terrain.profile import TerrainError, dem_elevation_along, fit_from_params

    config = load_config(list(params_files))
    run = load_run(bag_path)
    if run.survey_legs:
        raise BagError(f"{bag_path}: the bag holds a survey of {run.survey_legs} legs; `tfnmpc report` measures "
                       "one path (the survey's per-leg report is the one `tfnmpc survey` writes; "
                       "`tfnmpc replay-check` works on survey bags)")
    run = run.flown()
    out_dir = Path(out_dir)
    try:
        fit = fit_from_params(config.terrain, config.base_dir)
    except (TerrainError, DemError, OSError) as exc:
        fit = None
        warnings.warn(f"{bag_path}: cannot rebuild the terrain fit from the params ({exc}); no fig 2 and "
                      "no clearance above the DEM", BagWarning, stacklevel=2)
    if fit is not None:
        problems = check_terrain(run, fit, config)
        if problems:
            warnings.warn(f"{bag_path}: the terrain fit rebuilt from the params "
                          f"({', '.join(map(str, params_files)) or 'defaults'}) differs from the bag's "
                          f"terrain model: {'; '.join(problems)}. Fig 2 and the DEM clearance refer to the "
                          "rebuilt path; pass the params files of the run (--params)", BagWarning, stacklevel=2)
        h_dem = dem_elevation_along(fit, run.x[:, 0])
    else:
        h_dem = np.full(len(run.x), np.nan)
    h_ground = None
    if fit is not None and config.truth.ground_model:  # the true ground the sim flew over (truth.ground_*)
        from ..core.terrain.ground import ground_for_fit

        h_ground = ground_for_fit(fit, config).at(run.x[:, 0])
    metrics = run_metrics(run, config, h_dem, h_ground)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    written = []
    if figures:
        written = _figures(out_dir, run, fit, config, h_dem)
    gis = flight_files(out_dir, run, fit, h_dem) if fit is not None else []
    if not quiet:
        model = run.terrain
        print(f"bag {run.path}: {len(run.u)} guidance ticks, {run.num_states} states, "
              f"{len(run.terrain_models)} terrain model message(s); L = {model.length_m:.1f} m, "
              f"n = {model.coefficients.size - 1}, h_c = {model.clearance_m} m")
        print("metrics:")
        print(format_metrics(metrics))
        for p in written:
            print(f"figure: {p}")
        for p in gis:
            print(f"map file: {p}")
        print(f"wrote {out_dir / 'metrics.json'}")
    return metrics


def flight_files(out_dir: Path, run: RunData, fit, h_dem) -> list[Path]:
    """flight.{geojson,kml,gpx}: the path as the planned leg and the flown track with its clearance error
    (core/mission/gis_export.py); none when the DEM has no CRS to give lon/lat in (a warning)."""
    from ..core.mission.area_file import GisError
    from ..core.mission.gis_export import FlightGeometry, TrackPiece, write_flight_files

    pts = fit.path.point_at(np.clip(run.x[:, 0], 0.0, fit.model.length_m))
    err = run.x[:, 1] - h_dem - run.terrain.clearance_m
    # GPX times: sim time from the first command's wall-clock (bag log) time, as a survey's (in
    # accelerated mode the times are simulated, on the wall clock's date)
    start = float(run.command_log_ns[0]) * 1e-9 if len(run.command_log_ns) else None
    utc = None if start is None else start + run.t_s
    geom = FlightGeometry(legs=[fit.path.waypoints], surveyed_from_m=[0.0],
                          track=[TrackPiece(leg=0, points=pts, clearance_error_m=err, altitude_m=run.x[:, 1],
                                            time_utc_s=utc)],
                          vertical_datum=fit.dem.vertical_datum, name=str(run.path.name))
    try:
        return write_flight_files(out_dir, "flight", geom, fit.dem)
    except GisError as exc:
        warnings.warn(f"{run.path}: no GeoJSON/KML/GPX: {exc}", BagWarning, stacklevel=2)
        return []


def _figures(out_dir: Path, run: RunData, fit, config, h_dem) -> list[Path]:
    from ..core.vehicle.point_mass import input_bounds
    from ..plots.figures import fig_inputs, fig_tracking, run_figures

    h_r = reference_along(run)
    p_x, h, V_T = run.x[:, 0], run.x[:, 1], run.x[:, 2]
    if fit is not None:
        return run_figures(out_dir, fit, p_x, h, V_T, run.u, h_r, h_dem, config)
    u_lo, u_hi = input_bounds(config.vehicle)
    return [fig_tracking(out_dir / "fig3_tracking.png", p_x, h, h_r, h_dem, V_T,
                         config.vehicle.min_speed_mps, config.vehicle.nominal_speed_mps),
            fig_inputs(out_dir / "fig4_inputs.png", p_x, run.u, u_lo, u_hi)]


# --- command line -----------------------------------------------------------------------------
def build_parser(prog: str = "tfnmpc report") -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description="Figures (paper Fig 2-4) and metrics of a recorded run.")
    ap.add_argument("bag", help="bag: .mcap file or rosbag2 directory")
    ap.add_argument("--out", default=None, help="output folder (default: <bag name>_report next to the bag)")
    ap.add_argument("--params", action="append", default=[], metavar="FILE",
                    help="params files of the run (repeatable): rebuild the terrain fit, vehicle bounds")
    ap.add_argument("--no-figures", action="store_true", help="metrics only")
    return ap


def main(argv=None) -> int:
    """0 for a run that passed, 1 for one that failed (core/mission/outcome.py), 2 on bad input."""
    from ..core.mission.outcome import print_verdict
    from ..core.params import ConfigError, load_config
    from ..core.terrain.dem import DemError
    from ..core.terrain.profile import TerrainError

    args = build_parser().parse_args(argv)
    bag = Path(args.bag)
    out = Path(args.out) if args.out else bag.parent / f"{bag.stem if bag.is_file() else bag.name}_report"
    with warnings.catch_warnings():
        warnings.simplefilter("always", BagWarning)
        warnings.showwarning = _show_warning
        try:
            metrics = report(bag, out, args.params, figures=not args.no_figures)
        except (BagError, ConfigError, TerrainError, DemError) as exc:
            print(f"tfnmpc report: error: {exc}", file=sys.stderr)
            return 2
    return print_verdict(metrics, load_config(args.params))


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"tfnmpc report: warning: {message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
