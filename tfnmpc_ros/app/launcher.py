"""`tfnmpc mission`: run terrain_server, guidance and sim as separate processes, then print metrics.

Each node runs as `python -m tfnmpc_ros.nodes.<x> --ros-args --params-file <config>/vehicle.yaml
--params-file <config>/<x>.yaml [extra files] [-p use_sim_time:=true] ...`. Output is forwarded line
by line with a `[name]` prefix. An in-process monitor node (nodes/monitor.py) collects the states at
the command stamps, the commands and solve times; when the sim exits 0 (end of path) the other
processes are stopped (SIGINT, then SIGTERM, then SIGKILL) and the core metrics are printed.
Ctrl-C / SIGTERM stops everything the same way. Exit code 0 only if every process ended cleanly and
the sim reached the end of the path; 130 if interrupted cleanly; 2 for a configuration error.

A recorder process (bag/recorder.py) writes every run to `<bag dir>/mission_<time>.mcap` (default
`bags/`, `--no-record` to skip); the figures and metrics of the run are then made from that bag
(bag/report.py) into `--out` (default `out/mission`). Without a bag the monitor's metrics are printed.

`--live` streams the run to Foxglove: a WebSocket server on 127.0.0.1:`--live-port` (app/live.py;
the layout is config/foxglove_layout.json, docs/live-view.md). The distance flown, sim time,
real-time factor and ETA of the run are shown on stderr from the monitor's states (app/progress.py);
`--quiet` turns that off.

The process list is extensible: `PROCESSES` (name, module, extra args) or `main(argv, extra=...)`.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

from ..core.params import ConfigError, config_dir, load_config
from .preflight import add_verdict_argument, check_node_files, path_verdicts, refused, warn_speed_limit
from .progress import console

PROCESSES = [
    ("terrain_server", "tfnmpc_ros.nodes.terrain_server", []),
    ("guidance", "tfnmpc_ros.nodes.guidance", []),
    ("sim", "tfnmpc_ros.nodes.sim", []),
]
SIGINT_WAIT_S = 5.0
# Set by the command-line entry points (cli.main without argv, `python -m` of a launcher module): the
# process is the launcher's, so a monitor teardown that hangs may end it.
OWNS_PROCESS = False
SIGTERM_WAIT_S = 3.0
# The guidance subscribes after building its solver: on the first use of a problem shape that includes
# compiling its C code (tens of seconds, docs/design-and-equations.md "Solver back-ends"), later runs load it in ms.
MATCH_TIMEOUT_S = 60.0


def add_graph_arguments(p) -> None:
    """--domain-id, --config-dir and --params-file: the node graph's options, alike in mission, survey and
    mavlink."""
    p.add_argument("--domain-id", type=int, default=None,
                   help="ROS_DOMAIN_ID for all nodes (0..101); refused when another tfnmpc graph is on it. Default: "
                        "the first free domain from $ROS_DOMAIN_ID (app/domain.py)")
    p.add_argument("--config-dir", type=Path, default=None, help="directory of vehicle.yaml and <node>.yaml")
    p.add_argument("--params-file", action="append", default=[], type=Path,
                   help="extra ROS params file for every node (repeatable, applied after the defaults)")


def parse_args(argv):
    p = argparse.ArgumentParser(prog="tfnmpc mission", description=__doc__.splitlines()[0])
    p.add_argument("--mode", choices=("accelerated", "realtime"), default="accelerated",
                   help="accelerated: sim publishes /clock, lockstep with the guidance (default)")
    add_graph_arguments(p)
    p.add_argument("--waypoints", default=None,
                   help="path override: comma-separated x0,y0,x1,y1,... in DEM coordinates (lon,lat)")
    p.add_argument("--timeout", type=float, default=900.0, help="wall-clock limit of the mission (s)")
    p.add_argument("--no-metrics", action="store_true", help="do not run the metrics monitor")
    p.add_argument("--bag-dir", type=Path, default=Path("bags"), help="folder for the run's bag (default bags/)")
    p.add_argument("--no-record", action="store_true", help="do not record a bag")
    p.add_argument("--out", type=Path, default=Path("out/mission"),
                   help="folder for the figures and metrics.json made from the bag (default out/mission)")
    add_view_arguments(p)
    add_verdict_argument(p)
    args = p.parse_args(argv)
    if args.domain_id is not None and not 0 <= args.domain_id <= 101:
        p.error("--domain-id must be in 0..101")
    if args.live and args.no_metrics:
        p.error("--live needs the monitor: it cannot be combined with --no-metrics")
    return args


def add_view_arguments(p) -> None:
    """--live, --live-port and --quiet (tfnmpc mission and tfnmpc survey)."""
    from .live import DEFAULT_PORT

    p.add_argument("--live", action="store_true",
                   help="stream the run to Foxglove: a WebSocket server on 127.0.0.1 (docs/live-view.md)")
    p.add_argument("--live-port", type=int, default=DEFAULT_PORT,
                   help=f"port of the --live server on 127.0.0.1 (default {DEFAULT_PORT}; 0: any free port)")
    p.add_argument("--quiet", action="store_true", help="no progress display")


def parse_waypoints(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v]
    except ValueError:
        raise ConfigError(f"--waypoints must be comma-separated numbers, got {text!r}") from None
    if len(values) < 4 or len(values) % 2:
        raise ConfigError(f"--waypoints needs an even count >= 4 of values, got {len(values)}")
    return values


def overrides_document(args, processes, common_extra=None, per_node=None) -> dict:
    """Per-node params-file document with the launcher's overrides (plus `common_extra` for every
    node and `per_node` {name: {param: value}}, e.g. a survey's).

    Node-specific keys, because rcl lets a node's own entry (e.g. `sim:` in sim.yaml) beat `-p` and
    `/**` values; this file comes last, so it wins over the config files.
    """
    common = dict(common_extra or {})
    if args.mode == "accelerated":
        common["use_sim_time"] = True
    if args.waypoints:
        common["terrain.waypoints"] = parse_waypoints(args.waypoints)
    doc = {}
    for name, _module, _extra in processes:
        if name == "recorder":
            continue  # wall-clock timers: under sim time it would wait for a /clock nobody sends yet
        params = copy.deepcopy(common)  # no shared objects: rcl's YAML parser rejects aliases
        if name == "sim":
            params["node.mode"] = args.mode
            # Everyone who must see the very first state: guidance, monitor, recorder.
            params["node.start_subscribers"] = 1 + (not args.no_metrics) + (not args.no_record)
        params.update(copy.deepcopy((per_node or {}).get(name, {})))
        if params:
            doc[name] = {"ros__parameters": params}
    return doc


def build_commands(args, processes, cfg_dir: Path, overrides_file: Path | None) -> list[tuple[str, list[str]]]:
    out = []
    for name, module, extra in processes:
        cmd = [sys.executable, "-m", module, "--ros-args", "--params-file", str(cfg_dir / "vehicle.yaml")]
        own = cfg_dir / f"{name}.yaml"
        if own.exists():
            cmd += ["--params-file", str(own)]
        for f in args.params_file:
            cmd += ["--params-file", str(f)]
        if overrides_file is not None:
            cmd += ["--params-file", str(overrides_file)]
        out.append((name, cmd + list(extra)))
    return out


class _Child:
    def __init__(self, name: str, cmd: list[str], env: dict, lock: threading.Lock):
        self.name = name
        self.proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, text=True, bufsize=1,
                                     start_new_session=True)  # signals come only from us
        self.thread = threading.Thread(target=self._forward, args=(lock,), daemon=True)
        self.thread.start()

    def _forward(self, lock: threading.Lock) -> None:
        for line in self.proc.stdout:
            with lock:
                console(f"[{self.name}] {line.rstrip()}")


def _stop(children: list[_Child]) -> None:
    for sig, wait_s in ((signal.SIGINT, SIGINT_WAIT_S), (signal.SIGTERM, SIGTERM_WAIT_S), (signal.SIGKILL, 5.0)):
        alive = [c for c in children if c.proc.poll() is None]
        if not alive:
            return
        if sig == signal.SIGTERM:  # still alive after SIGINT: get its stacks into the log first
            for c in alive:
                print(f"[launcher] {c.name} did not stop on SIGINT; its stacks:", flush=True)
                c.proc.send_signal(signal.SIGUSR1)
            time.sleep(0.5)
        for c in alive:
            try:
                c.proc.send_signal(sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + wait_s
        for c in alive:
            try:
                c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass


class _Monitor:
    """RunMonitor in its own context and executor thread."""

    def __init__(self, domain_id: int | None, node_factory=None, **node_options):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        from ..nodes.monitor import RunMonitor

        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain_id, signal_handler_options=None)
        self.node = (node_factory or RunMonitor)(context=self.ctx, **node_options)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            while self.ctx.ok():
                self.executor.spin_once(timeout_sec=0.1)
        except Exception:  # shutdown races end the thread quietly
            pass

    def close(self, code: int = 0) -> None:
        """Stop the monitor. In a process of the launcher's own (OWNS_PROCESS), a DDS teardown that hangs
        ends it with `code` (nodes/common.exit_if_stuck); called in another program, it is that program's
        to bound."""
        from ..nodes.common import exit_if_stuck

        self.ctx.try_shutdown()
        self.thread.join(timeout=5.0)
        with exit_if_stuck(code) if OWNS_PROCESS else contextlib.nullcontext():
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()


def main(argv=None, extra=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    return with_view(args, "mission", lambda view: _mission(args, extra, view))


def with_view(args, label: str, body) -> int:
    """`body(view)` with the run's view (_RunView) open: made first, so that with --live the server's
    address is the first line of the output; 2 if the live view cannot start."""
    from .live import LiveError

    try:
        view = _RunView(args, label)
    except LiveError as exc:
        print(f"tfnmpc {label}: {exc}", file=sys.stderr)
        return 2
    with contextlib.closing(view):
        return body(view)


def _mission(args, extra, view) -> int:
    cfg_dir = (args.config_dir or config_dir()).resolve()
    bag, recorder = None, []
    if not args.no_record:
        bag = (args.bag_dir / time.strftime("mission_%Y%m%d-%H%M%S.mcap")).resolve()
        bag.parent.mkdir(parents=True, exist_ok=True)
        # First, so it is subscribed before anything is published.
        recorder = [("recorder", "tfnmpc_ros.bag.recorder", ["-p", f"output:={bag}"])]
    processes = recorder + PROCESSES + list(extra or [])
    tmp = tempfile.TemporaryDirectory(prefix="tfnmpc_mission_")
    try:
        doc = overrides_document(args, processes)
        overrides_file = None
        if doc:
            overrides_file = Path(tmp.name) / "launcher_overrides.yaml"
            overrides_file.write_text(yaml.safe_dump(doc))
        commands = build_commands(args, processes, cfg_dir, overrides_file)
        files = [cfg_dir / "vehicle.yaml"] + [cfg_dir / f"{n}.yaml" for n, _m, _e in processes
                                              if (cfg_dir / f"{n}.yaml").exists()] + list(args.params_file)
        config = load_config(files)
        check_node_files([n for n, _m, _e in processes], files)
        if args.waypoints:
            config = config.replace(terrain=dataclasses.replace(
                config.terrain, waypoints=tuple(parse_waypoints(args.waypoints))))
        verdicts = _path_verdict(config)
    except (ConfigError, ValueError) as exc:
        print(f"tfnmpc mission: {exc}", file=sys.stderr)
        tmp.cleanup()
        return 2
    if refused(verdicts, "mission", args.fly_unflyable):
        tmp.cleanup()
        return 1
    warn_speed_limit(config, config.vehicle.nominal_speed_mps, "vehicle.nominal_speed_mps", "mission")
    try:
        rc = _run(args, commands, config, view, report_metrics=bag is None)
        if bag is not None and bag.exists():
            reported = _report_bag(bag, args.out, files + ([overrides_file] if overrides_file else []), config)
            rc = rc if rc == 130 else reported or rc  # stopped by Ctrl-C: reported, and still 130
        return rc
    finally:
        tmp.cleanup()


def _path_verdict(config) -> list:
    """The flyability verdict of the mission's path (app/preflight.py), before any process starts."""
    from ..core.terrain.profile import fit_from_params

    return path_verdicts(config, [fit_from_params(config.terrain, config.base_dir)], ["path"])


