"""Progress of long work (app/progress.py): a line per update off a terminal, a bar on one, none with
--quiet; `tfnmpc run` and `tfnmpc optimum` end to end with stderr not a terminal."""

import io
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from test_system import SHORT_WAYPOINTS

from tfnmpc_ros.app import progress as progress_mod
from tfnmpc_ros.app.progress import Progress, console

ROOT = Path(__file__).resolve().parents[1]
LINE = re.compile(r"^\[run\] (\d+)% (\d+)/300 m \| sim (\d+\.\d) s \| (\d+\.\d)x real time \| elapsed \d+ s \| "
                  r"ETA (\d+ s|\?)$")


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_plain_lines_one_per_step_with_the_fields():
    out = io.StringIO()
    with Progress("flight", 200.0, "m", stream=out) as p:
        for k in range(201):
            p.update(float(k), sim_s=k * 0.04, flown_m=float(k))
    text = out.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) == 10 == p.lines  # every 10 %, and no repeat of the 100 % line at the end
    for i, line in enumerate(lines, start=1):
        assert line.startswith(f"[flight] {10 * i}% {20 * i}/200 m | flown {20 * i / 1000:.2f} km | sim ")
        assert "x real time | elapsed " in line and " | ETA " in line


def test_notes_get_a_line_each_and_a_closed_progress_stays_silent():
    out = io.StringIO()
    p = Progress("batch", 4, "runs", stream=out, from_start=True)
    for k in range(1, 5):
        p.update(k, note=f"run {k}: ok")
    p.close()
    p.update(5, note="late")
    lines = out.getvalue().splitlines()
    assert [ln.split(" | ")[-1] for ln in lines] == ["run 1: ok", "run 2: ok", "run 3: ok", "run 4: ok"]
    assert lines[1].startswith("[batch] 50% 2/4 runs | ")


def test_without_a_total_there_is_no_eta():
    out = io.StringIO()
    with Progress("solve", None, "iterations", stream=out, step=10) as p:
        for k in range(25):
            p.update(k, extra=f"objective {100 - k}")
    lines = out.getvalue().splitlines()
    assert [ln.split(" |")[0] for ln in lines] == ["[solve] 10 iterations", "[solve] 20 iterations",
                                                   "[solve] 24 iterations"]
    assert all("ETA" not in ln and "objective" in ln for ln in lines)


def test_a_terminal_gets_a_bar_and_output_above_it(capsys):
    tty = _Tty()
    with Progress("flight", 100.0, "m", stream=tty) as p:
        assert progress_mod._ACTIVE
        p.update(50.0, sim_s=2.0)
        console("a log line", file=tty)
        p.update(100.0, sim_s=4.0)
    text = tty.getvalue()
    assert "\r" in text and "a log line\n" in text and "100%|" in text and "100/100 m | sim 4.0 s" in text
    assert not progress_mod._ACTIVE
    disabled = _Tty()
    with Progress("flight", 100.0, "m", stream=disabled, enabled=False) as p:
        p.update(100.0)
    assert disabled.getvalue() == ""


def _cli(tmp_path, *args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    wp = [repr(v) for v in SHORT_WAYPOINTS]
    return subprocess.run([sys.executable, "-m", "tfnmpc_ros.app.cli", *args, "--waypoints", *wp, "--no-figures"],
                          env=env, cwd=tmp_path, capture_output=True, text=True, timeout=240)


@pytest.mark.timeout(300)
def test_run_prints_a_progress_line_per_tenth_and_quiet_none(tmp_path):
    proc = _cli(tmp_path, "run", "--out", str(tmp_path / "a"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "closed-loop metrics" in proc.stdout and "\r" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("[run]")]
    matches = [LINE.match(ln) for ln in lines]
    assert all(matches), lines
    shares = [int(m.group(1)) for m in matches]
    assert len(lines) == 10 and shares == sorted(shares) and shares[-1] == 100, lines
    sim = [float(m.group(3)) for m in matches]
    assert sim[-1] == pytest.approx(12.0, abs=0.5)  # 300 m at about 25 m/s
    assert all(float(m.group(4)) > 0 for m in matches)

    quiet = _cli(tmp_path, "run", "--out", str(tmp_path / "b"), "--quiet")
    assert quiet.returncode == 0 and "closed-loop metrics" in quiet.stdout
    assert "[run]" not in quiet.stderr and "%" not in quiet.stderr


@pytest.mark.timeout(300)
def test_optimum_shows_ipopt_iterations(tmp_path):
    proc = _cli(tmp_path, "optimum", "--out", str(tmp_path / "o"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("[optimum]")]
    assert lines, proc.stderr
    iterations = [int(re.match(r"\[optimum\] (\d+) IPOPT iterations \| objective \S+ \| elapsed \d+ s$", ln).group(1))
                  for ln in lines]
    # the last line is the solver's last iterate: the iteration count IPOPT reports (run.csv)
    import csv

    with open(tmp_path / "o" / "run.csv") as fh:
        reported = {int(r["iterations"]) for r in csv.DictReader(fh) if r["iterations"]}
    assert iterations == sorted(iterations) and reported == {iterations[-1]} and iterations[-1] > 3, lines
