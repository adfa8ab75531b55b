"""The ROS domain a launched graph runs on (`tfnmpc mission`, `tfnmpc survey`): one where no other tfnmpc
graph is, so that two runs never hear each other's states and commands.

A domain is busy when
  - another launcher holds its lock: a file per domain in a directory every user of the machine shares
    (`lock_dir()`: <tmp>/tfnmpc-ros-domains, or $TFNMPC_DOMAIN_LOCK_DIR), locked with flock for the whole
    run and released by the kernel when the launcher ends, however it ends; the file names the holder;
  - or a discovery probe of PROBE_S on it finds a topic under /tfnmpc/: a graph started otherwise (nodes
    run by hand, ros2 launch, another host within the discovery range). A probe can only wait so long for
    discovery, so this part is best effort; the lock is exact for every launcher on the machine.

`--domain-id D` claims D or refuses (exit 2, naming the holder and the first free domain). Without it the
launcher starts from $ROS_DOMAIN_ID (0 when unset), takes the first free domain from there (0 .. 101,
the range ROS 2 supports on every platform) and says which when it is not the one it started from.
"""

from __future__ import annotations

import fcntl
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

MAX_DOMAIN = 101
PROBE_S = 1.0  # how long the discovery probe listens for another graph's topics (wall s)
TOPIC_PREFIX = "/tfnmpc/"


class DomainBusy(RuntimeError):
    """The domain asked for (--domain-id) has a tfnmpc graph on it, or no domain is free."""


def lock_dir() -> Path:
    return Path(os.environ.get("TFNMPC_DOMAIN_LOCK_DIR") or Path(tempfile.gettempdir()) / "tfnmpc-ros-domains")


@dataclass
class DomainClaim:
    """A domain held for a run: its id and the locked file (closing it releases the domain)."""

    domain_id: int
    fd: int | None
    note: str = ""  # said when the domain is not the one asked for

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def _lock(domain_id: int, label: str) -> int | None:
    """The locked file descriptor of the domain's lock, or None when another process holds it."""
    d = lock_dir()
    d.mkdir(parents=True, exist_ok=True)
    try:
        os.chmod(d, 0o1777)  # shared by every user, as the domains are; only the owner can do this
    except OSError:
        pass
    path = d / f"domain-{domain_id}.lock"
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except PermissionError:  # another user's file: a read-only descriptor locks as well
        fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()}: tfnmpc {label} ({' '.join(sys.argv[1:])[:200]})\n".encode())
    except OSError:
        pass  # read-only: the holder stays unnamed
    return fd


def holder(domain_id: int) -> str:
    """Who holds the domain's lock, as its file says ('' if unknown)."""
    try:
        return (lock_dir() / f"domain-{domain_id}.lock").read_text().strip()
    except OSError:
        return ""


def graph_topics(domain_id: int, wait_s: float = PROBE_S) -> list[str]:
    """Topics under /tfnmpc/ on the domain, found by discovery within `wait_s` (a bounded poll: absence
    cannot be waited for)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = rclpy.create_node("tfnmpc_domain_probe", context=ctx, start_parameter_services=False,
                                 enable_rosout=False)
        end = time.monotonic() + wait_s
        while True:
            found = sorted(n for n, _types in node.get_topic_names_and_types() if n.startswith(TOPIC_PREFIX))
            if found or time.monotonic() >= end:
                return found
            time.sleep(0.05)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _try(domain_id: int, label: str, probe_s: float) -> tuple[DomainClaim | None, str]:
    """(the claim, '') of a free domain, or (None, why it is busy)."""
    fd = _lock(domain_id, label)
    if fd is None:
        return None, f"another launcher holds it ({holder(domain_id) or 'unknown'})"
    topics = graph_topics(domain_id, probe_s) if probe_s > 0 else []
    if topics:
        os.close(fd)
        return None, f"a tfnmpc graph runs on it (topics {', '.join(topics[:3])}{', ...' if len(topics) > 3 else ''})"
    return DomainClaim(domain_id, fd), ""


def claim_domain(asked: int | None, label: str, probe_s: float = PROBE_S) -> DomainClaim:
    """The domain for a run (module docstring): `asked` (--domain-id) or refuse; else the first free one
    from $ROS_DOMAIN_ID. DomainBusy when none can be had."""
    if asked is not None:
        claim, why = _try(asked, label, probe_s)
        if claim is None:
            raise DomainBusy(f"ROS domain {asked} is in use: {why}; two graphs on one domain hear each other. "
                             "Give another --domain-id, or none to take a free one")
        return claim
    text = os.environ.get("ROS_DOMAIN_ID") or "0"
    if not text.strip().isdigit():
        raise DomainBusy(f"ROS_DOMAIN_ID={text!r} is not a domain id (0..{MAX_DOMAIN})")
    start = min(int(text), MAX_DOMAIN)
    busy = []
    for d in [*range(start, MAX_DOMAIN + 1), *range(0, start)]:
        claim, why = _try(d, label, probe_s)
        if claim is not None:
            if busy:
                claim.note = (f"ROS domain {start} is in use ({busy[0]}): this run uses ROS_DOMAIN_ID={d} "
                              f"(set it to see its topics)")
            return claim
        busy.append(why)
    raise DomainBusy(f"no free ROS domain in 0..{MAX_DOMAIN}: {busy[0]}")
