"""Parameter handling and the executable entry point shared by the tfnmpc_ros nodes.

Every node accepts all core sections (`vehicle.`, `guidance.`, `terrain.`, `sim.`, `aero.`,
`truth.`) and a `node.` section with its own settings (a frozen dataclass with SECTION = "node").
Every parameter is declared from its dataclass field (`core.params.param`): default, description, range,
and read-only unless the
node applies changes of it in flight (`dynamic`, validated by an on-set-parameters callback). So
`ros2 param list/describe` show all of them. Any unknown key, wrong type, out-of-range or inconsistent
value raises ConfigError naming the parameter; as an executable the node then logs it and exits with
code 2.
"""

from __future__ import annotations

import array
import contextlib
import dataclasses
import faulthandler
import os
import signal
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter

from ..core.params import SECTIONS, Config, ConfigError, closest_name, section_from_flat
from ..core.params.base import range_text

# Parameters rclpy declares by itself.
_ROS_KEYS = {"use_sim_time", "start_type_description_service"}
_ROS_PREFIXES = ("qos_overrides.",)

EXIT_CONFIG_ERROR = 2


def is_ros_parameter(name: str) -> bool:
    """A parameter rclpy declares by itself (not one of ours)."""
    return name in _ROS_KEYS or name.startswith(_ROS_PREFIXES)


def _plain(value: Any) -> Any:
    if isinstance(value, array.array):
        return list(value)
    return value


def node_parameters(node) -> tuple[dict[str, Any], dict[str, Any]]:
    """All parameters of `node` split into ({core key: value}, {node-section field: value})."""
    core, own = {}, {}
    for name, param in node.get_parameters_by_prefix("").items():
        if name in _ROS_KEYS or name.startswith(_ROS_PREFIXES):
            continue
        if param.type_ == Parameter.Type.NOT_SET:
            continue
        value = _plain(param.value)
        if name.startswith("node."):
            own[name[len("node."):]] = value
        else:
            core[name] = value
    return core, own


_PTYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
           float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
           tuple: ParameterType.PARAMETER_DOUBLE_ARRAY}


def parameter_specs(settings_cls) -> list[tuple[str, Any, dict]]:
    """(name, default, metadata) of every parameter a node with `settings_cls` has."""
    out = []
    for section, cls in [*SECTIONS.items(), (settings_cls.SECTION, settings_cls)]:
        for f in dataclasses.fields(cls):
            out.append((f"{section}.{f.name}", f.default, dict(f.metadata)))
    return out


def descriptor(name: str, default: Any, meta: dict, dynamic: bool) -> ParameterDescriptor:
    ptype = _PTYPES[type(default)]
    if isinstance(default, tuple) and default and all(isinstance(v, str) for v in default):
        ptype = ParameterType.PARAMETER_STRING_ARRAY
    d = ParameterDescriptor(name=name, type=ptype, description=meta.get("description", ""), read_only=not dynamic)
    lo, hi = meta.get("range", (None, None))
    if lo is not None and isinstance(default, float):
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    elif lo is not None and isinstance(default, int) and not isinstance(default, bool):
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    return d


def declare_node_parameters(node, settings_cls, dynamic: frozenset = frozenset()) -> None:
    """Declare every parameter with its default and descriptor; overrides (files, -p) win.

    `dynamic`: the names this node applies in flight (each must be marked dynamic in its dataclass);
    the rest are read-only. Unknown overrides, wrong types and out-of-range values raise ConfigError.
    """
    where = f"node {node.get_name()}"
    declared = set()
    for name, default, meta in parameter_specs(settings_cls):
        if name in dynamic and meta.get("read_only", True):
            raise AssertionError(f"{name} is not marked dynamic in its dataclass")
        value = list(default) if isinstance(default, tuple) else default
        try:
            node.declare_parameter(name, value, descriptor(name, default, meta, name in dynamic))
        except InvalidParameterTypeException:
            got = node._parameter_overrides.get(name)  # rclpy keeps the overrides here
            got = got.value if got is not None else "?"
            hint = " (write 5.0, not 5)" if isinstance(default, float) else ""
            raise ConfigError(f"{where}: {name} must be {type(default).__name__}{hint}, got "
                              f"{type(got).__name__} {got!r}") from None
        except InvalidParameterValueException:
            got = node._parameter_overrides.get(name)
            raise ConfigError(f"{where}: {name} = {got.value if got is not None else '?'!r} is outside its range "
                              f"{range_text(*meta['range'], meta.get('open', (False, False)))}") from None
        declared.add(name)
    for name in node._parameter_overrides:
        if name in declared or name in _ROS_KEYS or name.startswith(_ROS_PREFIXES):
            continue
        section = name.partition(".")[0]
        known = sorted(n for n, _d, _m in parameter_specs(settings_cls) if n.startswith(section + "."))
        hint = closest_name(name, [n for n, _d, _m in parameter_specs(settings_cls)])
        raise ConfigError(f"{where}: unknown parameter {name!r}" + (
            hint or (f" (known in {section}.*: {', '.join(known)})" if known else
                     f" (sections: {', '.join([*SECTIONS, 'node'])})")))


