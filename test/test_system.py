"""Whole loop: in one process (accelerated, one SingleThreadedExecutor) and via the launcher."""

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import DOMAIN_ID, NO_VERDICT, add, ros_context, spin_until

from tfnmpc_ros.bag.replay_check import replay_tolerance_n
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
from tfnmpc_ros.core.mission.metrics import metrics_for_run
from tfnmpc_ros.core.params import Config
from tfnmpc_ros.core.terrain.floor import floor_for_fit
from tfnmpc_ros.core.terrain.profile import fit_from_params
from tfnmpc_ros.nodes.guidance import Guidance
from tfnmpc_ros.nodes.monitor import RunMonitor
from tfnmpc_ros.nodes.sim import Sim
from tfnmpc_ros.nodes.terrain_server import TerrainServer

ROOT = Path(__file__).resolve().parents[1]
# About 300 m of the default path (same start and heading).
_WP = Config().terrain.waypoint_array()
SHORT_WAYPOINTS = [float(v) for v in np.concatenate([_WP[0], _WP[0] + (_WP[1] - _WP[0]) * 300.0 / 2700.0])]


def fly_in_process():
    """One accelerated mission, all nodes in one executor. Returns (guidance, sim, metrics)."""
    sim_time = {"use_sim_time": True}
    with ros_context() as (ctx, ex, nodes):
        server = add(ex, nodes, TerrainServer(context=ctx, parameters=NO_VERDICT))
        guidance = add(ex, nodes, Guidance(context=ctx, parameters=sim_time))
        monitor = add(ex, nodes, RunMonitor(context=ctx))
        sim = add(ex, nodes, Sim(context=ctx, parameters={**sim_time, "node.mode": "accelerated",
                                                          "node.start_subscribers": 2}))
        t0 = time.monotonic()
        assert spin_until(ex, lambda: sim.finished, 600)  # a hang guard: ~40 s idle, a few times that loaded
        wall = time.monotonic() - t0
        spin_until(ex, lambda: False, 0.3)
        metrics = monitor.collector.metrics(guidance.config, server.fit)
    metrics["wall_s"] = wall
    return guidance, sim, metrics


@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_in_process_loop_matches_core_and_is_deterministic():
    config = Config()
    fit = fit_from_params(config.terrain)
    log = run_closed_loop(config, fit.model, floor=floor_for_fit(fit, config.terrain))
    core = metrics_for_run(log, fit, config)
    g1, s1, m1 = fly_in_process()
    print(f"\ncore RMS {core['altitude_error_rms_m']:.4f} m, ROS RMS {m1['altitude_error_rms_m']:.4f} m, "
          f"{m1['steps']} steps in {m1['wall_s']:.1f} s wall, solve median {m1['solve_time_median_ms']:.2f} ms "
          f"p99 {m1['solve_time_p99_ms']:.2f} ms")
    assert s1.reached_end and s1.exit_code == 0 and m1["reached_end"]
    assert s1.lockstep_timeouts == 0 and g1.stale_solves == 0
    assert m1["distance_m"] >= fit.model.length_m - 1e-6
    assert abs(m1["altitude_error_rms_m"] - core["altitude_error_rms_m"]) <= 0.01 * core["altitude_error_rms_m"]
    assert m1["steps"] == log.u.shape[0]
    applied = np.array([u for _t, _x, u in s1.ticks])
    # Same states, same solver: equal up to the solver's tolerance (the replay tolerance, 1e4 x
    # guidance.tolerance: replay_check.py); round-off in the states reaches u through the terminal cost.
    np.testing.assert_allclose(applied, log.u, rtol=0, atol=replay_tolerance_n(config.guidance))

    g2, s2, _m2 = fly_in_process()
    assert len(g1.commands) == len(g2.commands)
    for (t_a, u_a), (t_b, u_b) in zip(g1.commands, g2.commands):
        assert t_a == t_b and np.array_equal(u_a, u_b)


