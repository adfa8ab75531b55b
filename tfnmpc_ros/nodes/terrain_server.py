"""terrain_server: fits the cosine-series terrain model (core) and publishes it latched.

Publishes (reliable, transient_local, depth 1):
  /tfnmpc/terrain_model   std_msgs/Float64MultiArray  [L (m), h_c (m), c_0 .. c_n (m), ds (m), F_0 .. (m),
                          x0, y0, h_0, E_0, N_0 .., datum, d_0 .. (m)]: the model, the clearance floor of the
                          DEM (core/terrain/floor.py), the path in the map frame (core/mission/leg.py) and the
                          DEM's elevation at the floor's samples (the terrain estimator's prior), one message
  /tfnmpc/floor_path      nav_msgs/Path  frame tfnmpc_path, x = p_x, z = h_floor every ds (no h_min added)
  /tfnmpc/reference_path  nav_msgs/Path  frame tfnmpc_path, x = p_x, z = h_r = h_t + h_c (m) at the
                          fit's dense check points (spacing <= terrain.check_spacing_m)
  /tfnmpc/flyability      diagnostic_msgs/DiagnosticStatus (with node.verdict): the flyability verdict
                          (core/mission/verdict.py) of the model published, for this node's vehicle and
                          guidance settings: level OK flyable, WARN marginal / escape, ERROR unflyable or
                          failed; message = the verdict's line; values = the verdict's numbers and the
                          model it belongs to (length_m, clearance_m, fits). Each new model first
                          publishes a STALE "pending" status, so the previous verdict is never taken for
                          its own; the verdict follows from a worker thread (seconds of IPOPT), never
                          delaying the model; a newer model supersedes a verdict not yet delivered
  /diagnostics            tfnmpc/terrain_server every node.diagnostics_period_s: rank, columns,
                          dense RMS/max residual, L, n, M, the vertical datum of the model and where the
                          DEM's came from, the verdict (verdict_* keys); ERROR after a rejected
                          /tfnmpc/set_path, on an unflyable path or a failed verdict, WARN while the DEM's
                          datum is undeclared and on a marginal or escape-only path
Subscribes:
  /tfnmpc/set_path        nav_msgs/Path: poses' position.x/.y = waypoints in DEM coordinates
                          (lon, lat for the bundled DEM). Re-fit and re-publish; a bad path is logged
                          and the old model stays published.
The DEM is converted into the vehicle's vertical datum (terrain.altitude_datum) before any fit
(core/terrain/datum.py); a DEM whose datum is unknown is taken to be in it, with a WARN, or refused
(exit 2) with terrain.require_datum; datums no grid converts are refused (exit 2) naming both.
Parameters: all core sections (terrain.* drives the fit) plus node.diagnostics_period_s (float, 1.0 s),
node.map_origin ([x, y] in DEM coordinates, NaN = the DEM's centre): the origin of the map frame
(ENU, REP 105) in which map-frame odometry is given; its altitude h_0 is the DEM elevation there, and
node.verdict (bool, true): compute and publish the flyability verdict.
guidance.clearance_m here is THE h_c of the system (its one source): it is sent in the terrain model, and
may be set in flight (`ros2 param set /terrain_server guidance.clearance_m 40.0`): the model is then
re-published with it, no re-fit, and its verdict recomputed.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Path
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from ..core.mission.leg import LegError, leg_in_map, map_origin
from ..core.mission.verdict import ESCAPE, FLYABLE, MARGINAL, UNFLYABLE
from ..core.mission.verdict_worker import VerdictWorker
from ..core.params import ConfigError, check_declared, param
from ..core.terrain.datum import dem_in_vehicle_datum, describe
from ..core.terrain.dem import DemError, load_dem
from ..core.terrain.floor import floor_for_fit
from ..core.terrain.ground_filter import dem_profile
from ..core.terrain.profile import TerrainError, fit_terrain
from . import convert as cv
from . import diag_keys as dk
from .common import add_dynamic_callback, declare_node_parameters, load_node_config, overrides, run_node

NAME = "terrain_server"
# h_c has one source: this node's guidance.clearance_m, sent to the guidance and sim in the model.
DYNAMIC = frozenset({"guidance.clearance_m"})
DIAG_NAME = dk.TERRAIN_SERVER
FLYABILITY_NAME = dk.FLYABILITY
T = dk.TerrainServer
VERDICT_LEVELS = {FLYABLE: cv.OK, MARGINAL: cv.WARN, ESCAPE: cv.WARN, UNFLYABLE: cv.ERROR}
PENDING, FAILED, OFF = "pending", "failed", "off"


@dataclass(frozen=True)
class TerrainServerSettings:
    SECTION = "node"
    diagnostics_period_s: float = param(1.0, "period of the fit diagnostic (wall s)", 0.0, 3600.0, lo_open=True)
    map_origin: tuple = param(
        (math.nan, math.nan),
        "origin [x, y] of the map frame (ENU, REP 105) in DEM coordinates (lon, lat for a geographic DEM); "
        "NaN = the centre of the DEM; its altitude is the DEM elevation there")
    verdict: bool = param(
        True, "compute the flyability verdict (whole-path optimum, seconds of CPU in a background thread) of "
        "each terrain model published and publish it on /tfnmpc/flyability and in /diagnostics")

    def __post_init__(self) -> None:
        check_declared(self)
        if len(self.map_origin) != 2:
            raise ConfigError(f"node.map_origin must be [x, y], got {list(self.map_origin)}")


class TerrainServer(Node):
    def __init__(self, *, context=None, parameters: dict | None = None, name: str = NAME, cli_args=None):
        super().__init__(name, context=context, parameter_overrides=overrides(parameters), cli_args=cli_args)
        declare_node_parameters(self, TerrainServerSettings, DYNAMIC)
        self.config, self.settings = load_node_config(self, TerrainServerSettings)
        tp = self.config.terrain
        dem_path = tp.resolved_dem_file()
        try:
            self.dem, self.datum = dem_in_vehicle_datum(load_dem(dem_path), tp)
        except (DemError, ConfigError) as exc:
            raise ConfigError(f"node {name}: terrain.dem_file / terrain.vertical_datum / terrain.altitude_datum: "
                              f"{exc}") from None
        if self.datum.warning:
            self.get_logger().warning(self.datum.warning)
        try:
            self.origin = map_origin(self.dem, self.settings.map_origin)
        except (DemError, LegError) as exc:
            raise ConfigError(f"node {name}: terrain.dem_file / node.map_origin: {exc}") from None
        try:
            self.fit, self.floor, self.leg = self._fit(tp.waypoint_array())
        except (TerrainError, DemError, ValueError) as exc:
            raise ConfigError(f"node {name}: terrain.dem_file / terrain.waypoints: {exc}") from None
        self.fits = 1
        self.rejected = 0
        self.last_error = ""
        self.model_pub = self.create_publisher(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, cv.LATCHED_QOS)
        self.reference_pub = self.create_publisher(Path, cv.REFERENCE_PATH_TOPIC, cv.LATCHED_QOS)
        self.floor_pub = self.create_publisher(Path, cv.FLOOR_PATH_TOPIC, cv.LATCHED_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, 10)
        self.verdict_request = 0    # the model publication whose verdict is wanted (1 = the first)
        self.verdict_result = None  # its VerdictResult once delivered, else None (pending)
        self.verdict_worker = None
        if self.settings.verdict:
            self.flyability_pub = self.create_publisher(DiagnosticStatus, cv.FLYABILITY_TOPIC, cv.LATCHED_QOS)
            # the worker thread hands results over through this guard: they are published on the executor
            self._arrived = deque()
            self._verdict_guard = self.create_guard_condition(self._on_verdict)
            self.verdict_worker = VerdictWorker(self._verdict_arrived)
        self.create_subscription(Path, cv.SET_PATH_TOPIC, self._on_set_path, cv.STREAM_QOS)
        self.create_timer(self.settings.diagnostics_period_s, self._publish_diagnostics)
        self._publish_fit()
        add_dynamic_callback(self, TerrainServerSettings, self._on_set)
        m = self.fit.model
        self.get_logger().info(
            f"terrain model ready: L = {m.length_m:.1f} m, n = {m.order}, M = {tp.num_samples}, "
            f"rank {self.fit.rank}/{self.fit.num_columns}, dense RMS {self.fit.rms_error_m:.3f} m "
            f"(DEM {dem_path}; heights {describe(self.datum.model_datum)}"
            + (f", converted from {describe(self.datum.dem_datum)})" if self.datum.convert else ")"))

    def _fit(self, points):
        tp = self.config.terrain
        fit = fit_terrain(self.dem, points, tp.num_samples, tp.order, tp.check_spacing_m)
        leg = leg_in_map(self.dem, self.origin, fit.path.waypoints, fit.model.length_m)
        return fit, floor_for_fit(fit, tp), leg

    def _on_set(self, config, changed: dict) -> str | None:
        """guidance.clearance_m (h_c) in flight: the model is re-published with it (no re-fit)."""
        self.config = self.config.replace(guidance=config.guidance)
        self.get_logger().info(f"h_c = {config.guidance.clearance_m} m: re-publishing the terrain model")
        self._publish_fit()
        return None

    def _publish_fit(self) -> None:
        fit, h_c = self.fit, self.config.guidance.clearance_m
        self.model_pub.publish(cv.encode_terrain_model(fit.model.length_m, h_c, fit.model.coefficients,
                                                       self.floor, (self.origin, self.leg.P),
                                                       vertical_datum=self.datum.model_datum,
                                                       dem_profile=dem_profile(fit, self.floor)))
        stamp = self.get_clock().now().nanoseconds
        self.reference_pub.publish(cv.profile_to_path(fit.dense_p_x_m, fit.dense_model_m + h_c, stamp))
        self.floor_pub.publish(cv.profile_to_path(self.floor.p_x_m, self.floor.values, stamp))
        if self.verdict_worker is not None:
            # after the model, never before it: the old verdict is withdrawn (pending) as the new one is asked
            self.verdict_request += 1
            self.verdict_result = None
            self.verdict_worker.submit(self.verdict_request, self.config, fit, self.floor)
            self._publish_flyability()
        self._publish_diagnostics()

    def _verdict_arrived(self, result) -> None:
        """In the worker thread: queue the result for the executor thread (_on_verdict)."""
        self._arrived.append(result)
        self._verdict_guard.trigger()

    def _on_verdict(self) -> None:
        while self._arrived:
            result = self._arrived.popleft()
            if result.request != self.verdict_request:
                continue  # the verdict of a model published before the current one: superseded
            self.verdict_result = result
            self._publish_flyability()
            level, message, _ = self._verdict_view()
            log = self.get_logger()
            {cv.OK: log.info, cv.WARN: log.warning}.get(level, log.error)(
                f"flyability verdict ({result.time_s:.1f} s): {message}")
            self._publish_diagnostics()

    def _verdict_view(self) -> tuple:
        """(level or None, message, values) of the verdict of the model published: off, pending, failed or
        the verdict's level (OK flyable, WARN marginal / escape, ERROR unflyable)."""
        if self.verdict_worker is None:
            return None, "", {T.VERDICT: OFF}
        m, h_c = self.fit.model, self.config.guidance.clearance_m
        r = self.verdict_result
        if r is None:
            return cv.STALE, (f"pending: the flyability verdict of the path of L = {m.length_m:.1f} m with "
                              f"h_c = {h_c:.1f} m is being computed"), {T.VERDICT: PENDING}
        if r.verdict is None:
            return cv.ERROR, f"flyability verdict failed: {r.error}", {T.VERDICT: FAILED, "error": r.error,
                                                                      "time_s": r.time_s}
        v = r.verdict
        return VERDICT_LEVELS[v.level], v.line("path"), {
            T.VERDICT: v.level, "min_clearance_m": v.min_clearance_m,
            "min_clearance_escape_m": v.min_clearance_escape_m, "min_clearance_floor_m": v.min_clearance_floor_m,
            "margin_m": v.margin_m, "speed_max_mps": v.speed_max_mps, "time_s": r.time_s,
            "held_status": v.held_status, "escape_status": v.escape_status}

    def _publish_flyability(self) -> None:
        level, message, values = self._verdict_view()
        # which model it belongs to: the path (its length, its fit's number, as in /diagnostics) and h_c
        values.update({T.LENGTH_M: self.fit.model.length_m, "clearance_m": self.config.guidance.clearance_m,
                       T.FITS: self.fits})
        self.flyability_pub.publish(cv.diagnostic_status(FLYABILITY_NAME, level, message, values))

    def _on_set_path(self, msg: Path) -> None:
        points = cv.path_to_points(msg)[:, :2]
        try:
            fit, floor, leg = self._fit(points)
        except (TerrainError, DemError, ValueError) as exc:
            self.rejected += 1
            self.last_error = f"set_path rejected ({len(points)} waypoints): {exc}"
            self.get_logger().error(f"{self.last_error}; keeping the previous terrain model")
            self._publish_diagnostics()
            return
        self.fit, self.floor, self.leg, self.last_error = fit, floor, leg, ""
        self.fits += 1
        self.get_logger().info(f"new path ({len(points)} waypoints): L = {fit.model.length_m:.1f} m, "
                               f"dense RMS {fit.rms_error_m:.3f} m")
        self._publish_fit()

    def _publish_diagnostics(self) -> None:
        fit = self.fit
        values = {"rank": fit.rank, "columns": fit.num_columns, "dense_rms_error_m": fit.rms_error_m,
                  "dense_max_error_m": fit.max_error_m, T.LENGTH_M: fit.model.length_m,
                  "order_n": fit.model.order, "num_samples_M": int(fit.sample_p_x_m.size),
                  T.FITS: self.fits, T.REJECTED_PATHS: self.rejected,
                  "floor_samples": int(self.floor.values.size), "floor_spacing_m": self.floor.spacing_m,
                  "floor_above_dem_max_m": float(np.max(self.floor.at(fit.dense_p_x_m) - fit.dense_dem_m)),
                  "map_origin_x": self.origin[0], "map_origin_y": self.origin[1],
                  "map_origin_altitude_m": self.origin[2],
                  **{k: v for k, v in self.datum.as_dict().items() if k != "warning"}}
        level, message = self._fit_status()
        v_level, v_message, v_values = self._verdict_view()
        values.update({k if k == T.VERDICT else f"verdict_{k}": v for k, v in v_values.items()})
        # a marginal, escape-only or unflyable path (or a failed verdict) raises the status; pending
        # (STALE on /tfnmpc/flyability) and flyable leave it to the fit
        if v_level in (cv.WARN, cv.ERROR) and v_level >= level:
            message = v_message if v_level > level else f"{message}; {v_message}"
            level = v_level
        self.diag_pub.publish(cv.diagnostic(DIAG_NAME, level, message, values,
                                            self.get_clock().now().nanoseconds))

    def _fit_status(self) -> tuple:
        """(level, message) of the fit and the DEM alone."""
        fit = self.fit
        if self.last_error:
            return cv.ERROR, self.last_error
        if self.datum.warning:
            return cv.WARN, self.datum.warning
        if fit.rank < fit.num_columns:
            return cv.OK, f"fit rank {fit.rank} < {fit.num_columns} columns (minimum-norm fit)"
        return cv.OK, "terrain model published"

    def destroy_node(self):
        if self.verdict_worker is not None:
            self.verdict_worker.close()  # waits for a verdict being solved (core/mission/verdict_worker.py)
            self.verdict_worker = None
        super().destroy_node()


def main(argv=None) -> int:
    return run_node(lambda: TerrainServer(), NAME, argv)


if __name__ == "__main__":
    raise SystemExit(main())
