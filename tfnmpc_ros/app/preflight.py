"""The flyability verdict before takeoff (core/mission/verdict.py) for `mission` and `survey` (and
`tfnmpc check`, app/check.py): one line per path or leg; a path that is unflyable even with the pitch
free is refused (exit code 1) unless --fly-unflyable asks for a test flight anyway."""

from __future__ import annotations


def add_verdict_argument(p) -> None:
    p.add_argument("--fly-unflyable", action="store_true",
                   help="fly a path the flyability verdict calls unflyable (a test flight; docs/envelope.md)")


def path_verdicts(config, fits, names, suggest: bool = False) -> list:
    """[(name, Verdict)] of the fitted paths `fits`."""
    from ..core.mission.verdict import verdict
    from ..core.terrain.floor import floor_for_fit

    return [(name, verdict(config, fit, floor_for_fit(fit, config.terrain), suggest=suggest))
            for name, fit in zip(names, fits)]


def refused(verdicts, label: str, allow: bool) -> bool:
    """Print each verdict's line; True when a path is unflyable and `allow` is off (do not take off)."""
    bad = [name for name, v in verdicts if v.refused]
    for name, v in verdicts:
        print(f"[{label}] verdict: {v.line(name)}", flush=True)
    if bad and not allow:
        print(f"[{label}] REFUSED before takeoff: {', '.join(bad)} unflyable even with the pitch free "
              "(tfnmpc check suggests settings; --fly-unflyable flies it anyway)", flush=True)
        return True
    if bad:
        print(f"[{label}] --fly-unflyable: flying {', '.join(bad)} although unflyable", flush=True)
    return False
