"""Write a bench's measured tables into a doc, between markers, with the command, date and machine.

A doc holds one block per table:

    <!-- bench:NAME:begin -->
    ...replaced by every run of the bench that writes NAME...
    <!-- bench:NAME:end -->

Above the table the block states the command that wrote it (as run from the repository root), the
date, the machine (`platform.node()`, the CPU model from /proc/cpuinfo, the core count), the load
average when the bench started and how long it ran, so a reader knows where the numbers come from.
"""

from __future__ import annotations

import datetime
import os
import platform
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_START = time.perf_counter()
_LOAD_AT_START = os.getloadavg() if hasattr(os, "getloadavg") else None


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (else what platform knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> str:
    return f"`{platform.node()}` ({cpu_model()}, {os.cpu_count()} cores)"


def command(argv=None) -> str:
    """The bench's command line, relative to the repository root, run by the project's venv."""
    argv = list(sys.argv if argv is None else argv)
    script = Path(argv[0]).resolve()
    try:
        script = script.relative_to(ROOT)
    except ValueError:
        pass
    return shlex.join([".venv/bin/python", str(script), *argv[1:]])


def header(runtime_s: float | None = None) -> str:
    runtime_s = time.perf_counter() - _START if runtime_s is None else runtime_s
    load = f", load average {_LOAD_AT_START[0]:.1f} at the start" if _LOAD_AT_START else ""
    return (f"Written by `{command()}` on {datetime.date.today().isoformat()}, machine {machine()}{load}; "
            f"the bench ran {runtime_s / 60:.1f} min.")


def replace_block(text: str, name: str, body: str, where: str = "the doc") -> str:
    """`text` with the block NAME replaced by `body` (a ValueError naming the marker if it is missing)."""
    begin, end = f"<!-- bench:{name}:begin -->", f"<!-- bench:{name}:end -->"
    i, j = text.find(begin), text.find(end)
    if i < 0 or j < i:
        raise ValueError(f"{where}: no '{begin}' ... '{end}' markers for the table")
    return text[:i + len(begin)] + "\n" + body.rstrip("\n") + "\n" + text[j:]


def write_markdown(doc, tables: dict[str, str], runtime_s: float | None = None) -> None:
    """Replace each block NAME of `doc` by the header and its table; print what was written."""
    path = Path(doc)
    text = path.read_text()
    head = header(runtime_s)
    for name, table in tables.items():
        text = replace_block(text, name, head + "\n\n" + table.strip("\n") + "\n", str(path))
    path.write_text(text)
    print(f"wrote {', '.join(tables)} into {path}")
