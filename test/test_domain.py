"""The launcher's ROS domain (app/domain.py): a domain another launcher holds, or where a tfnmpc graph is
heard, is refused when asked for and skipped otherwise (test_system.py flies two launches at once)."""

import subprocess
import sys
from pathlib import Path

import pytest
from nav_msgs.msg import Odometry
from ros_helpers import DOMAIN_ID, ros_context

from tfnmpc_ros.app.domain import DomainBusy, claim_domain, graph_topics

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def own_locks(tmp_path, monkeypatch):
    monkeypatch.setenv("TFNMPC_DOMAIN_LOCK_DIR", str(tmp_path / "locks"))


def test_a_held_domain_is_refused_when_asked_for_and_skipped_otherwise(monkeypatch):
    first = claim_domain(7, "mission", probe_s=0)
    try:
        with pytest.raises(DomainBusy, match=r"ROS domain 7 is in use: another launcher holds it \(pid \d+: "
                                             r"tfnmpc mission"):
            claim_domain(7, "survey", probe_s=0)
        monkeypatch.setenv("ROS_DOMAIN_ID", "7")
        second = claim_domain(None, "survey", probe_s=0)
        assert second.domain_id == 8 and "ROS domain 7 is in use" in second.note
        assert "this run uses ROS_DOMAIN_ID=8" in second.note
        second.release()
    finally:
        first.release()
    again = claim_domain(7, "mission", probe_s=0)  # released: free again
    assert again.domain_id == 7 and again.note == ""
    again.release()


def test_a_domain_held_by_another_process_is_busy_until_it_ends(tmp_path):
    code = ("import sys; from tfnmpc_ros.app.domain import claim_domain; "
            "c = claim_domain(9, 'mission', probe_s=0); print('held', flush=True); sys.stdin.read()")
    holder = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(DomainBusy, match=rf"pid {holder.pid}: tfnmpc mission"):
            claim_domain(9, "mission", probe_s=0)
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
    claim_domain(9, "mission", probe_s=0).release()  # the kernel let go of it with the process


def test_a_graph_started_without_the_launcher_is_heard_by_the_probe():
    with ros_context() as (ctx, _ex, nodes):
        import rclpy

        node = rclpy.create_node("hand_started_sim", context=ctx)
        nodes.append(node)
        node.create_publisher(Odometry, "/tfnmpc/state", 10)
        assert "/tfnmpc/state" in graph_topics(DOMAIN_ID, wait_s=20.0)  # returns as soon as it is heard
        with pytest.raises(DomainBusy, match=r"a tfnmpc graph runs on it \(topics .*/tfnmpc/state"):
            claim_domain(DOMAIN_ID, "mission", probe_s=20.0)