def _report_bag(bag: Path, out: Path, params_files, config) -> int:
    """Figures + metrics from the recorded bag; 1 if the bag shows a failed run (core/mission/outcome.py)."""
    from ..bag.report import BagError, report
    from ..core.mission.outcome import print_verdict

    print(f"[launcher] bag: {bag}", flush=True)
    try:
        metrics = report(bag, out, params_files=params_files)
    except BagError as exc:
        print(f"[launcher] cannot report on the bag: {exc}", flush=True)
        return 1
    return print_verdict(metrics, config, "[launcher] ")


def _child_env(domain_id: int) -> dict:
    """The children's environment: the run's ROS domain, unbuffered output, this same package first."""
    from ..nodes.common import package_root

    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    root = str(package_root())
    env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


class _RunView:
    """What is shown while the run flies: its progress (app/progress.py, from the monitor's states) and
    with --live the Foxglove server (app/live.py) the monitor forwards its messages to."""

    def __init__(self, args, label: str):
        self.label, self.enabled = label, not getattr(args, "quiet", False)
        self.progress, self._ended = None, False
        self._lock = threading.Lock()  # the monitor's thread makes the progress, the main thread ends it
        self.live = None
        if getattr(args, "live", False):
            from ..nodes.monitor import FORWARDED_TOPICS
            from .live import LiveView

            self.live = LiveView(args.live_port, topics=FORWARDED_TOPICS)
            console(f"[{label}] live view: Foxglove WebSocket server on {self.live.url} (layout: "
                    f"config/foxglove_layout.json, docs/live-view.md)")

    def node_options(self) -> dict:
        """The monitor's callbacks (nodes/monitor.py)."""
        out = {"on_progress": self._on_progress} if self.enabled else {}
        if self.live is not None:
            out["forward"] = self.live.forward
        return out

    def _on_progress(self, done_m: float, total_m: float | None, sim_s: float) -> None:
        from .progress import Progress

        with self._lock:
            if self.progress is None:
                if total_m is None or self._ended:  # no terrain model yet: nothing to measure against
                    return
                self.progress = Progress(self.label, total_m, "m")
        self.progress.update(done_m, sim_s=sim_s)

    def end_progress(self) -> None:
        with self._lock:
            self._ended = True
        if self.progress is not None:
            self.progress.close()

    def close(self) -> None:
        self.end_progress()
        if self.live is not None:
            self.live.close()
            console(f"[{self.label}] live view closed: {sum(self.live.counts.values())} messages forwarded on "
                    f"{len(self.live.counts)} topics")


