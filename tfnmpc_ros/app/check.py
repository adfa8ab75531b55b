"""tfnmpc check: the flyability verdict (core/mission/verdict.py) of the configured path, or of every leg
of a survey, with the settings that would make an unflyable one flyable (docs/envelope.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..core.params import ConfigError, load_config
from .preflight import path_verdicts


def main(argv=None) -> int:
    from ..core.terrain.dem import DemError
    from ..core.terrain.profile import TerrainError, fit_from_params, fit_terrain, load_terrain_dem

    p = argparse.ArgumentParser(prog="tfnmpc check", description=__doc__.split("\n\n")[0])
    p.add_argument("--params", action="append", default=[], metavar="FILE",
                   help="ROS params-file YAML overriding the defaults (repeatable)")
    p.add_argument("--survey", default=None, help="survey YAML or area file: the verdict of every leg")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        config = load_config(args.params)
        if args.survey is None:
            fits, names = [fit_from_params(config.terrain, config.base_dir)], ["path"]
        else:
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
