"""Shared helpers for the ROS tests: isolated rclpy contexts, spinning and waiting for matches.

Isolation: discovery is restricted to this host, logs go to a temp dir, and this test process uses
its own ROS domain (10..49, chosen from the pid) so concurrent test runs do not see each other.
Every test gets a fresh rclpy Context, shut down afterwards.
"""

from __future__ import annotations

import os
import tempfile
import time
from contextlib import contextmanager

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="tfnmpc_roslog_"))
DOMAIN_ID = 10 + os.getpid() % 40
os.environ["ROS_DOMAIN_ID"] = str(DOMAIN_ID)

# terrain_server parameters for tests that do not look at the flyability verdict: it costs seconds of
# CPU per new path shape, and in one process with a guidance it shares the whole-path solver's locks
# (core/guidance/optimum.py) with the guidance's own path plan.
NO_VERDICT = {"node.verdict": False}


@contextmanager
def ros_context(domain_id: int = DOMAIN_ID):
    """A fresh, initialised rclpy Context plus a SingleThreadedExecutor bound to it."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    executor = SingleThreadedExecutor(context=ctx)
    nodes = []
    try:
        yield ctx, executor, nodes
    finally:
        executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def add(executor, nodes, node):
    executor.add_node(node)
    nodes.append(node)
    return node


def spin_until(executor, predicate, timeout_s: float = 10.0, step_s: float = 0.01) -> bool:
    """Spin until predicate() is true or timeout (wall seconds). Returns predicate()."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=step_s)
    return bool(predicate())


def wait_for_subscribers(executor, publisher, count: int = 1, timeout_s: float = 10.0) -> None:
    assert spin_until(executor, lambda: publisher.get_subscription_count() >= count, timeout_s), \
        f"no subscriber matched {publisher.topic_name} within {timeout_s} s"


def wait_for_publishers(executor, subscription, count: int = 1, timeout_s: float = 10.0) -> None:
    assert spin_until(executor, lambda: subscription.get_publisher_count() >= count, timeout_s), \
        f"no publisher matched {subscription.topic_name} within {timeout_s} s"


def wait_for(predicate, timeout=10.0) -> bool:
    """Poll `predicate` (no spinning: for nodes spun elsewhere) until true or `timeout` s."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def isolate_ros(monkeypatch, tmp_path, domain_id) -> None:
    """This test's own DDS domain, loopback discovery, logs under tmp; children import the source tree."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "ros_log"))
    monkeypatch.setenv("PYTHONPATH", root + os.pathsep + os.environ.get("PYTHONPATH", ""))