def _start(commands, env, lock, monitor, stop, children: list) -> None:
    """Start the children in order into `children` (so a failed start still stops the earlier ones);
    the sim only once the monitor hears the guidance."""
    for name, cmd in commands:
        if name == "sim" and monitor is not None:
            # Endpoint matches can come seconds late; the sim only sees its own, so the monitor must
            # hear the guidance before the first command is sent.
            end = time.monotonic() + MATCH_TIMEOUT_S
            while not monitor.node.guidance_matched() and time.monotonic() < end and not stop.is_set():
                time.sleep(0.05)
            if not monitor.node.guidance_matched():
                with lock:
                    console("[launcher] warning: monitor not matched with the guidance; metrics may be "
                            "incomplete")
        children.append(_Child(name, cmd, env, lock))


def _watch(children, rc: dict, timeout_s: float, monitor, stop) -> str:
    """Why the run stops: the sim ended, a child failed, the timeout, the monitor's abort or a signal."""
    deadline = time.monotonic() + timeout_s
    while not stop.is_set():
        for c in children:
            code = c.proc.poll()
            if code is not None and c.name not in rc:
                rc[c.name] = code
        if "sim" in rc:
            return "sim finished" if rc["sim"] == 0 else f"sim failed (rc {rc['sim']})"
        failed = [n for n, code in rc.items() if code != 0]
        if failed:
            return f"{', '.join(failed)} failed"
        if time.monotonic() > deadline:
            return f"mission timeout ({timeout_s} s)"
        if monitor is not None and getattr(monitor.node, "abort_reason", None):
            return monitor.node.abort_reason
        stop.wait(0.1)
    return "interrupted"


