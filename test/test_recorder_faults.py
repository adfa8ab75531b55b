"""Recorder faults: an unwritable output is a one-line error (exit 2); a write error in flight (full
disk) stops the recording with a clear error while the other nodes keep flying; 0 messages lost on
loopback at 10x our normal rates (recorder in its own process)."""

import errno
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from ros_helpers import NO_VERDICT, add, isolate_ros, ros_context, spin_until, wait_for
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray
from test_bag_signals import make, read_seqs, start_recorder

ROOT = Path(__file__).resolve().parents[1]
DOMAIN_ID = str(60 + (os.getpid() % 10) * 3 + 2)  # next to test_bag_signals.py's
PREFIX = f"/recfault{os.getpid()}"
pytestmark = pytest.mark.timeout(180)


@pytest.fixture
def ros_env(tmp_path, monkeypatch):
    isolate_ros(monkeypatch, tmp_path, DOMAIN_ID)


@pytest.mark.parametrize("output", ["/proc/tfnmpc_bags", "/proc/tfnmpc.mcap"])
def test_unwritable_output_is_a_one_line_error(ros_env, output):
    proc = subprocess.run([sys.executable, "-m", "tfnmpc_ros.bag.recorder", "--ros-args", "-p",
                           f"output:={output}"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    err = [ln for ln in proc.stderr.splitlines() if ln.startswith("recorder:")]
    assert len(err) == 1 and "cannot write /proc/tfnmpc" in err[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_full_disk_in_flight_stops_recording_and_the_others_keep_flying(tmp_path):
    from test_system import SHORT_WAYPOINTS

    from tfnmpc_ros.bag.recorder import Recorder
    from tfnmpc_ros.bag.recover import recover
    from tfnmpc_ros.nodes.guidance import Guidance
    from tfnmpc_ros.nodes.sim import Sim
    from tfnmpc_ros.nodes.terrain_server import TerrainServer

    bag = tmp_path / "full.mcap"
    common = {"terrain.waypoints": SHORT_WAYPOINTS}
    st = {"use_sim_time": True}
    with ros_context() as (ctx, ex, nodes):
        recorder = add(ex, nodes, Recorder(context=ctx, output=str(bag)))
        add(ex, nodes, TerrainServer(context=ctx, parameters={**common, **NO_VERDICT}))
        guidance = add(ex, nodes, Guidance(context=ctx, parameters={**common, **st}))
        sim = add(ex, nodes, Sim(context=ctx, parameters={**common, **st, "node.mode": "accelerated",
                                                         "node.start_subscribers": 2}))
        assert spin_until(ex, lambda: sim.started and sim._t_ns() > 3_000_000_000, 60)
        real_write = recorder._writer.write

        def full(*args, **kwargs):  # what the writer sees from a full disk
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        recorder._writer.write = full
        assert spin_until(ex, lambda: recorder.write_error is not None, 10)
        before = guidance.commands_published
        assert spin_until(ex, lambda: sim.finished, 90)
        recorder._writer.write = real_write
        recorder.close()
    assert "No space left on device" in recorder.write_error and str(bag) in recorder.write_error
    assert recorder.dropped > 0
    assert sim.reached_end and sim.lockstep_timeouts == 0          # the flight went on
    assert guidance.commands_published > before + 50
    fixed = tmp_path / "fixed.mcap"
    recover(bag, fixed)
    assert read_seqs(fixed)                                        # what was written stays readable


# 10x the realtime mission's rates (state 50 Hz, command / thrust 10 Hz) and 1 kHz /clock (the
# accelerated rate), for TEN_X_S seconds.
TEN_X = {"/tfnmpc/state": (Odometry, 0.002), "/tfnmpc/command": (Float64MultiArray, 0.01),
         "/tfnmpc/thrust": (Float64MultiArray, 0.01), "/diagnostics_x": (Float64MultiArray, 0.01),
         "/clock": (Clock, 0.001)}
TEN_X_S = 5.0


@pytest.mark.slow
def test_zero_messages_lost_at_ten_times_our_rates(ros_env, tmp_path):
    path = tmp_path / "tenx.mcap"
    topics = [PREFIX + t for t in TEN_X]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    proc = None
    node = None
    try:
        node = rclpy.create_node("tenx_pub", context=ctx)
        pubs = {t: node.create_publisher(cls, PREFIX + t, 1000) for t, (cls, _) in TEN_X.items()}
        proc = start_recorder(path, topics)
        for t, pub in pubs.items():
            assert wait_for(lambda: pub.get_subscription_count() >= 1, 30), t
        total = {t: round(TEN_X_S / p) for t, (_, p) in TEN_X.items()}
        sent = {t: 0 for t in TEN_X}
        start = time.monotonic()
        while True:
            pending = [t for t in TEN_X if sent[t] < total[t]]
            if not pending:
                break
            topic = min(pending, key=lambda t: sent[t] * TEN_X[t][1])
            delay = start + sent[topic] * TEN_X[topic][1] - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            pubs[topic].publish(make(TEN_X[topic][0], sent[topic]))
            sent[topic] += 1
        wall = time.monotonic() - start
        for t, pub in pubs.items():
            assert pub.wait_for_all_acked(Duration(seconds=30)), t
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
        if node is not None:
            node.destroy_node()
        rclpy.shutdown(context=ctx)
    assert proc.returncode == 0, out
    printed = dict((m.group(1), int(m.group(2))) for m in re.finditer(r"^  (\S+): (\d+)$", out, re.M))
    assert printed == {PREFIX + t: total[t] for t in TEN_X}, out
    seqs = read_seqs(path)
    lost = {t: total[t] - len(seqs.get(PREFIX + t, [])) for t in TEN_X}
    rate = sum(total.values()) / wall
    print(f"\n10x rates: {sum(total.values())} messages in {wall:.1f} s ({rate:.0f} msg/s), lost {lost}")
    for t in TEN_X:
        assert seqs[PREFIX + t] == list(range(total[t])), t