@pytest.mark.timeout(420)
def test_launcher_runs_mission_end_to_end(tmp_path):
    # The limits only catch a hang: about 20 s on an idle machine, 72 s measured beside two CPU-bound
    # processes; 300 s is a generous multiple of either.
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "tfnmpc_ros.app.launcher", "--domain-id", str(DOMAIN_ID), "--timeout", "300",
           "--waypoints=" + ",".join(repr(v) for v in SHORT_WAYPOINTS)]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=360, cwd=tmp_path)
    out = proc.stdout + proc.stderr
    print(f"\nlauncher mission took {time.monotonic() - t0:.1f} s")
    assert proc.returncode == 0, out[-4000:]
    for name in ("recorder", "terrain_server", "guidance", "sim"):
        assert f"[{name}]" in out
    assert "exit codes: recorder=0, terrain_server=0, guidance=0, sim=0" in out
    assert "metrics:" in out and "|h - h_r| RMS" in out, out[-4000:]
    line = next(ln for ln in out.splitlines() if "reached end of path" in ln)
    assert line.split()[-1] == "True"
    steps = int(next(ln for ln in out.splitlines() if "guidance steps" in ln).split()[-1])
    assert steps >= 100, out[-4000:]  # ~300 m at ~25 m/s
    # Every run leaves a finalised bag whose commands a fresh guidance reproduces exactly.
    from tfnmpc_ros.bag.replay_check import replay_check, replay_tolerance_n
    from tfnmpc_ros.bag.report import load_run

    bags = sorted((tmp_path / "bags").glob("mission_*.mcap"))
    assert len(bags) == 1, out[-4000:]
    assert "wrote " in out and "/tfnmpc/command: " in out  # the recorder's per-topic summary
    assert load_run(bags[0]).reached_end
    # the terrain_server's flyability verdict is recorded, for the model flown: flyable, after pending
    # (the pending status only if the recorder subscribed before the verdict replaced it: latched, depth 1)
    from tfnmpc_ros.bag.report import read_messages
    from tfnmpc_ros.nodes import convert as cv

    verdicts = [s for _t, s in read_messages(bags[0], [cv.FLYABILITY_TOPIC])[cv.FLYABILITY_TOPIC]]
    states = [cv.diagnostic_values(s)["verdict"] for s in verdicts]
    assert states[-1] == "flyable" and set(states[:-1]) <= {"pending"}, verdicts
    assert verdicts[-1].level == cv.OK and "path: FLYABLE" in verdicts[-1].message
    assert float(cv.diagnostic_values(verdicts[-1])["length_m"]) == pytest.approx(300.0, abs=1.0)
    result = replay_check(bags[0], params_files=[ROOT / "config" / "vehicle.yaml"])
    assert result.complete and result.num_commands >= steps
    assert result.max_abs_diff_n <= replay_tolerance_n()  # solver tolerance x 1e4, replay_check.py
    for name in ("fig2_terrain.png", "fig3_tracking.png", "fig4_inputs.png", "metrics.json"):
        assert (tmp_path / "out" / "mission" / name).exists()


def _start(cmd, env, cwd):
    """A launcher process whose output lines are collected by a thread (`lines`)."""
    import threading

    proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    proc.lines = []
    threading.Thread(target=lambda: proc.lines.extend(iter(proc.stdout.readline, "")), daemon=True).start()
    return proc


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_two_launches_at_once_never_share_a_domain(tmp_path):
    """Mission A flies the default path in real time on this test's domain (it holds the domain until it
    is stopped, however loaded the machine). Meanwhile a mission asking for that domain is refused, and
    mission B, started from the same $ROS_DOMAIN_ID, takes another one, says which and flies its own
    path to the end; then A is stopped. Each bag holds one guidance's commands: stamps strictly
    increasing (a second guidance on the domain would repeat them)."""
    import signal

    from tfnmpc_ros.bag.report import load_run

    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1", ROS_DOMAIN_ID=str(DOMAIN_ID))
    launcher = [sys.executable, "-m", "tfnmpc_ros.app.launcher", "--quiet"]
    short = ["--timeout", "200", "--waypoints=" + ",".join(repr(v) for v in SHORT_WAYPOINTS)]
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = _start([*launcher, "--mode", "realtime", "--timeout", "600", "--domain-id", str(DOMAIN_ID)], env,
               tmp_path / "a")
    b = None
    try:
        deadline = time.monotonic() + 120
        while not any("[guidance]" in line for line in a.lines) and a.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert a.poll() is None, "".join(a.lines)[-4000:]  # A's nodes run: it holds the domain
        refused = subprocess.run([*launcher, *short, "--domain-id", str(DOMAIN_ID), "--no-record"], env=env,
                                 cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert refused.returncode == 2, refused.stdout + refused.stderr
        assert f"ROS domain {DOMAIN_ID} is in use: another launcher holds it (pid {a.pid}: tfnmpc mission" in \
            refused.stderr, refused.stderr
        b = _start([*launcher, *short], env, tmp_path / "b")
        rc_b = b.wait(timeout=240)
        assert a.poll() is None, "".join(a.lines)[-4000:]  # still flying the 2.7 km path in real time
        a.send_signal(signal.SIGINT)
        rc_a = a.wait(timeout=60)
    finally:
        for p in (a, b):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    out_a, out_b = "".join(a.lines), "".join(b.lines)
    assert rc_b == 0 and rc_a == 130, f"A (rc {rc_a}):\n{out_a[-3000:]}\nB (rc {rc_b}):\n{out_b[-3000:]}"
    assert f"[mission] ROS domain {DOMAIN_ID} is in use (another launcher holds it (pid {a.pid}" in out_b, out_b[-3000:]
    assert "this run uses ROS_DOMAIN_ID=" in out_b
    steps = int(next(ln for ln in out_b.splitlines() if "guidance steps" in ln).split()[-1])
    assert steps >= 100
    for d in (tmp_path / "a", tmp_path / "b"):
        run = load_run(next((d / "bags").glob("mission_*.mcap")))
        assert len(run.u) >= 10 and run.commands_without_state == 0
        assert np.all(np.diff(run.stamps_ns) > 0), "two guidances on one domain"