def _run(args, commands, config, view, report_metrics: bool = True, monitor_factory=None, on_monitor=None) -> int:
    """Run the processes until the sim ends, shown by `view` (with_view); `monitor_factory(context=...,
    **callbacks)` makes the in-process monitor node (a RunMonitor; its `abort_reason`, once set, stops the
    run), `on_monitor(node) -> bool` reports on it before it closes (False fails the run). The graph runs
    on a ROS domain no other tfnmpc graph is on (app/domain.py), held until it ends; 2 if there is none."""
    from .domain import DomainBusy, claim_domain

    try:
        claim = claim_domain(args.domain_id, view.label)
    except DomainBusy as exc:
        print(f"tfnmpc {view.label}: {exc}", file=sys.stderr)
        return 2
    try:
        if claim.note:
            console(f"[{view.label}] {claim.note}")
        env = _child_env(claim.domain_id)
        monitor = None if args.no_metrics else _Monitor(claim.domain_id, monitor_factory, **view.node_options())
        return _fly(args, commands, config, report_metrics, on_monitor, env, threading.Lock(), monitor, view)
    finally:
        claim.release()


def _fly(args, commands, config, report_metrics, on_monitor, env, lock, monitor, view) -> int:
    """_run with its monitor and view made."""
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    children: list[_Child] = []
    rc = {}
    reason = "interrupted"
    try:
        _start(commands, env, lock, monitor, stop, children)
        reason = _watch(children, rc, args.timeout, monitor, stop)
        view.end_progress()
        with lock:
            print(f"[launcher] stopping: {reason}", flush=True)
        if monitor is not None and reason == "sim finished":
            # The sim's final diagnostic follows its last state: wait for it, then drain a little.
            end = time.monotonic() + 5.0
            while not monitor.node.collector.sim_finished and time.monotonic() < end:
                time.sleep(0.05)
            time.sleep(0.3)
        _stop(children)
    finally:
        _stop(children)
        for c in children:
            c.thread.join(timeout=2.0)
            rc.setdefault(c.name, c.proc.returncode)
        for s, h in previous.items():
            signal.signal(s, h)
    ok = reason == "sim finished" and all(code == 0 for code in rc.values())
    print("[launcher] exit codes: " + ", ".join(f"{n}={rc[n]}" for n, _c in commands), flush=True)
    if monitor is not None:
        if report_metrics:
            ok = _report(monitor, config) and ok
        if on_monitor is not None:
            ok = on_monitor(monitor.node) and ok
    if reason == "interrupted" and all(code == 0 for code in rc.values()):
        code = 130  # stopped cleanly by Ctrl-C / SIGTERM before the end of the path
    else:
        code = 0 if ok else 1
    if monitor is not None:
        monitor.close(code)
    return code


def _report(monitor, config) -> bool:
    from ..core.mission.metrics import format_metrics
    from ..core.mission.outcome import print_verdict
    from ..core.terrain.profile import fit_from_params

    col = monitor.node.collector
    print(f"[launcher] monitor received {len(col.states)} states, {len(col.commands)} commands, "
          f"{len(col.solve_time_s)} solve times", flush=True)
    try:
        fit = fit_from_params(config.terrain)
        metrics = monitor.node.collector.metrics(config, fit)
    except (ValueError, OSError) as exc:
        print(f"[launcher] no metrics: {exc}", flush=True)
        return False
    print("[launcher] mission metrics:\n" + format_metrics(metrics), flush=True)
    return print_verdict(metrics, config, "[launcher] ") == 0


if __name__ == "__main__":
    OWNS_PROCESS = True
    raise SystemExit(main())
