#!/usr/bin/env python3
"""Run every command of README.md in a fresh clone and report pass / fail per command.

Convention: runnable commands are the lines of ```bash blocks in README.md. One command per line; a line
ending in a backslash continues on the next; blank lines and lines starting with # are skipped; a
trailing `# comment` is bash's own. Other fenced blocks (```text, ```yaml, plain ```) are not run, so a
synopsis with placeholders (`tfnmpc report BAG [--out DIR]`) belongs in one of those.

  python3 scripts/check_readme_commands.py [--readme FILE] [--timeout S] [--skip REGEX]... [--keep]

Steps:
  1. `git clone` this repository and check out its HEAD (committed work only) in a temp dir.
  2. `bash scripts/tfnmpc.sh tfnmpc --help` there once: a fresh .venv with the clone installed into it.
     With TFNMPC_VENV=DIR (an existing venv, for speed) the clone's .venv is a symlink to DIR instead,
     and DIR keeps the editable install of its own tree (scripts/tfnmpc.sh does not re-point it).
  3. The commands, in the clone's root. The lines of one block run one after the other in one bash
     shell, so `cd`, `export` and `&` background jobs carry to the block's later lines; each line has
     its own timeout. When a block ends, its shell and everything started in it (its process group)
     are ended. Environment: the user's, less PYTHONPATH and ROS / AMENT / TFNMPC / DASK variables, with
     the venv's bin first on PATH (as after `source .venv/bin/activate`), HOME a temp dir (the cache
     stays the user's: compiled solvers, pip), ROS discovery on localhost in a domain of its own.
  4. One line per command (PASS / FAIL, exit code, seconds, README line), the tail of each failed
     command's output, and `N passed, M failed`. Exit 0 if every command exited 0, 1 if any failed (a
     timeout or a line not reached counts as failed), 2 if the clone or the setup failed. Lines matching
     a --skip regex are listed as skipped and not run.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SETUP_TIMEOUT_S = 1800.0  # a fresh venv: about 6.5 min measured on 2 loaded cores
KEEP_ENV_OUT = ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "LD_LIBRARY_PATH", "CMAKE_PREFIX_PATH",
                "COLCON_PREFIX_PATH", "MPLBACKEND")
PREFIXES_OUT = ("ROS_", "_ROS_", "AMENT_", "TFNMPC_", "DASK_", "RMW_")


@dataclass
class Command:
    line: int  # README line of its first line
    text: str  # as bash gets it (continuations kept)
    block: int
    rc: int | None = None
    status: str = "not run"
    seconds: float = 0.0
    log: Path | None = None


def parse_commands(text: str) -> list[Command]:
    """The commands of the ```bash blocks of a README (module docstring: the convention)."""
    out: list[Command] = []
    block, in_block, pending, start = 0, False, None, 0
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not in_block:
            if re.fullmatch(r"```bash", line):
                in_block, block = True, block + 1
            continue
        if line.startswith("```"):
            if pending is not None:  # a continuation cut off by the fence: run what there is
                out.append(Command(start, pending.rstrip("\\").rstrip(), block))
            in_block, pending = False, None
            continue
        if pending is None:
            if not line or line.startswith("#"):
                continue
            pending, start = line, n
        else:
            pending += "\n" + line
        if not line.endswith("\\"):
            out.append(Command(start, pending, block))
            pending = None
    return out


def command_env(clone: Path, home: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in KEEP_ENV_OUT and not k.startswith(PREFIXES_OUT)}
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    venv = clone / ".venv"
    env.update(HOME=str(home), XDG_CACHE_HOME=cache, VIRTUAL_ENV=str(venv),
               PATH=f"{venv / 'bin'}{os.pathsep}{os.environ.get('PATH', '/usr/bin:/bin')}",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(50 + os.getpid() % 50),
               ROS_LOG_DIR=str(home / "ros_log"))
    return env


def end_group(proc: subprocess.Popen) -> None:
    """SIGTERM to a block's process group (its shell is the leader), SIGKILL to what is left after 10 s."""
    for sig, wait_s in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            proc.poll()  # reap the shell: a zombie still counts as a member of the group
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.2)


def block_script(cmds: list[Command], status: Path, logs: Path) -> str:
    lines = []
    for i, c in enumerate(cmds):
        c.log = logs / f"line{c.line}.log"
        lines += [f"printf 'start %d\\n' {i} >> {shlex.quote(str(status))}",
                  f"{{ eval {shlex.quote(c.text)}\n}} < /dev/null > {shlex.quote(str(c.log))} 2>&1",
                  f"printf 'end %d %d\\n' {i} $? >> {shlex.quote(str(status))}"]
    return "\n".join(lines) + "\n"