def add_dynamic_callback(node, settings_cls, apply) -> None:
    """On-set callback: a set of a dynamic parameter is validated by rebuilding the Config; `apply`
    (new Config, {name: value}) -> None or a reason string to reject; the reason is returned to the
    caller (`ros2 param set` prints it)."""

    def on_set(params) -> SetParametersResult:
        core, own = node_parameters(node)
        changed = {}
        for p in params:
            if p.name in _ROS_KEYS or p.name.startswith(_ROS_PREFIXES):
                continue
            if p.name.startswith("node."):
                own[p.name[len("node."):]] = _plain(p.value)
            else:
                core[p.name] = _plain(p.value)
            changed[p.name] = _plain(p.value)
        if not changed:
            return SetParametersResult(successful=True)
        try:
            config = Config.from_flat(core, where=f"node {node.get_name()}")
            section_from_flat(settings_cls, own, where=f"node {node.get_name()}")
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        reason = apply(config, changed)
        return SetParametersResult(successful=reason is None, reason=reason or "")

    node.add_on_set_parameters_callback(on_set)


def load_node_config(node, settings_cls) -> tuple[Config, Any]:
    """(Config, node settings) from the node's parameters; raises ConfigError naming the parameter."""
    core, own = node_parameters(node)
    where = f"node {node.get_name()}"
    config = Config.from_flat(core, where=where, base_dir=None)
    settings = section_from_flat(settings_cls, own, where=where)
    return config, settings


def overrides(values: dict[str, Any] | None) -> list[Parameter]:
    """{name: value} -> rclpy Parameters for in-process construction (tests, composition)."""
    return [Parameter(k, value=v) for k, v in (values or {}).items()]


def run_node(factory, name: str, argv=None) -> int:
    """Entry point: init rclpy from argv, build the node, spin a SingleThreadedExecutor.

    Exits 0 on SIGINT/SIGTERM or when the node sets `finished` (its `exit_code` is returned), 2 on a
    configuration error, 1 on an error a callback raised (logged with its traceback; one the shutdown
    follows within SHUTDOWN_GRACE_S is part of the stop). SIGUSR1 dumps every thread's stack to stderr
    (the launcher sends it to a node that ignores SIGINT, so the hang is in the log). Teardown is
    bounded: if destroying the node and the DDS participant takes longer than TEARDOWN_S (rarely seen
    on this middleware as peers vanish at the same time, inside rclpy's C++ with the GIL held), the
    stacks are dumped and the process exits with its result code anyway.
    """
    args = sys.argv if argv is None else argv
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    try:
        rclpy.init(args=args)
    except Exception as exc:  # e.g. an unparsable params file: rcl raises RCLError
        print(f"{name}: cannot initialise ROS: {exc}", file=sys.stderr)
        return EXIT_CONFIG_ERROR
    handles: dict[str, Any] = {}
    code = _spin(factory, name, handles)
    bounded_teardown(handles.get("executor"), handles.get("node"), code)
    return code


def _spin(factory, name: str, handles: dict) -> int:
    """Build and spin the node until shutdown or `finished`; returns the exit code."""
    logger = rclpy.logging.get_logger(name)
    try:
        try:
            node = handles["node"] = factory()
        except (ConfigError, ValueError, OSError) as exc:
            logger.error(f"start-up failed: {exc}")
            return EXIT_CONFIG_ERROR
        executor = handles["executor"] = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not getattr(node, "finished", False):
            executor.spin_once(timeout_sec=0.1)
        if getattr(node, "finished", False):
            # Reliable samples still unacknowledged die with the process: deliver the final state first.
            for pub in list(node.publishers):
                pub.wait_for_all_acked(Duration(seconds=2.0))
            return int(getattr(node, "exit_code", 0))
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except Exception as exc:  # noqa: BLE001
        if _shutting_down(SHUTDOWN_GRACE_S):
            return 0  # a callback was mid-call when SIGINT shut the context down: a clean stop
        logger.error(f"failed: {type(exc).__name__}: {exc}\n{traceback.format_exc()}")
        return 1


