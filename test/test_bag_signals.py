"""Recorder processes stopped by SIGINT, SIGTERM and SIGKILL while our traffic flows.

Three `python -m tfnmpc_ros.bag.recorder` processes run at once (one per signal) against one
publishing process at our rates. SIGINT/SIGTERM must leave a complete, indexed file with every
message published (0 lost across processes on loopback); SIGKILL must leave a file that
recover.py turns into a valid bag missing at most the last ~1 s.
"""

import bisect
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from mcap.reader import make_reader
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile
from ros_helpers import isolate_ros, wait_for
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from tfnmpc_ros.bag.reader import has_summary
from tfnmpc_ros.bag.recover import recover

ROOT = Path(__file__).resolve().parents[1]
DOMAIN_ID = str(60 + (os.getpid() % 10) * 3 + 1)  # see test_bag_roundtrip.py
PREFIX = f"/bagsig{os.getpid()}"
PUBLISH_S = 3.0
KILL_AT_S = 2.0
# Topic -> (type, period s). The SIGKILL recorder gets its own copies of the busiest topics, so
# that waiting for acknowledgements on the others is not held up by a dead reader.
MAIN = {"/tfnmpc/state": (Odometry, 0.02), "/tfnmpc/command": (Float64MultiArray, 0.1),
        "/tfnmpc/thrust": (Float64MultiArray, 0.1), "/clock": (Clock, 0.001)}
KILLED = {"/kill/tfnmpc/state": (Odometry, 0.02), "/kill/clock": (Clock, 0.001)}
LATCHED = "/tfnmpc/terrain_model"
# Messages of each killed topic published more than 1 s before the kill (the ones recovery must keep):
# the schedule's count at KILL_AT_S - 1 s, 0.9 of it; the kill waits for them however slow the publisher.
MIN_OLD = {t: int(0.9 * (KILL_AT_S - 1.0) / p) for t, (_, p) in KILLED.items()}


@pytest.fixture(autouse=True)
def ros_env(tmp_path, monkeypatch):
    isolate_ros(monkeypatch, tmp_path, DOMAIN_ID)


def make(cls, seq):
    """Messages identified by seq: Clock.sec / Odometry stamp.sec / Float64MultiArray.data[0]."""
    msg = cls()
    if cls is Clock:
        msg.clock.sec = seq
    elif cls is Odometry:
        msg.header.stamp.sec = seq
        msg.pose.pose.position.x = 0.5 * seq
    else:
        msg.data = [float(seq), 1.0, 2.0]
    return msg


def seq_of(msg):
    if hasattr(msg, "clock"):
        return msg.clock.sec
    if hasattr(msg, "header"):
        return msg.header.stamp.sec
    return int(msg.data[0])


def start_recorder(path, topics):
    cmd = [sys.executable, "-m", "tfnmpc_ros.bag.recorder", "--ros-args",
           "-p", f"output:={path}", "-p", f"topics:=[{', '.join(topics)}]",
           "-p", "poll_period_s:=0.1"]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def read_seqs(path):
    """{topic: sequence numbers} of the test's own topics (the recorder also records /parameter_events)."""
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([Path(path)]) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic == "/parameter_events":
                continue
            out.setdefault(conn.topic, []).append(seq_of(reader.deserialize(raw, conn.msgtype)))
    return out


def publish_and_kill(pubs, victim):
    """Publish every topic on its absolute schedule for PUBLISH_S; SIGKILL `victim` part way through.
    Returns (sent {topic: [(seq, wall ns)]}, total {topic: count}, the kill's wall ns)."""
    # Absolute schedule per topic; SIGKILL one recorder part way through, once the schedule is past
    # KILL_AT_S and enough of each killed topic was published more than 1 s before: on a loaded machine
    # the publisher falls behind its schedule, and what the kill is judged on must exist by then.
    periods = {**MAIN, **KILLED}
    sent = {t: [] for t in periods}  # (seq, wall ns at publish)
    sent_ns = {t: [] for t in periods}  # the wall ns alone, in order (bisect)
    total = {t: round(PUBLISH_S / p) for t, (_, p) in periods.items()}
    start = time.monotonic()
    kill_ns = None

    def kill_due(due):
        old = time.time_ns() - 1_000_000_000
        return kill_ns is None and due - start >= KILL_AT_S and all(
            bisect.bisect_left(sent_ns[t], old) >= MIN_OLD[t] for t in KILLED)

    while True:
        pending = [t for t in periods if len(sent[t]) < total[t]]
        if not pending:
            break
        topic = min(pending, key=lambda t: len(sent[t]) * periods[t][1])
        due = start + len(sent[topic]) * periods[topic][1]
        if kill_due(due):
            kill_ns = time.time_ns()
            victim.kill()
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        seq = len(sent[topic])
        pubs[topic].publish(make(periods[topic][0], seq))
        sent[topic].append((seq, time.time_ns()))
        sent_ns[topic].append(sent[topic][-1][1])
    while kill_ns is None:  # the publisher was so slow that the schedule ended first
        if kill_due(start + PUBLISH_S):
            kill_ns = time.time_ns()
            victim.kill()
        time.sleep(0.01)
    return sent, total, kill_ns


