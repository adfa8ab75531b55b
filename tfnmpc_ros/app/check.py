"""tfnmpc check: the flyability verdict (core/mission/verdict.py) of the configured path, or of every leg
of a survey, with the settings that would make an unflyable one flyable (docs/envelope.md). With
--choose-heading (and --survey) the survey's line heading is chosen first among candidates by the verdicts
of their legs (core/mission/heading.py, a table of them), and the chosen plan's legs are checked."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..core.params import ConfigError, load_config
from .preflight import add_area_arguments, add_heading_arguments, choose_plan, path_verdicts


def main(argv=None) -> int:
    from ..core.terrain.dem import DemError
    from ..core.terrain.profile import TerrainError, fit_from_params, fit_terrain, load_terrain_dem

    p = argparse.ArgumentParser(prog="tfnmpc check", description=__doc__.split("\n\n")[0])
    p.add_argument("--params", action="append", default=[], metavar="FILE",
                   help="ROS params-file YAML overriding the defaults (repeatable)")
    p.add_argument("--survey", default=None, help="survey YAML or area file: the verdict of every leg")
    add_area_arguments(p)
    add_heading_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress display (--choose-heading)")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    args.choose_heading = args.choose_heading or args.headings is not None
    if args.choose_heading and args.survey is None:
        p.error("--choose-heading and --headings choose a survey's line heading: give --survey")
    if (args.layer is not None or args.feature is not None) and args.survey is None:
        p.error("--layer and --feature choose the polygon of a survey's area file: give --survey")
    try:
        config = load_config(args.params)
        if args.survey is None:
            fits, names = [fit_from_params(config.terrain, config.base_dir)], ["path"]
        else:
            from .survey_mission import load_plan, survey_config

            dem, _datum = load_terrain_dem(config.terrain, config.base_dir)
            plan = load_plan(Path(args.survey), dem, config, args.layer, args.feature)
            config = survey_config(plan, config)
            if args.choose_heading:
                return _check_choice(choose_plan(plan, dem, config, args.headings, "check", args.quiet), config)
            tp = config.terrain
            fits = [fit_terrain(dem, leg.waypoints, tp.num_samples, tp.order, tp.check_spacing_m)
                    for leg in plan.legs]
            names = [f"leg {i + 1}" for i in range(len(fits))]
        verdicts = path_verdicts(config, fits, names, suggest=True)
    except (ConfigError, DemError, TerrainError, ValueError) as exc:
        print(f"tfnmpc check: error: {exc}", file=sys.stderr)
        return 2
    return _print(verdicts)


def _print(verdicts) -> int:
    for name, v in verdicts:
        print(v.line(name), flush=True)
    return 1 if any(v.refused for _n, v in verdicts) else 0


def _check_choice(choice, config) -> int:
    """The chosen plan's verdicts, the legs not flyable judged again with the settings' suggestions."""
    from ..core.mission.verdict import FLYABLE

    best = choice.best
    names = [f"leg {i + 1}" for i in range(len(best.verdicts))]
    again = [i for i, v in enumerate(best.verdicts) if v.level != FLYABLE]
    found = dict(zip(again, (v for _n, v in path_verdicts(config, [best.fits[i] for i in again],
                                                          [names[i] for i in again], suggest=True))))
    return _print([(name, found.get(i, v)) for i, (name, v) in enumerate(zip(names, best.verdicts))])


if __name__ == "__main__":
    raise SystemExit(main())