SHUTDOWN_GRACE_S = 0.5


def _shutting_down(grace_s: float) -> bool:
    """Whether the context is shut down now or within `grace_s`.

    rclpy shuts the context down on SIGINT from a thread of its own, after it has woken the executor: a
    callback can fail on the half-torn-down middleware (a take whose message no longer converts) while
    `rclpy.ok()` still holds. An error followed within the grace by the shutdown is part of the stop; a
    real failure exits 1 after the grace.
    """
    deadline = time.monotonic() + grace_s
    try:
        while rclpy.ok():
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)
    except KeyboardInterrupt:  # rclpy passes SIGINT on to Python's handler too
        pass
    return True


TEARDOWN_S = 3.0


class _ExitTimer:
    """After `seconds`, `_exit(code)` from a thread of the C library's own: no Python, no GIL.

    A DDS teardown that hangs does so inside rclpy's C++ with the GIL held, where no Python
    watchdog thread can run. A POSIX timer whose notification calls `_exit` directly (its argument
    travels as the timer's value) needs neither. Where the C library offers no such timer, a Python
    thread is the fallback (it covers hangs that release the GIL).
    """

    def __init__(self, seconds: float, code: int):
        self._timer = None
        self._done = threading.Event()
        try:
            self._timer = self._posix_timer(seconds, code)
        except (OSError, AttributeError):
            threading.Thread(target=self._fallback, args=(seconds, code), daemon=True).start()

    @staticmethod
    def _posix_timer(seconds: float, code: int):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)

        class SigEvent(ctypes.Structure):  # struct sigevent, SIGEV_THREAD member
            _fields_ = [("value", ctypes.c_void_p), ("signo", ctypes.c_int), ("notify", ctypes.c_int),
                        ("function", ctypes.c_void_p), ("attribute", ctypes.c_void_p),
                        ("pad", ctypes.c_int * 8)]

        class TimeSpec(ctypes.Structure):
            _fields_ = [("sec", ctypes.c_long), ("nsec", ctypes.c_long)]

        class ITimerSpec(ctypes.Structure):
            _fields_ = [("interval", TimeSpec), ("value", TimeSpec)]

        sigev_thread, clock_monotonic = 2, 1
        ev = SigEvent(value=code & 0xFF, notify=sigev_thread,
                      function=ctypes.cast(libc._exit, ctypes.c_void_p).value)
        timer = ctypes.c_void_p()
        if libc.timer_create(clock_monotonic, ctypes.byref(ev), ctypes.byref(timer)) != 0:
            raise OSError(ctypes.get_errno(), "timer_create")
        whole = int(seconds)
        spec = ITimerSpec(value=TimeSpec(whole, int((seconds - whole) * 1e9)))
        if libc.timer_settime(timer, 0, ctypes.byref(spec), None) != 0:
            libc.timer_delete(timer)
            raise OSError(ctypes.get_errno(), "timer_settime")
        return libc, timer

    def _fallback(self, seconds: float, code: int) -> None:
        if not self._done.wait(seconds):
            os._exit(code)

    def cancel(self) -> None:
        self._done.set()
        if self._timer is not None:
            libc, timer = self._timer
            libc.timer_delete(timer)


@contextlib.contextmanager
def exit_if_stuck(code: int, seconds: float = TEARDOWN_S):
    """Past `seconds` inside the block, dump every stack and exit the process with `code`.

    The dump starts with faulthandler's "Timeout (0:00:03)!" (its timer is GIL-free as well); the stack
    under it names the hang, and the exit follows 0.3 s later."""
    faulthandler.dump_traceback_later(seconds, exit=False)
    stop = _ExitTimer(seconds + 0.3, code)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
        stop.cancel()


def bounded_teardown(executor, node, code: int) -> None:
    """Destroy the node and shut rclpy down, within exit_if_stuck(code)."""
    with exit_if_stuck(code):
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def package_root() -> Path:
    """Directory containing the tfnmpc_ros package (for child processes' PYTHONPATH)."""
    return Path(__file__).resolve().parents[2]
