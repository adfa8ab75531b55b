"""The flyability verdict before takeoff (core/mission/verdict.py) for `tfnmpc check`, `mission` and
`survey`: one line per path or leg; a path that is unflyable even with the pitch free is refused (exit
code 1) unless --fly-unflyable asks for a test flight anyway."""

from __future__ import annotations

import argparse
import sys

from ..core.params import ConfigError, load_config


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


def main(argv=None) -> int:
    """tfnmpc check: the verdict of the configured path, or of every leg of a survey."""
    from ..core.terrain.dem import DemError
    from ..core.terrain.profile import TerrainError, fit_from_params, fit_terrain, load_terrain_dem

    p = argparse.ArgumentParser(prog="tfnmpc check", description=__doc__.splitlines()[0])
    p.add_argument("--params", action="append", default=[], metavar="FILE",
                   help="ROS params-file YAML overriding the defaults (repeatable)")
    p.add_argument("--survey", default=None, help="survey YAML or area file: the verdict of every leg")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        config = load_config(args.params)
        if args.survey is None:
            fits, names = [fit_from_params(config.terrain, config.base_dir)], ["path"]
        else:
            from pathlib import Path

            from .survey_mission import load_plan, survey_config

            dem, _datum = load_terrain_dem(config.terrain, config.base_dir)
            plan = load_plan(Path(args.survey), dem, config)
            config = survey_config(plan, config)
            tp = config.terrain
            fits = [fit_terrain(dem, leg.waypoints, tp.num_samples, tp.order, tp.check_spacing_m)
                    for leg in plan.legs]
            names = [f"leg {i + 1}" for i in range(len(fits))]
        verdicts = path_verdicts(config, fits, names, suggest=True)
    except (ConfigError, DemError, TerrainError, ValueError) as exc:
        print(f"tfnmpc check: error: {exc}", file=sys.stderr)
        return 2
    for name, v in verdicts:
        print(v.line(name), flush=True)
    return 1 if any(v.refused for _n, v in verdicts) else 0


if __name__ == "__main__":
    raise SystemExit(main())
