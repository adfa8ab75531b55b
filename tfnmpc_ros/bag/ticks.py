"""The recorded messages of a bag paired at the guidance ticks (bag/report.py `load_run`): the thrusts, the
attitude reference and the guidance's diagnostic of each command by its stamp (in order: stale solves
repeat a stamp), the state of the same stamp, and the final state one interval after the last command.
The diagnostic keys are nodes/diag_keys.py's; a tick status that lacks one is counted, never a silent
column."""

from __future__ import annotations

import math
from collections import defaultdict, deque
from dataclasses import dataclass, field

import numpy as np

from ..core.terrain.estimator import NO_STAMP
from ..nodes import diag_keys as dk


def diag_float(values: dict, key: str) -> float:
    text = values.get(key, "")
    if text.startswith("np.float64(") and text.endswith(")"):  # repr of a numpy scalar
        text = text[len("np.float64("):-1]
    try:
        return float(text)
    except (KeyError, ValueError):
        return math.nan


def diag_int(values: dict, key: str) -> int:
    try:
        return int(values[key])
    except (KeyError, ValueError):
        return -1


def diag_stamp(values: dict, key: str) -> int:
    """An ns stamp of a diagnostic (NO_STAMP when absent)."""
    try:
        return int(values[key])
    except (KeyError, ValueError):
        return NO_STAMP


def per_stamp(messages, cv):
    """Per-stamp queues of thrusts and guidance diagnostics (they pair with the commands in order: stale
    solves repeat a stamp), what the sim and guidance statuses say of the run, and {key: ticks} of the
    diagnostic keys (nodes/diag_keys.py) the guidance's tick statuses lack."""
    G, S = dk.Guidance, dk.Sim
    thrusts: dict[int, deque] = defaultdict(deque)
    for _log_ns, msg in messages[cv.THRUST_TOPIC]:
        v, stamp = cv.wrench_to_vector(msg)
        thrusts[stamp].append(v)
    for _log_ns, msg in messages.get(cv.ATTITUDE_REFERENCE_TOPIC, ()):  # (T_R, T_F) queues gain theta_ref
        theta, stamp = cv.quaternion_to_pitch(msg)
        thrusts[("attitude", stamp)].append(theta)
    diags: dict[int, deque] = defaultdict(deque)
    lacking: dict[str, int] = defaultdict(int)
    reached_end = end_stamp = guidance_node = None
    survey_legs = 0
    for _log_ns, arr in messages[cv.DIAGNOSTICS_TOPIC]:
        for status in arr.status:
            values = cv.diagnostic_values(status)
            if status.name == dk.GUIDANCE and G.STAMP_NS in values:
                diags[diag_int(values, G.STAMP_NS)].append(values)
                guidance_node = values.get(G.NODE, guidance_node)
                solved_keys = G.SOLVE if any(k in values for k in G.SOLVE) else ()
                for key in dk.missing(values, G.TICK + solved_keys):
                    lacking[key] += 1
            elif status.name == dk.SIM and values.get(S.FINISHED) == dk.TRUE:
                reached_end = values.get(S.REACHED_END) == dk.TRUE
                end_stamp = cv.time_to_ns(arr.header.stamp)
            if status.name == dk.SIM and S.LEGS in values:
                survey_legs = diag_int(values, S.LEGS)

    return thrusts, diags, (reached_end, end_stamp, guidance_node, survey_legs), dict(lacking)


def with_final_state(states, stamps_a, xs, model_index, cv):
    """The tick states plus the final state one guidance interval (as seen in the bag) after the last
    command, when the bag has it: (xs, their stamps, model index per state, whether it was found)."""
    dt_ns = int(np.median(np.diff(stamps_a))) if len(stamps_a) > 1 else None
    has_final = False
    if dt_ns and dt_ns > 0:
        final_stamp = min((s for s in states if abs(s - (stamps_a[-1] + dt_ns)) <= cv.STAMP_TOL_NS),
                          default=None, key=lambda s: abs(s - (stamps_a[-1] + dt_ns)))
        if final_stamp is not None:
            xs.append(states[final_stamp])
            stamps_x = np.append(stamps_a, final_stamp)
            model_index = np.append(model_index, model_index[-1])
            has_final = True
    if not has_final:
        stamps_x = stamps_a
    return xs, stamps_x, model_index, has_final


@dataclass
class Paired:
    """Per-command columns of the commands whose state was recorded (K of them), and how many were not."""

    stamps: list = field(default_factory=list)
    logs: list = field(default_factory=list)
    xs: list = field(default_factory=list)
    us: list = field(default_factory=list)
    ths: list = field(default_factory=list)
    attitudes: list = field(default_factory=list)
    times: list = field(default_factory=list)
    iters: list = field(default_factory=list)
    stats: list = field(default_factory=list)
    counts: list = field(default_factory=list)
    slacks: list = field(default_factory=list)
    modes: list = field(default_factory=list)
    sets: list = field(default_factory=list)
    planned: list = field(default_factory=list)
    adjusted: list = field(default_factory=list)
    fused: list = field(default_factory=list)  # the newest range reading each tick had fused (NO_STAMP: none)
    map_input: list = field(default_factory=list)  # the tick solved from map-frame odometry (cross_track_m written)
    missing: int = 0


def pair_commands(command_msgs, states: dict, thrusts: dict, diags: dict, cv) -> Paired:
    """The columns of each command (in receive order) that has its state (same stamp) in the bag."""
    G = dk.Guidance
    c = Paired()
    for log_ns, msg in command_msgs:
        u, stamp = cv.wrench_to_vector(msg)
        th = thrusts[stamp].popleft() if thrusts.get(stamp) else np.full(2, np.nan)
        att = thrusts[("attitude", stamp)].popleft() if thrusts.get(("attitude", stamp)) else math.nan
        dv = diags[stamp].popleft() if diags.get(stamp) else {}
        x = states.get(stamp)
        if x is None:
            c.missing += 1
            continue
        c.stamps.append(stamp)
        c.logs.append(int(log_ns))
        c.xs.append(x)
        c.us.append(u)
        c.ths.append(th)
        c.attitudes.append(att)
        c.times.append(diag_float(dv, G.SOLVE_TIME_MS) * 1e-3)
        c.iters.append(diag_int(dv, G.ITERATIONS))
        c.stats.append(dv.get(G.STATUS, ""))
        c.counts.append(diag_int(dv, G.SOLVES))
        c.slacks.append(diag_float(dv, G.FLOOR_SLACK_MAX_M))
        c.modes.append(dv.get(G.MODE, ""))
        c.sets.append(diag_int(dv, G.PARAMETER_SET))
        c.planned.append(diag_int(dv, G.PLAN_IN_FORCE))
        c.adjusted.append(dv.get(G.COMMAND_ADJUSTED) == dk.TRUE)  # written on solved ticks; absent: not adjusted
        c.fused.append(diag_stamp(dv, G.RANGE_STAMP_NS))
        c.map_input.append(G.CROSS_TRACK_M in dv)
    return c
