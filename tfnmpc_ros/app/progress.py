"""Progress of long work on stderr: a tqdm bar on a terminal, one plain line per update otherwise.

tqdm rather than rich: it is one pure-Python package without dependencies of its own, draws its bar on
any stream and writes other output above the bar (`console`); rich's live display switches itself off
when the stream is not a terminal, so the plain lines a log file needs would be ours with either.

A line (the fields that apply; the same text follows the bar on a terminal):
  [mission] 45% 1215/2700 m | sim 48.6 s | 3.2x real time | elapsed 15 s | ETA 18 s
  [campaign] 50% 4/8 runs | flown 1.20 km | sim 96.0 s | 6.4x real time | elapsed 15 s | ETA 15 s
elapsed is the wall time since the work started (set-up such as building a solver included); the
real time factor and the ETA come from the updates only, so set-up does not count against them:
real time factor = sim time / wall time since the first update, ETA = (total - done) / rate with the
rate = work done / wall time since the first update ("ETA ?" until there is a rate; none without a
total, for work whose length nobody knows in advance, such as an optimiser's iterations). A batch of
runs (`from_start`) counts from the start instead: its first update is the first finished run. Off a terminal a line
is written each time the work passes another `step` (a share of the total, or a count without one),
for every `note`, and at the end; on a terminal the bar is redrawn at most 10 times a second.
"""

from __future__ import annotations

import math
import sys
import threading
import time

from tqdm import tqdm

REDRAW_S = 0.1
_ACTIVE: set = set()  # bars on screen: console() writes above them


def console(text: str, file=None) -> None:
    """Print a line of output; above the progress bar when one is drawn."""
    file = sys.stdout if file is None else file
    if _ACTIVE:
        tqdm.write(text, file=file)
        file.flush()
    else:
        print(text, file=file, flush=True)


def _duration(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s} s" if s < 600 else f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class Progress:
    """update(done, ...) from any thread; close() (or the with-block) writes the final state."""

    def __init__(self, label: str, total: float | None = None, unit: str = "", *, enabled: bool = True,
                 stream=None, step: float = 0.1, fmt: str = "{:.0f}", from_start: bool = False):
        self.label, self.total, self.unit, self.fmt = label, total, unit, fmt
        self.enabled = enabled
        self.stream = sys.stderr if stream is None else stream
        self.step = step
        self.t0 = time.monotonic()
        self._lock = threading.Lock()
        self._last: dict = {}
        self._next_line = step if total is None else step * total
        self._drawn = 0.0
        # (wall, done, sim_s) the rates count from: the first update, or the start
        self._first: tuple | None = (self.t0, 0.0, 0.0) if from_start else None
        self._closed = False
        self._printed = None  # `done` of the last plain line
        self.lines = 0
        self.bar = None
        tty = getattr(self.stream, "isatty", lambda: False)()
        if enabled and tty:
            # The fields go in the description: tqdm puts ", " before a postfix.
            self.bar = tqdm(total=total, file=self.stream, dynamic_ncols=True, leave=True,
                            bar_format=f"[{label}] " + ("{percentage:3.0f}%|{bar}| {desc}" if total else "{desc}"))
            _ACTIVE.add(self.bar)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def text(self, done: float, flown_m=None, sim_s=None, extra: str | None = None, percent: bool = True) -> str:
        """The fields of one update (module docstring), without the label (and without the share
        when a bar shows it)."""
        now = time.monotonic()
        if self._first is None:
            self._first = (now, done, sim_s)
        elapsed, (t1, done1, sim1) = now - self.t0, self._first
        wall = now - t1
        shown = min(done, self.total) if self.total else done  # a flight ends a little past the path's end
        amount = f"{self.fmt.format(shown)}" + (f"/{self.fmt.format(self.total)}" if self.total else "")
        parts = [f"{amount} {self.unit}".rstrip()]
        if self.total and percent:
            parts[0] = f"{100.0 * min(done / self.total, 1.0):.0f}% " + parts[0]
        if flown_m is not None:
            parts.append(f"flown {flown_m / 1000.0:.2f} km")
        if sim_s is not None:
            parts.append(f"sim {sim_s:.1f} s")
            if wall > 0 and sim1 is not None:
                parts.append(f"{(sim_s - sim1) / wall:.1f}x real time")
        if extra:
            parts.append(extra)
        parts.append(f"elapsed {_duration(elapsed)}")
        if self.total:
            rate = (done - done1) / wall if wall > 0 else 0.0
            eta = (self.total - done) / rate if rate > 0 else (0.0 if done >= self.total else math.nan)
            parts.append(f"ETA {_duration(max(eta, 0.0))}")
        return " | ".join(parts)

    def update(self, done: float, *, flown_m=None, sim_s=None, extra: str | None = None,
               note: str | None = None, final: bool = False) -> None:
        if not self.enabled:
            return
        with self._lock:
            if self._closed:
                return
            self._last = {"done": done, "flown_m": flown_m, "sim_s": sim_s, "extra": extra}
            line = self.text(done, flown_m, sim_s, extra, percent=self.bar is None)
            if self.bar is not None:
                self._draw(done, line, note, final)
                return
            if note is None and not final and done < self._next_line:
                return
            while self._next_line <= done:
                self._next_line += self.step if self.total is None else self.step * self.total
            self.stream.write(f"[{self.label}] {line}" + (f" | {note}" if note else "") + "\n")
            self.stream.flush()
            self.lines += 1
            self._printed = done

    def _draw(self, done: float, line: str, note: str | None, final: bool) -> None:
        if note:
            self.bar.write(f"[{self.label}] {note}", file=self.stream)
        now = time.monotonic()
        if final or note or now - self._drawn >= REDRAW_S:
            self._drawn = now
            self.bar.n = min(done, self.total) if self.total else done
            self.bar.set_description_str(line, refresh=False)
            self.bar.refresh()

    def _finished_line(self) -> bool:
        """Whether the last plain line already shows the end state."""
        if self._printed is None:
            return False
        return self._printed >= self.total if self.total else self._printed == self._last["done"]

    def close(self) -> None:
        """Write the last state (once) and take the bar off the screen's list."""
        if not self.enabled or self._closed:
            return
        if self._last and (self.bar is not None or not self._finished_line()):
            self.update(**self._last, final=True)
        with self._lock:
            self._closed = True
            if self.bar is not None:
                self.bar.close()
                _ACTIVE.discard(self.bar)
