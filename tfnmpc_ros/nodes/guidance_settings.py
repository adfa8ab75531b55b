"""The guidance node's own settings (`node.*` parameters, nodes/guidance.py), one definition each."""

from __future__ import annotations

from dataclasses import dataclass

from ..core.params import ConfigError, check_declared, param

RELIABILITIES = ("best_effort", "reliable")
BUDGET_MODES = ("auto", "always", "never")
STATE_INPUTS = ("path", "map")


@dataclass(frozen=True)
class GuidanceNodeSettings:
    SECTION = "node"
    max_state_age_s: float = param(
        0.3,
        'a state older than this (s of node clock) is not used; the safe command is flown',
        0.01, 60.0)
    max_future_s: float = param(
        0.2,
        'a state stamped more than this (s) ahead of the node clock is rejected',
        0.0, 60.0)
    state_reliability: str = param(
        'best_effort',
        'QoS reliability of the /tfnmpc/state subscription: best_effort (matches every publisher) or '
        'reliable')
    state_input: str = param(
        'path',
        'path: the state along the path on /tfnmpc/state (tfnmpc_path frame); map: nav_msgs/Odometry in the '
        'map frame (REP 105) on /tfnmpc/odometry, projected onto the terrain model\'s path (core/mission/leg.py)')
    max_cross_track_m: float = param(
        50.0,
        'map input: a state farther than this (m) across the path is rejected (not on this path, e.g. '
        'turning to the next leg)', 0.0, 100000.0, lo_open=True)
    reset_on_new_terrain: bool = param(True, "cold start the solver after a different terrain model")
    enforce_budget: str = param(
        'auto',
        'bounded ticks: each solve stops at guidance.tick_budget_s (wall time) and a new path plan is solved '
        'in the background: auto = on the wall clock only (on sim time the lockstep sim waits for each '
        'command, so a run stays reproducible), always, never')
    diagnostics_period_s: float = param(1.0, "period of the waiting diagnostic (wall s)", 0.01, 3600.0)
    wait_warn_after_s: float = param(
        10.0, 'a wait for a state or terrain model shorter than this (wall s) is the expected one (start-up, a '
        "survey's next leg): logged at debug, its diagnostic WARN; a longer one is a WARN in the log too",
        0.0, 3600.0)
    history_length: int = param(
        6000,
        'commands kept in memory for in-process use (a ring buffer)',
        1, 10000000)

    def __post_init__(self) -> None:
        check_declared(self)
        if self.state_reliability not in RELIABILITIES:
            raise ConfigError(f"node.state_reliability must be one of {RELIABILITIES}, "
                              f"got {self.state_reliability!r}")
        if self.enforce_budget not in BUDGET_MODES:
            raise ConfigError(f"node.enforce_budget must be one of {BUDGET_MODES}, got {self.enforce_budget!r}")
        if self.state_input not in STATE_INPUTS:
            raise ConfigError(f"node.state_input must be one of {STATE_INPUTS}, got {self.state_input!r}")