def run_block(cmds: list[Command], clone: Path, env: dict, work: Path, timeout_s: float) -> None:
    """Run one block's commands in one bash shell (module docstring, step 3); fills in their results."""
    b = cmds[0].block
    status, script = work / f"block{b}.status", work / f"block{b}.sh"
    status.write_text("")
    script.write_text(block_script(cmds, status, work))
    with open(work / f"block{b}.out", "w") as out:
        proc = subprocess.Popen(["bash", "--noprofile", "--norc", str(script)], cwd=clone, env=env,
                                stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
    current, t0, timed_out, seen = None, 0.0, False, 0
    try:
        while True:
            done = proc.poll() is not None
            lines = status.read_text().split("\n")[:-1]  # whole lines only
            for parts in (line.split() for line in lines[seen:]):
                c = cmds[int(parts[1])]
                if parts[0] == "start":
                    current, t0, c.status = int(parts[1]), time.monotonic(), "running"
                else:
                    c.rc, c.seconds = int(parts[2]), time.monotonic() - t0
                    c.status = "PASS" if c.rc == 0 else "FAIL"
            seen = len(lines)
            if done:
                break
            if current is not None and cmds[current].status == "running" and time.monotonic() - t0 > timeout_s:
                timed_out, cmds[current].seconds = True, time.monotonic() - t0
                break
            time.sleep(0.2)
    finally:
        end_group(proc)
        proc.wait()
    for c in cmds:
        if c.status == "running":  # timed out, or the shell exited in it (`exit N`)
            c.seconds = c.seconds or time.monotonic() - t0
            c.rc = 124 if timed_out else proc.returncode
            c.status = f"FAIL timeout after {timeout_s:g} s" if timed_out else "FAIL shell exited"
        elif c.status == "not run":
            c.status = "FAIL not reached (an earlier line of its block ended the block)"


def clone_head(repo: Path, dest: Path) -> str:
    sha = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], check=True, capture_output=True,
                         text=True).stdout.strip()
    subprocess.run(["git", "clone", "-q", "--no-checkout", str(repo), str(dest)], check=True)
    subprocess.run(["git", "-C", str(dest), "fetch", "-q", str(repo), "HEAD"], check=True)  # a detached HEAD too
    subprocess.run(["git", "-C", str(dest), "checkout", "-q", "--detach", sha], check=True)
    dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    if dirty:
        print(f"note: {repo} has uncommitted changes; the clone has HEAD {sha[:10]} only", flush=True)
    return sha


def setup(clone: Path, home: Path) -> tuple[int, float, str]:
    """Step 2: the venv of the clone. Returns (exit code, seconds, output tail)."""
    env = command_env(clone, home)
    shared = os.environ.get("TFNMPC_VENV")
    if shared:
        venv = Path(shared).resolve()
        if not (venv / "bin" / "python").exists():
            return 2, 0.0, f"TFNMPC_VENV={shared}: no venv there (leave it unset for a fresh venv in the clone)"
        (clone / ".venv").symlink_to(venv)
    t0 = time.monotonic()
    proc = subprocess.run(["bash", "scripts/tfnmpc.sh", "tfnmpc", "--help"], cwd=clone, env=env,
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=SETUP_TIMEOUT_S)
    return proc.returncode, time.monotonic() - t0, (proc.stdout + proc.stderr)[-3000:]


def tail(path: Path | None, n: int = 15) -> str:
    if path is None or not path.exists():
        return ""
    lines = path.read_text(errors="replace").splitlines()[-n:]
    return "\n".join("      | " + line for line in lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--readme", type=Path, help="read the commands from this file (default: the clone's README.md)")
    ap.add_argument("--timeout", type=float, default=1800.0,
                    help="seconds per command (default 1800: the truth table takes 12-13 min on 2 shared cores)")
    ap.add_argument("--skip", action="append", default=[], metavar="REGEX",
                    help="do not run commands matching REGEX (re.search); listed as skipped")
    ap.add_argument("--keep", action="store_true", help="keep the clone and the logs (their folder is printed)")
    args = ap.parse_args(argv)
    t_start = time.monotonic()
    work = Path(tempfile.mkdtemp(prefix="tfnmpc_readme_"))
    clone, home, logs = work / "clone", work / "home", work / "logs"
    home.mkdir()
    logs.mkdir()
    try:
        sha = clone_head(REPO, clone)
        readme = args.readme.resolve() if args.readme else clone / "README.md"
        cmds = parse_commands(readme.read_text())
        print(f"{readme}: {len(cmds)} commands in ```bash blocks; clone of {sha[:10]} in {clone}", flush=True)
        rc, seconds, out = setup(clone, home)
        print(f"setup: bash scripts/tfnmpc.sh tfnmpc --help: exit {rc} in {seconds:.1f} s", flush=True)
        if rc != 0:
            print(out, file=sys.stderr)
            return 2
        env = command_env(clone, home)
        to_run = []
        for c in cmds:
            if any(re.search(rx, c.text) for rx in args.skip):
                c.status = "SKIP"
            else:
                to_run.append(c)
        for b in sorted({c.block for c in to_run}):
            block = [c for c in to_run if c.block == b]
            run_block(block, clone, env, logs, args.timeout)
            for c in block:
                rc_text = f"rc={c.rc}" if c.rc is not None else "rc=-"
                print(f"{c.status.split()[0]:4s} {rc_text:7s} {c.seconds:7.1f} s  {readme.name}:{c.line}  "
                      f"{c.text.splitlines()[0]}" + ("" if c.status in ("PASS", "FAIL") else f"  [{c.status}]"),
                      flush=True)
                if c.status != "PASS" and tail(c.log):
                    print(tail(c.log), flush=True)
        for c in cmds:
            if c.status == "SKIP":
                print(f"SKIP {'':7s} {'':9s}  {readme.name}:{c.line}  {c.text.splitlines()[0]}")
        passed = sum(c.status == "PASS" for c in cmds)
        failed = sum(c.status.startswith("FAIL") for c in cmds)
        skipped = sum(c.status == "SKIP" for c in cmds)
        print(f"README commands: {time.monotonic() - t_start:.0f} s in all (setup {seconds:.0f} s)")
        print(f"{passed} passed, {failed} failed" + (f", {skipped} skipped" if skipped else ""))
        return 1 if failed else 0
    finally:
        if args.keep:
            print(f"kept: {work}")
        else:
            subprocess.run(["rm", "-rf", str(work)], check=False)


if __name__ == "__main__":
    sys.exit(main())
