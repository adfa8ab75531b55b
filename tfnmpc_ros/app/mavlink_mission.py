"""`tfnmpc mavlink`: the guidance on an autopilot's MAVLink link: terrain_server, guidance and mavlink_bridge as
processes (app/launcher.py), and with --loopback the MAVLink vehicle (app/mavlink_vehicle.py) in place of the sim.

  tfnmpc mavlink [--connection udpin:0.0.0.0:14550] [--guided-mode GUIDED|OFFBOARD] [--altitude-frame amsl|terrain]
                 [--attitude-target] [--prestream] [--params-file F]... [--waypoints=x0,y0,...]
                 [--loopback [--autopilot ardupilot|px4] [--out out/mavlink]] [--domain-id D] [--timeout S]

The guidance flies from the bridge's map-frame odometry (node.state_input = map), in real time (an autopilot
has no simulated clock). Without --loopback the bridge talks to the autopilot named by --connection (ArduPilot or
PX4, a SITL or a vehicle: docs/autopilots.md) until Ctrl-C (exit 130). With --loopback the bridge listens on a
free UDP port of 127.0.0.1 and the MAVLink vehicle flies the path behind it: it arms and enters the guided mode
once the bridge is ready, and the run ends at the end of the path (exit 0; 1 if it failed or went below h_min;
2 for a configuration error); its metrics and the setpoints' arrival times go to --out/vehicle.json.
"""

from __future__ import annotations

import argparse
import socket
import sys
import tempfile
from pathlib import Path

import yaml

from ..core.params import ConfigError, config_dir, load_config
from . import launcher

BRIDGE = ("mavlink_bridge", "tfnmpc_ros.nodes.mavlink_bridge", [])
VEHICLE_MODULE = "tfnmpc_ros.app.mavlink_vehicle"
GUIDED = {"ardupilot": "GUIDED", "px4": "OFFBOARD"}


def parse_args(argv):
    p = argparse.ArgumentParser(prog="tfnmpc mavlink", description=__doc__.splitlines()[0])
    p.add_argument("--connection", default=None,
                   help="the autopilot's link (pymavlink string; default node.connection, udpin:0.0.0.0:14550)")
    p.add_argument("--guided-mode", default=None, help="the mode setpoints stream in (default: GUIDED; OFFBOARD "
                                                       "with --autopilot px4)")
    p.add_argument("--altitude-frame", choices=("amsl", "terrain"), default=None)
    p.add_argument("--attitude-target", action="store_true", help="also send SET_ATTITUDE_TARGET")
    p.add_argument("--prestream", action="store_true", help="stream while armed in another mode too (PX4)")
    p.add_argument("--loopback", action="store_true", help="fly the MAVLink vehicle on 127.0.0.1 behind the bridge")
    p.add_argument("--autopilot", choices=tuple(GUIDED), default="ardupilot", help="the loopback vehicle's flavour")
    p.add_argument("--out", type=Path, default=Path("out/mavlink"), help="folder of the loopback vehicle's JSON")
    launcher.add_graph_arguments(p)
    p.add_argument("--waypoints", default=None, help="path override: x0,y0,x1,y1,... in DEM coordinates")
    p.add_argument("--timeout", type=float, default=None,
                   help="wall-clock limit of the run (s; default 900 with --loopback, none without)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    args = p.parse_args(argv)
    if args.domain_id is not None and not 0 <= args.domain_id <= 101:
        p.error("--domain-id must be in 0..101")
    # what launcher._run reads: real time, no monitor (the vehicle measures the run), no recorder
    args.mode, args.no_metrics, args.no_record, args.live = "realtime", True, True, False
    if args.timeout is None:
        args.timeout = 900.0 if args.loopback else 1e9
    return args


def free_udp_port() -> int:
    """A UDP port of 127.0.0.1 free now (the bridge binds it a moment later; a collision fails its start)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bridge_parameters(args) -> dict:
    out = {}
    if args.loopback:
        out["node.connection"] = f"udpin:127.0.0.1:{args.port}"
    if args.connection:
        out["node.connection"] = args.connection
    mode = args.guided_mode or (GUIDED[args.autopilot] if args.loopback else None)
    if mode:
        out["node.guided_mode"] = mode
    if args.altitude_frame:
        out["node.altitude_frame"] = args.altitude_frame
    if args.attitude_target:
        out["node.attitude_target"] = True
    if args.prestream:
        out["node.prestream"] = True
    return out


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    cfg_dir = (args.config_dir or config_dir()).resolve()
    args.port = free_udp_port() if args.loopback else None
    processes = [p for p in launcher.PROCESSES if p[0] != "sim"] + [BRIDGE]
    if args.loopback:
        vehicle = ["--connection", f"udpout:127.0.0.1:{args.port}", "--autopilot", args.autopilot, "--arm-on-link",
                   "--out", str((args.out / "vehicle.json").resolve())]
        processes.append(("sim", VEHICLE_MODULE, vehicle))
    with tempfile.TemporaryDirectory(prefix="tfnmpc_mavlink_") as tmp:
        try:
            per_node = {"guidance": {"node.state_input": "map"}, "mavlink_bridge": bridge_parameters(args)}
            overrides = Path(tmp) / "mavlink_overrides.yaml"
            overrides.write_text(yaml.safe_dump(launcher.overrides_document(args, processes, per_node=per_node)))
            commands = launcher.build_commands(args, processes, cfg_dir, overrides)
            files = [cfg_dir / "vehicle.yaml"] + [cfg_dir / f"{n}.yaml" for n, _m, _e in processes
                                                  if (cfg_dir / f"{n}.yaml").exists()] + list(args.params_file)
            config = load_config(files + [overrides])
        except (ConfigError, ValueError) as exc:
            print(f"tfnmpc mavlink: {exc}", file=sys.stderr)
            return 2
        return launcher.with_view(args, "mavlink",
                                  lambda view: launcher._run(args, commands, config, view, report_metrics=False))


if __name__ == "__main__":
    from tfnmpc_ros.app import launcher as _launcher

    _launcher.OWNS_PROCESS = True
    raise SystemExit(main())
