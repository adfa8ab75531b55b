"""The flyability verdict before takeoff (core/mission/verdict.py) for `mission` and `survey` (and
`tfnmpc check`, app/check.py): one line per path or leg; a path that is unflyable even with the pitch
free is refused (exit code 1) unless --fly-unflyable asks for a test flight anyway. With --choose-heading
(`survey`, `check --survey`) the survey's line heading is first chosen among candidates by the verdicts
of their legs (core/mission/heading.py), with a table of the candidates."""

from __future__ import annotations

import argparse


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


# The settings dataclass of each launched node's `node.*` section (module, class).
NODE_SETTINGS = {"terrain_server": ("tfnmpc_ros.nodes.terrain_server", "TerrainServerSettings"),
                 "guidance": ("tfnmpc_ros.nodes.guidance_settings", "GuidanceNodeSettings"),
                 "sim": ("tfnmpc_ros.nodes.sim", "SimNodeSettings")}


def check_node_files(names, files) -> None:
    """ConfigError naming the file (as load_config does for the core sections) for a `node.*` key or value
    of the params files `files` that a node of `names` would refuse at start-up: the entries a node reads
    are `/**` and its own name."""
    import importlib

    from ..core.params import read_params_file, section_from_flat

    docs = [(str(f), read_params_file(f)) for f in files]
    for name in names:
        if name not in NODE_SETTINGS:
            continue
        module, cls_name = NODE_SETTINGS[name]
        cls = getattr(importlib.import_module(module), cls_name)
        values, origins = {}, {}
        for path, entries in docs:
            for node, params in entries.items():
                if node.lstrip("/") not in ("**", name, f"**/{name}"):
                    continue
                for key, value in params.items():
                    if key.startswith("node."):
                        values[key[len("node."):]], origins[key[len("node."):]] = value, path
        section_from_flat(cls, values, where=f"node {name}", origins=origins)


def warn_speed_limit(config, speed_mps: float, what: str, label: str) -> None:
    """A warning before takeoff when the configured speed sits at a speed limit (core/mission/outcome.py)."""
    from ..core.mission.outcome import speed_warning

    text = speed_warning(config, speed_mps, what)
    if text:
        print(f"[{label}] warning: {text}", flush=True)


def add_area_arguments(p) -> None:
    """--layer and --feature: which polygon of an area file (tfnmpc survey and tfnmpc check --survey)."""
    p.add_argument("--layer", default=None, help="layer of the area file holding the polygon (name or index)")
    p.add_argument("--feature", default=None,
                   help="the polygon's feature in the area file (name, matched ignoring case when unique, or index)")


def _heading_list(text: str) -> list:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--headings takes degrees separated by commas (e.g. 0,45,90,135), got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError(f"--headings needs at least one heading, got {text!r}")
    return values


def add_heading_arguments(p) -> None:
    """--choose-heading and --headings (tfnmpc survey and tfnmpc check --survey; docs/survey.md)."""
    p.add_argument("--choose-heading", action="store_true",
                   help="choose the line heading by the flyability verdict of every leg: the survey's own "
                        "heading and +45, +90, +135 deg (core/mission/heading.py)")
    p.add_argument("--headings", type=_heading_list, default=None, metavar="DEG,DEG,...",
                   help="candidate line headings for --choose-heading (implies it), e.g. 0,45,90,135")


def choose_plan(plan, dem, config, headings, label: str, quiet: bool = False):
    """The HeadingChoice among the candidates (core/mission/heading.py) with a progress display of the
    leg verdicts on stderr (off a terminal a line every 10 % and one per candidate judged); prints the
    candidates' table."""
    from ..core.mission.heading import candidate_headings, choose, judge_candidates, leg_judge, plan_candidates
    from .progress import Progress, console

    candidates = plan_candidates(plan.survey, dem, candidate_headings(plan.survey, headings))
    total = sum(len(c.plan.legs) for c in candidates if c.plan is not None)
    with Progress(label, total, "leg verdicts", enabled=not quiet and total > 0) as shown:
        def on_leg(done, _total, candidate, k, v):
            note = (f"heading {candidate.heading_deg:g} deg: flyable share {candidate.flyable_share:.0%}"
                    if candidate.judged else None)
            shown.update(done, extra=f"heading {candidate.heading_deg:g} deg leg {k + 1}: {v.level}", note=note)

        choice = choose(judge_candidates(candidates, leg_judge(config, dem), on_leg), plan.survey.source)
    for line in heading_table(choice):
        console(f"[{label}] {line}")
    return choice


def heading_table(choice) -> list:
    """Lines of the candidates' table: legs, surveyed length, the shares by verdict, the chosen one."""
    lines = ["line heading chosen by the flyability verdict (shares of the surveyed length):",
             "  heading   legs  surveyed km  flyable  flyable|marginal  unflyable  legs F/M/E/U"]
    for i, c in enumerate(choice.candidates):
        mark = "*" if i == choice.chosen else " "
        if c.plan is None:
            lines.append(f"{mark} {c.heading_deg:6.1f} deg  skipped: {c.skipped}")
            continue
        n = c.counts()
        lines.append(f"{mark} {c.heading_deg:6.1f} deg {len(c.plan.legs):5d} {c.plan.surveyed_length_m / 1000:12.2f} "
                     f"{c.flyable_share:8.0%} {c.flyable_or_marginal_share:17.0%} {c.unflyable_share:10.0%}  "
                     f"{n['flyable']}/{n['marginal']}/{n['escape']}/{n['unflyable']}")
    lines.append(f"chosen (*): line heading {choice.best.heading_deg:g} deg (the highest flyable share; on a tie "
                 "flyable|marginal, the least unflyable, the fewest legs, the first listed)")
    return lines