def _check_finalised(procs, outputs, paths, total) -> None:
    """SIGINT and SIGTERM: exit 0, counts printed, complete summary, every message recorded."""
    expected = {PREFIX + t: total[t] for t in MAIN}
    expected[PREFIX + LATCHED] = 1
    for name in ("int", "term"):
        assert procs[name].returncode == 0, outputs[name]
        printed = dict((m.group(1), int(m.group(2)))
                       for m in re.finditer(r"^  (\S+): (\d+)$", outputs[name], re.M))
        assert printed == expected, outputs[name]
        with open(paths[name], "rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.chunk_indexes
        by_topic = {summary.channels[cid].topic: n
                    for cid, n in summary.statistics.channel_message_counts.items()}
        assert by_topic == expected
        assert summary.statistics.message_count == sum(expected.values())
        seqs = read_seqs(paths[name])
        for t in MAIN:
            assert seqs[PREFIX + t] == list(range(total[t])), (name, t)
        assert seqs[PREFIX + LATCHED] == [42]


def _check_recovered(tmp_path, proc, path, sent, kill_ns) -> None:
    """SIGKILL: no footer; recovery keeps everything published more than 1 s before the kill."""
    assert proc.returncode == -signal.SIGKILL
    assert path.stat().st_size > 0 and not has_summary(path)
    fixed = tmp_path / "kill_recovered.mcap"
    report = recover(path, fixed)
    assert not report.had_footer and has_summary(fixed)
    seqs = read_seqs(fixed)
    for t in KILLED:
        got = seqs.get(PREFIX + t, [])
        old_enough = [s for s, ns in sent[t] if ns < kill_ns - 1_000_000_000]
        after_kill = {s for s, ns in sent[t] if ns > kill_ns}
        assert len(old_enough) >= MIN_OLD[t]  # the kill waited for them (kill_due)
        assert got[:len(old_enough)] == old_enough, t  # nothing older than 1 s lost
        assert got == sorted(got) and not after_kill & set(got)
        sent_ns = dict(sent[t])
        before_kill = [ns for _, ns in sent[t] if ns <= kill_ns]
        lost_s = (before_kill[-1] - sent_ns[got[-1]]) * 1e-9
        print(f"SIGKILL {t}: {len(got)} recovered, last {lost_s:.3f} s before the kill lost")
        assert lost_s <= 1.0


def test_sigint_sigterm_finalise_and_sigkill_is_recoverable(tmp_path):
    main_topics = [PREFIX + t for t in list(MAIN) + [LATCHED]]
    kill_topics = [PREFIX + t for t in KILLED]
    paths = {name: tmp_path / f"{name}.mcap" for name in ("int", "term", "kill")}
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    procs = {}
    node = None
    try:
        node = rclpy.create_node("signals_pub", context=ctx)
        # Deep queues: this test is about finalisation, not about a loaded CPU overrunning depth 10.
        pubs = {t: node.create_publisher(cls, PREFIX + t, 1000)
                for t, (cls, _) in {**MAIN, **KILLED}.items()}
        latched = node.create_publisher(
            Float64MultiArray, PREFIX + LATCHED,
            QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        latched.publish(make(Float64MultiArray, 42))  # before any recorder exists

        procs["int"] = start_recorder(paths["int"], main_topics)
        procs["term"] = start_recorder(paths["term"], main_topics)
        procs["kill"] = start_recorder(paths["kill"], kill_topics)
        for t, pub in pubs.items():
            want = 1 if t in KILLED else 2
            # three recorder processes start at once: matching can take tens of seconds on a loaded machine
            assert wait_for(lambda: pub.get_subscription_count() >= want, timeout=60.0), t
        assert wait_for(lambda: latched.get_subscription_count() >= 2)

        sent, total, kill_ns = publish_and_kill(pubs, procs["kill"])
        for t in MAIN:
            assert pubs[t].wait_for_all_acked(Duration(seconds=10)), t

        procs["int"].send_signal(signal.SIGINT)
        procs["term"].send_signal(signal.SIGTERM)
        outputs = {}
        for name in ("int", "term", "kill"):
            outputs[name], _ = procs[name].communicate(timeout=30)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.communicate(timeout=10)
        if node is not None:
            node.destroy_node()
        rclpy.shutdown(context=ctx)

    _check_finalised(procs, outputs, paths, total)
    _check_recovered(tmp_path, procs["kill"], paths["kill"], sent, kill_ns)
