"""The names and keys of the /diagnostics statuses the tfnmpc nodes publish, defined once: the writers
(nodes/guidance.py, nodes/sim.py, nodes/terrain_server.py) and every reader (bag/report.py,
nodes/monitor.py, app/survey_driver.py, the tests) import them, so a renamed key renames both ends.

On the wire every value is a string (convert.diagnostic_status). `missing(values, keys)` names the keys a
status lacks: a reader reports those (a warning, never a silent NaN or -1 column), and the writers' tests
check that every status carries its group (Guidance.TICK on every tick, Guidance.SOLVE on a tick that
solved, Sim.SURVEY on a survey's sim status).
"""

from __future__ import annotations

from ..core.terrain.estimator import ESTIMATE_KEYS, RANGE_STAMP_KEY

GUIDANCE = "tfnmpc/guidance"
SIM = "tfnmpc/sim"
TERRAIN_SERVER = "tfnmpc/terrain_server"
FLYABILITY = "tfnmpc/flyability"


class Guidance:
    """Keys of the guidance's status, one per tick (a command), and of its waiting / reset statuses."""

    STAMP_NS = "stamp_ns"              # the stamp of the state solved from = the command's stamp
    MODE = "mode"                      # fallback mode flown: nmpc / escape / plan / shifted / track / safe
    STATUS = "status"                  # solver status, or solver_raised / safe_command / cold_start_* / no_time
    SOLVES = "solves"
    PARAMETER_SET = "parameter_set"    # the in-flight parameter set in force (0: start-up)
    NODE = "node"                      # the node's fully qualified name
    PLAN_IN_FORCE = "plan_in_force"    # 1/0: this tick's solve used the path plan
    STATE_AGE_S = "state_age_s"
    START = "start"                    # warm / cold
    SOLVE_TIME_MS = "solve_time_ms"
    ITERATIONS = "iterations"
    COST = "cost"
    FLOOR_SLACK_MAX_M = "floor_slack_max_m"
    SPEED_SLACK_MAX_MPS = "speed_slack_max_mps"
    TICK_BUDGET_MS = "tick_budget_ms"
    COMMAND_ADJUSTED = "command_adjusted"  # True: a good solve's u0 was moved onto the input set
    ADJUSTED_N = "adjusted_n"
    PITCH_OFFSET_RAD = "pitch_offset_rad"
    PITCH_BAND_RAD = "pitch_band_rad"
    GAMMA_TARGET_RAD = "gamma_target_rad"  # the safe command's target climb
    CROSS_TRACK_M = "cross_track_m"        # map input: the state's distance across the path
    CROSS_SPEED_MPS = "cross_speed_mps"
    P_X_M = "p_x_m"                        # the state solved from against the profile
    H_M = "h_m"
    V_T_MPS = "V_T_mps"
    H_R_M = "h_r_m"
    CLEARANCE_M = "clearance_m"            # h - h_t(p_x), above the terrain model
    FLOOR_CLEARANCE_M = "floor_clearance_m"  # h - h_floor(p_x), above the clearance floor
    CLOCK_RESETS = "clock_resets"
    # with estimator.enabled (the terrain estimator's own keys, core/terrain/estimator.py)
    RANGE_STAMP_NS = RANGE_STAMP_KEY       # the newest range reading the tick had fused
    ESTIMATE = ESTIMATE_KEYS               # ground_m, ground_offset_m, ground_sigma_m, range_main_m, range_forward_m

    TICK = (STAMP_NS, MODE, STATUS, SOLVES, PARAMETER_SET, NODE, PLAN_IN_FORCE)
    SOLVE = (SOLVE_TIME_MS, ITERATIONS, COST, FLOOR_SLACK_MAX_M, SPEED_SLACK_MAX_MPS)


class Sim:
    """Keys of the sim's status (every node.diagnostics_period_s, at each leg's end and at the end)."""

    FINISHED = "finished"
    REACHED_END = "reached_end"
    LEG = "leg"                        # a survey (node.legs >= 1): the leg flown (0-based)
    LEGS = "legs"
    LEGS_COMPLETED = "legs_completed"
    BETWEEN_LEGS = "between_legs"      # True at the end of a leg, until the next path's model is in
    LEG_START_NS = "leg_start_ns"      # the stamp of the current leg's first state
    P_X_M = "p_x_m"
    H_M = "h_m"

    SURVEY = (LEG, LEGS, LEGS_COMPLETED, BETWEEN_LEGS, LEG_START_NS)


class TerrainServer:
    """Keys of the terrain_server's status and of its /tfnmpc/flyability status."""

    FITS = "fits"
    REJECTED_PATHS = "rejected_paths"
    VERDICT = "verdict"                # pending / flyable / marginal / escape / unflyable / failed / off
    LENGTH_M = "length_m"


TRUE = "True"  # a bool on the wire (convert.diagnostic_status writes str(value))


def missing(values: dict, keys) -> list[str]:
    """The keys of `keys` the status values `values` lack."""
    return [k for k in keys if k not in values]
