"""Guidance settings: the paper's Table 2, the terrain-safe extensions and the solver back-ends."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .base import ConfigError, check_declared, param


@dataclass(frozen=True)
class GuidanceParams:
    """Table 2 of the paper plus the terrain-safe extensions and solver settings.

    Time grid of the horizon: `fine_steps` intervals of `step_s` (the command period), then
    `horizon_steps - fine_steps` intervals of `coarse_step_s`. `fine_steps = horizon_steps` is the
    paper's uniform grid. The clearance floor (h >= h_floor + min_clearance_m on every predicted state)
    and the V_T >= V_min bound are soft: exact penalties on slack variables (transcription.py).
    """

    SECTION = "guidance"
    step_s: float = param(0.1, 'discretisation interval dt = command period (s), > 0', lo=0.0, hi=10.0, lo_open=True)
    horizon_steps: int = param(20, 'horizon length N (intervals)', lo=1, hi=1000)
    clearance_m: float = param(
        30.0,
        'clearance h_c above the terrain model (m), h_r = h_t + h_c, eq (32). One source: '
        "terrain_server's value, sent in /tfnmpc/terrain_model; settable in flight on terrain_server",
        lo=0.0, hi=10000.0, dynamic=True, lo_open=True)
    fine_steps: int = param(
        8,
        'horizon intervals of step_s before the coarse ones (fine_steps = horizon_steps: uniform grid)',
        lo=1, hi=1000)
    coarse_step_s: float = param(
        1.25,
        'length of the later horizon intervals (s), >= step_s',
        lo=0.0, hi=100.0, lo_open=True)
    floor_enabled: bool = param(
        True,
        'clearance floor h >= floor + min_clearance_m on the predicted states (soft)')
    min_clearance_m: float = param(
        10.0,
        'h_min: smallest allowed height above the true terrain floor (m); settable in flight',
        lo=0.0, hi=10000.0, dynamic=True)
    # Exact penalty on the floor slack s (m) and the speed slack v (m/s), per stage, scaled like the
    # stage cost by interval length / step_s: w_l1 * s + w_l2 * s^2.
    floor_weight_l1: float = param(
        1000.0,
        'exact-penalty weight on the floor slack (per m)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    floor_weight_l2: float = param(
        100.0,
        'quadratic penalty weight on the floor slack (per m^2)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    speed_weight_l1: float = param(
        10000.0,
        'exact-penalty weight on the V_min slack (per m/s)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    speed_weight_l2: float = param(
        100.0,
        'quadratic penalty weight on the V_min slack (per (m/s)^2)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    # Floor samples the solver sees: a window of this many terrain.floor_spacing_m samples that
    # starts just behind the vehicle (the last slot holds the maximum of the rest of the path).
    floor_window_points: int = param(
        128,
        'floor samples the solver sees (window along the path)',
        lo=2, hi=100000)
    # Path plan (core/guidance/plan.py): a coarse whole-path optimum flown once per path; its state at the end
    # of the preview is the target of a terminal cost (the cost-to-go the preview cannot see).
    plan_enabled: bool = param(
        True,
        'terminal cost towards a coarse whole-path plan of the path (core/guidance/plan.py)')
    plan_step_s: float = param(
        1.0,
        'interval of the whole-path plan (s)',
        lo=0.0, hi=100.0, lo_open=True)
    plan_max_iterations: int = param(
        1000,
        'iteration limit of the plan solve (IPOPT); a plan that does not converge is not used',
        lo=1, hi=100000)
    plan_margin_m: float = param(
        2.0,
        'the plan keeps this much above h_min, so tracking it never leans on the floor (m)',
        lo=0.0, hi=1000.0)
    plan_weight_downrange: float = param(
        100.0,
        'terminal weight on (p_x,N - p_x,plan)^2 (per m^2)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    plan_weight_altitude: float = param(
        1000.0,
        'terminal weight on (h_N - h_plan)^2 (per m^2)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    plan_weight_flight_path: float = param(
        100000.0,
        'terminal weight on (gamma_N - gamma_plan)^2 (per rad^2)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    plan_weight_speed: float = param(
        1.0,
        'terminal weight on (V_N - V_plan)^2 (per (m/s)^2)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    # Beyond these deviations each terminal term grows linearly (its pull is bounded by 2 W delta).
    plan_scale_downrange_m: float = param(
        10.0, 'deviation of p_x,N beyond which its terminal cost grows linearly (m)', lo=0.0, hi=1e6, dynamic=True,
        lo_open=True)
    plan_scale_altitude_m: float = param(
        5.0, 'deviation of h_N beyond which its terminal cost grows linearly (m)', lo=0.0, hi=1e6, dynamic=True,
        lo_open=True)
    plan_scale_speed_mps: float = param(
        2.0, 'deviation of V_N beyond which its terminal cost grows linearly (m/s)', lo=0.0, hi=1e6, dynamic=True,
        lo_open=True)
    plan_scale_flight_path_rad: float = param(
        0.05, 'deviation of gamma_N beyond which its terminal cost grows linearly (rad)', lo=0.0, hi=10.0,
        dynamic=True, lo_open=True)
    # Tube around the plan (transcription.py): the predicted altitudes stay within plan_tube_m of the plan's at
    # the same downrange, soft. Where the terrain turns harder than the preview can see, the plan knows
    # when to climb or push over; where h_r and the plan agree the tube is never active. Off (0) by
    # default: on the point mass it made the SQP fail on states far from the plan (ridge path);
    # config/envelope.yaml turns it on (docs/envelope.md).
    # Stage reference (transcription.py): where the plan's altitude H is more than plan_follow_from_m
    # from h_r, the plan knows h_r cannot be followed (a climb must start early, a valley is too narrow
    # to dive into): the stage cost tracks h_r + A (H - h_r), A rising from 0 to 1 at plan_follow_full_m.
    plan_follow_from_m: float = param(
        2.0, "stage reference: the plan's altitude is tracked where it is more than this from h_r (m); "
        "1e6: never", lo=0.0, hi=1e6)
    plan_follow_full_m: float = param(
        5.0, "stage reference: the plan's altitude alone is tracked where it is this far from h_r (m)",
        lo=0.0, hi=2e6)
    plan_tube_m: float = param(
        0.0, 'half-width of the soft tube around the path plan\'s altitude (m); 0 = no tube', lo=0.0, hi=1e6)
    plan_tube_weight_l1: float = param(
        100.0, 'exact-penalty weight on leaving the plan tube (per m)', lo=0.0, hi=1e9, dynamic=True)
    plan_tube_weight_l2: float = param(
        10.0, 'quadratic penalty weight on leaving the plan tube (per m^2)', lo=0.0, hi=1e9, dynamic=True)
    weight_speed: float = param(
        0.01,
        'cost weight w_VT on (V_T - V_bar)^2, eq (33), Table 2',
        lo=0.0, hi=1000000000.0, dynamic=True)
    weight_altitude: float = param(
        1.0,
        'cost weight w_h on (h - h_r)^2, eq (33), Table 2',
        lo=0.0, hi=1000000000.0, dynamic=True)
    weight_u1: float = param(
        0.0016,
        'cost weight w_u1 on u1^2, eq (33), Table 2',
        lo=0.0, hi=1000000000.0, dynamic=True)
    weight_u2: float = param(
        0.0016,
        'cost weight w_u2 on u2^2, eq (33), Table 2',
        lo=0.0, hi=1000000000.0, dynamic=True)
    # The OCP has this many + 1 cosine-coefficient parameter slots; smaller fits are zero-padded,
    # so a re-fit never rebuilds the solver.
    max_terrain_order: int = param(
        63,
        'cosine-coefficient slots of the NLP minus one (fits up to this order n)',
        lo=0, hi=1000)
    # core/guidance/solvers/. sqp's C code is compiled on first use and cached (docs/design-and-equations.md).
    solver: str = param("rti", 'NLP solver: rti (real-time iteration: a few SQP steps per tick at most, '
                        'bounded; converged safe start), sqp (converged SQP on compiled C code) or ipopt (the '
                        'reference)')
    tolerance: float = param(1e-10, 'IPOPT tolerance (tol), > 0', lo=0.0, hi=1.0, lo_open=True)
    max_iterations: int = param(200, 'iteration limit of IPOPT (max_iter) and of the SQP', lo=1, hi=100000)
    # Well under the 0.1 s command period: the rest of the period carries the message hops, the
    # executor's other callbacks and one QP solve past the deadline (solvers/ "Tick budget").
    tick_budget_s: float = param(
        0.06,
        'wall-time budget of one tick\'s solve (s), 0 < budget < step_s: a solve still running at the '
        'budget is cut off and the previous solution, shifted in time, is flown (mode shifted). Enforced by '
        'the guidance node on the wall clock (node.enforce_budget); offline runs are unbounded',
        lo=0.0, hi=10.0, lo_open=True)

    # Input constraints: "paper" = the box bounds on u of eq (26)-(27); "exact" = the rotor thrusts
    # T_R, T_F themselves within Table 1's limits through eq (14)-(15) at each predicted state, with
    # the attitude held and D, L from the aero model (core/vehicle/exact_limits.py; uses the aero.* section).
    input_constraints: str = param("paper", 'input constraints: paper (box on u, eq 26-27) or exact '
                                   '(T_R, T_F within limits through eq 14-15)')

    # Prediction model (core/guidance/model.py): "point_mass" = the paper's eq (29) with the box of eq
    # (26)-(27) or the exact rows above; "envelope" = the airframe's real envelope: the rotor thrusts
    # are the inputs (Table 1's limits as box bounds), L and D from the aero model at
    # alpha = theta_hold + dtheta - gamma, m g sin gamma kept, V_T within [V_min, V_max] (soft).
    model: str = param("point_mass", 'prediction model: point_mass (the paper, eq 29) or envelope (thrust '
                       'inputs within Table 1 limits, aero lift and drag, docs/envelope.md)')
    pitch_band_rad: float = param(
        0.0,
        'envelope model: largest pitch offset dtheta from the held attitude the guidance may command '
        '(rad); 0 = the attitude held (the mine-detection sensor faces the ground)',
        lo=0.0, hi=0.5)
    weight_pitch: float = param(
        1000.0,
        'envelope model: cost weight on dtheta^2 (per rad^2), stage cost, so the attitude leaves the '
        'hold only when the altitude error is worth it', lo=0.0, hi=1e9, dynamic=True)
    plan_pitch_excess_weight: float = param(
        1000.0,
        'escape plan (the path plan with the escape): exact-penalty weight on |dtheta| beyond the pitch '
        'band (per rad, per stage like the stage cost): the plan leaves the band only where the floor '
        'needs it', lo=0.0, hi=1e9)
    pitch_rate_radps: float = param(
        0.1,
        'envelope model: largest rate of the commanded pitch offset (rad/s), what the attitude hold '
        'follows without overshoot', lo=0.0, hi=10.0)

    # Escape (core/guidance/escape.py) and flyability before flight (core/mission/verdict.py).
    escape: bool = param(
        False,
        'envelope model: when no solution inside the pitch band keeps h_min, widen the band to '
        'guidance.escape_pitch_rad (ESCAPE, an ERROR on /diagnostics) until the preview is clear')
    escape_pitch_rad: float = param(
        math.radians(10.0),
        'pitch band (rad) of the escape, and the one the flyability verdict allows when the held attitude '
        'cannot keep h_min (the pitch free within the stall margin)', lo=0.0, hi=0.5)
    escape_slack_m: float = param(
        0.5,
        'escape: a solve in the band whose predicted floor slack exceeds this (m) starts the escape',
        lo=0.0, hi=1000.0)
    escape_plan: bool = param(
        True,
        'with the escape: where the plan with the attitude held cannot keep its floor, follow the escape plan '
        '(the path plan with the pitch free within escape_pitch_rad), whose pitch opens the band ahead '
        '(core/guidance/plan.py); off: the escape only reacts to a solve in the band that predicts floor slack')
    escape_plan_lead_m: float = param(
        50.0,
        'escape plan: a stage of the receding horizon may leave the pitch band as far as the plan does '
        'within this distance of its downrange (m), so the band opens before the plan needs it',
        lo=0.0, hi=10000.0)
    escape_plan_margin_rad: float = param(
        math.radians(1.0),
        'escape plan: where the plan leaves the pitch band, the receding horizon may pitch this much further '
        '(rad)', lo=0.0, hi=0.5)
    escape_dwell_s: float = param(
        2.0,
        'escape: the shortest time (s) in escape before the guidance comes back to the band', lo=0.0, hi=600.0)
    # The truth model's attitude and thrust lags add ~0.1 m/s to a plan that rides V_max (measured on
    # the reversed ridge with the escape: 30.12 m/s); planning under it keeps the flown V_T within V_max.
    max_speed_margin_mps: float = param(
        0.5,
        'envelope model: the guidance plans V_T <= vehicle.max_speed_mps - this (m/s, soft)',
        lo=0.0, hi=50.0)
    stall_margin_rad: float = param(
        math.radians(3.0),
        'envelope model with a pitch band: |alpha| stays this far below aero.stall_alpha_rad (rad)',
        lo=0.0, hi=0.5)
    escape_margin_m: float = param(
        0.0,
        'a path that needs the escape is accepted (verdict escape) when its pitch-free optimum keeps h_min plus '
        'this (m): what the closed loop with the escape loses against that optimum (measured on the steep-DEM '
        'campaigns); less is unflyable', lo=0.0, hi=1000.0)
    verdict_margin_m: float = param(
        2.0,
        'a path is flyable when its held-attitude optimum keeps h_min plus this (m): what the truth '
        'model and the receding horizon lose against the optimum', lo=0.0, hi=1000.0)

    SOLVERS = ("ipopt", "sqp", "rti")  # core/guidance/solvers/ back-ends
    INPUT_CONSTRAINTS = ("paper", "exact")
    MODELS = ("point_mass", "envelope")

    def __post_init__(self) -> None:
        check_declared(self)
        if not 1 <= self.fine_steps <= self.horizon_steps:
            raise ConfigError(f"guidance.fine_steps must be in [1, guidance.horizon_steps = "
                              f"{self.horizon_steps}], got {self.fine_steps}")
        if not self.tick_budget_s < self.step_s:
            raise ConfigError(f"guidance.tick_budget_s ({self.tick_budget_s!r} s) must be < guidance.step_s "
                              f"({self.step_s} s)")
        if self.coarse_step_s < self.step_s:
            raise ConfigError(f"guidance.coarse_step_s ({self.coarse_step_s}) must be >= guidance.step_s "
                              f"({self.step_s})")
        if not self.plan_follow_full_m > self.plan_follow_from_m:
            raise ConfigError(f"guidance.plan_follow_full_m ({self.plan_follow_full_m}) must be > "
                              f"guidance.plan_follow_from_m ({self.plan_follow_from_m})")
        if self.solver not in self.SOLVERS:
            raise ConfigError(f"guidance.solver must be one of {self.SOLVERS}, got {self.solver!r}")
        if self.input_constraints == "exact" and self.solver != "ipopt":
            # measured: sqpmethod + qrqp do not converge on the nonlinear thrust rows (docs/truth-model.md)
            raise ConfigError(f"guidance.input_constraints = exact needs guidance.solver = ipopt, got "
                              f"{self.solver!r} (config/exact_constraints.yaml sets both)")
        if self.model not in self.MODELS:
            raise ConfigError(f"guidance.model must be one of {self.MODELS}, got {self.model!r}")
        if self.model == "envelope" and self.input_constraints != "paper":
            raise ConfigError("guidance.model = envelope has its own input constraints (the thrusts within "
                              "Table 1's limits, exact by construction); leave guidance.input_constraints "
                              f"at its default, got {self.input_constraints!r}")
        if self.pitch_band_rad > 0 and self.model != "envelope":
            raise ConfigError(f"guidance.pitch_band_rad = {self.pitch_band_rad} needs guidance.model = "
                              "envelope (the point mass has no attitude)")
        if self.pitch_band_rad > 0 and not self.pitch_rate_radps > 0:
            raise ConfigError("guidance.pitch_rate_radps must be > 0 with a pitch band")
        if self.escape and self.model != "envelope":
            raise ConfigError("guidance.escape needs guidance.model = envelope (the point mass has no attitude)")
        if self.escape and not (self.escape_pitch_rad > self.pitch_band_rad and self.pitch_rate_radps > 0):
            raise ConfigError(f"guidance.escape needs guidance.escape_pitch_rad ({self.escape_pitch_rad}) > "
                              f"guidance.pitch_band_rad ({self.pitch_band_rad}) and guidance.pitch_rate_radps > 0")
        if self.input_constraints not in self.INPUT_CONSTRAINTS:
            raise ConfigError(f"guidance.input_constraints must be one of {self.INPUT_CONSTRAINTS}, "
                              f"got {self.input_constraints!r}")

    def paper_design(self) -> "GuidanceParams":
        """These settings with the paper's own design: a uniform grid, no floor, no path plan, solved by
        IPOPT (the reference solver) (config/paper.yaml)."""
        return dataclasses.replace(self, fine_steps=self.horizon_steps, floor_enabled=False, plan_enabled=False,
                                   solver="ipopt")

    def interval_lengths(self) -> tuple[float, ...]:
        """dt_0 .. dt_{N-1} of the horizon grid (s)."""
        n_fine = self.fine_steps
        return (self.step_s,) * n_fine + (self.coarse_step_s,) * (self.horizon_steps - n_fine)

    @property
    def preview_s(self) -> float:
        return float(sum(self.interval_lengths()))
