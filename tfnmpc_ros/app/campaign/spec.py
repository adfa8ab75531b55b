"""What a `tfnmpc campaign` flies: the campaign YAML, its validation, and the list of runs it expands to.

A campaign file has one mapping `campaign:` (every error names the file and the field):

  campaign:
    seed: 1                # master seed (int >= 0): the paths and every run's truth.seed derive from it
    params: [truth_model.yaml, truth_windy.yaml]  # optional params files (ROS form), relative to the
                           # folder of this campaign file; `tfnmpc campaign --params` files come after them
    dems: [jacksboro_fault_dem.tif, other_dem.tif]   # optional: fly the paths on each of
                           # these DEMs (relative to this folder) instead of the params' terrain.dem_file;
                           # an entry may be {file: F.tif, paths: {...}}: that DEM's own paths
    paths:                 # exactly one of (optional when every entry of dems has its own paths)
      random: {count: 50, length_m: 2700.0, margin_m: 100.0}
      grid: {rows: 3, cols: 3, heading_deg: 0.0, length_m: 1500.0, margin_m: 100.0}
      survey: survey_field.yaml          # the lawnmower legs of a survey file (core/mission/survey.py)
      waypoints: [[[x, y], [x, y], ...], ...]   # explicit polylines in DEM coordinates
    seeds: 2               # wind/noise replicates per path: a count, or an explicit list of truth.seed values
    settings:              # named guidance settings (names unique; design: paper, terrain_safe, optimum or
                           # verdict; tick_budget: off or emulated)
      - {name: paper, design: paper}
      - {name: terrain_safe}                                        # design defaults to terrain_safe
      - {name: h_min_15, overrides: {guidance.min_clearance_m: 15.0}}
      - {name: bounded, tick_budget: emulated}
    require_clearance: [terrain_safe]   # optional: settings that must keep h_min - 0.5 m on every
                           # (flyable) path for exit code 0; default: the settings of design terrain_safe

Runs = paths x seeds x settings, numbered run = (path * n_seeds + replicate) * n_settings + setting.

Paths. random: the generator of `random_paths` seeded with the master seed (so `--paths K --seed S
--length-m L` gives the same lines); a start uniform over the DEM `margin_m` inside its edges, a
uniform heading, kept when its end lies inside the same margin. grid: rows x cols path centres at
the cells' centres of the box where a path of that heading and length fits inside the margin. survey:
one path per leg (lead-in included), and the survey's clearance_m, min_clearance_m and speed_mps become
guidance.clearance_m, guidance.min_clearance_m, vehicle.nominal_speed_mps and sim.initial_speed_mps of
the base parameters, as `tfnmpc survey` flies it (settings may override them). waypoints: as given.
Without dems the DEM is the one of the params (terrain.dem_file).

DEMs (campaign.dems). Each DEM gets its own path group: the paths of its entry, else campaign.paths,
drawn on that DEM (random: from the seed of the DEM below; grid: on its extent). Polylines lie on
one DEM, so waypoints are allowed only as a DEM's own paths ({file, paths}); survey not at all (it
sets h_c, h_min and the speed of the whole campaign). Runs are numbered DEM by DEM in list order;
`path` counts on across the DEMs and the table's `dem` column names the DEM as written in the file
(without dems: the params' terrain.dem_file). A run flies terrain.dem_file = that name, resolved
against this folder. A DEM is keyed by its contents, key = the first 31 bits of the file's sha256
(the same file twice is an error): its random paths come from numpy.random.SeedSequence(seed,
spawn_key=(key,)) and the truth.seed of replicate j on its path i from SeedSequence(seed,
spawn_key=(key, i, j)): adding, removing or reordering DEMs changes no path or seed of the others
(only the run and path numbers), and renaming a file changes none of its own. The params' own DEM
(same contents as terrain.dem_file), when listed, keeps the paths, seeds and parameters it has in a
campaign without dems: listed first, its runs are those of that campaign, whatever DEMs follow.

Seeds. With a count n, the truth.seed of replicate j on path i is drawn from
numpy.random.SeedSequence(seed, spawn_key=(i, j)): a function of the master seed and the run's
(path, replicate) only, never of the worker or of the order runs finish in. Every setting flies the same
replicate in the same wind and noise (common random numbers), so settings are compared on equal terms.
An explicit list gives those truth.seed values on every path. The seeds matter only with
sim.model: longitudinal and wind or noise; the whole-path optimum (design optimum) ignores them.

Settings. design paper is the base parameters with `guidance.paper_design()` (config/paper.yaml),
terrain_safe the base parameters, optimum the whole-path optimum (core/guidance/optimum.py) on them,
verdict the flyability verdict of the path (core/mission/verdict.py: no flight, its row holds the verdict
and the optima's clearances); then the overrides, dotted `section.field: value` with the type rules of
params files (a float is written 15.0).
tick_budget emulated flies the closed loop with the node's tick budget on the emulated work clock.
truth.seed, terrain.waypoints and terrain.dem_file cannot be overridden: the seeds, paths and DEMs set them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...core.params import SECTIONS, Config, ConfigError, load_config, read_yaml, section_from_flat

DESIGNS = ("paper", "terrain_safe", "optimum", "verdict")
# The designs `tfnmpc campaign` flies without a campaign file (the flights; no verdict rows).
FLAG_DESIGNS = ("paper", "terrain_safe", "optimum")
# A setting's tick budget (core/mission/closed_loop.py TICK_BUDGETS): off, or emulated (the node's
# budget on the calibrated work clock: reproducible, what the node flies in real time). The wall clock is
# not offered: a campaign's rows must not depend on its workers' load.
CAMPAIGN_TICK_BUDGETS = ("off", "emulated")
PATH_KINDS = ("random", "grid", "survey", "waypoints")
# Set per run by the campaign itself; a setting overriding them would be silently overwritten.
RESERVED = {"truth.seed": "seeds", "terrain.waypoints": "paths", "terrain.dem_file": "dems (or the params)"}
_NAME = re.compile(r"^[A-Za-z0-9_.+-]+$")
_MAX_SEED = 2**31 - 1  # truth.seed's range (ROS int parameter)


@dataclass(frozen=True)
class Setting:
    name: str
    design: str = "terrain_safe"
    overrides: tuple = ()          # ((dotted key, value), ...) in file order
    tick_budget: str = "off"       # CAMPAIGN_TICK_BUDGETS

    def overrides_text(self) -> str:
        return json.dumps(dict(self.overrides), sort_keys=True)


@dataclass(frozen=True)
class DemEntry:
    """One DEM of campaign.dems (module docstring, DEMs)."""
    name: str                      # as written in the campaign file: the table's dem column
    file: str                      # the file it names
    key: int | None                # seed key: the first 31 bits of the file's sha256; None: the params' DEM
    paths_kind: str                # its paths: its own, else campaign.paths
    paths_args: dict
    where: str                     # where its paths are set, for messages ("campaign.dems[1].paths")


@dataclass(frozen=True)
class PathGroup:
    """The paths a campaign flies on one DEM."""
    dem: str                       # the table's dem column
    key: int | None                # seed key; None: the one DEM of the params (no campaign.dems)
    lines: tuple                   # (K_i, 2) arrays in DEM coordinates


@dataclass(frozen=True)
class CampaignSpec:
    source: str                    # file name, or "command line" for the flag form
    seed: int
    config: Config                 # the base parameters
    paths_kind: str | None         # None: every DEM has its own paths
    paths_args: dict
    seeds: int | tuple             # count, or the explicit truth.seed values
    settings: tuple
    require_clearance: tuple
    params_files: tuple = ()
    dems: tuple = ()               # DemEntry of campaign.dems; empty: the params' DEM
    folder: str | None = None      # the campaign file's folder (campaign.dems names resolve there)

    @property
    def replicates(self) -> int:
        return self.seeds if isinstance(self.seeds, int) else len(self.seeds)

    def describe(self) -> dict:
        """Plain summary of the spec (stored in the Parquet metadata)."""
        d = {"source": self.source, "seed": self.seed, "params": [str(p) for p in self.params_files],
             "paths": {self.paths_kind: self.paths_args} if self.paths_kind else {},
             "seeds": self.seeds if isinstance(self.seeds, int) else list(self.seeds),
             "settings": [{"name": s.name, "design": s.design, "overrides": dict(s.overrides),
                           "tick_budget": s.tick_budget} for s in self.settings],
             "require_clearance": list(self.require_clearance)}
        if self.dems:
            d["dems"] = [{"file": e.name, "key": e.key, "paths": {e.paths_kind: e.paths_args}} for e in self.dems]
        return d


def run_seed(master: int, path: int, replicate: int, dem_key: int | None = None) -> int:
    """truth.seed of (path, replicate) on the DEM of `dem_key` (None: the params' DEM): a pure
    function of the master seed (module docstring)."""
    key = (path, replicate) if dem_key is None else (dem_key, path, replicate)
    state = np.random.SeedSequence(master, spawn_key=key).generate_state(1, np.uint32)[0]
    return int(state) >> 1  # 31 bits: truth.seed's range


def dem_paths_seed(master: int, dem_key: int) -> int:
    """Seed of the random paths drawn on the DEM of `dem_key` (module docstring, DEMs)."""
    return int(np.random.SeedSequence(master, spawn_key=(dem_key,)).generate_state(1, np.uint32)[0])


def dem_key(path) -> int:
    """Seed key of a DEM file: the first 31 bits of its sha256 (its contents, not its name)."""
    return int.from_bytes(_sha256(path)[:4], "big") >> 1


def _sha256(path) -> bytes:
    return hashlib.sha256(Path(path).read_bytes()).digest()


def config_digest(config: Config) -> str:
    """Short hash of every parameter except base_dir (where relative names resolve, not a value)."""
    d = dataclasses.asdict(config)
    d.pop("base_dir", None)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


class _Reader:
    """Typed access to the campaign mapping; every error names the file and the field."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, message: str):
        raise ConfigError(f"{self.source}: {where}: {message}")

    def mapping(self, value, where: str, known: set, required: tuple = ()) -> dict:
        if not isinstance(value, dict):
            self.fail(where, f"must be a mapping, got {type(value).__name__} {value!r}")
        unknown = sorted(str(k) for k in value if k not in known)
        if unknown:
            self.fail(f"{where}.{unknown[0]}", f"unknown field (known: {', '.join(sorted(known))})")
        for name in required:
            if name not in value:
                self.fail(f"{where}.{name}", "missing")
        return value

    def integer(self, value, where: str, lo: int, hi: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(where, f"must be an integer, got {value!r}")
        if value < lo or (hi is not None and value > hi):
            self.fail(where, f"must be >= {lo}" + (f" and <= {hi}" if hi is not None else "") + f", got {value}")
        return value

    def number(self, value, where: str, lo: float | None = None, strict: bool = False) -> float:
        # The campaign's own numbers may be written 800 or 800.0; only overrides follow the
        # params-file rule (a float written as a float), since they are parameters.
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(where, f"must be a finite number, got {value!r}")
        if lo is not None and (value <= lo if strict else value < lo):
            self.fail(where, f"must be {'>' if strict else '>='} {lo:g}, got {value!r}")
        return float(value)

    def file(self, value, where: str, base: Path) -> Path:
        if not isinstance(value, str) or not value:
            self.fail(where, f"must be a file name, got {value!r}")
        p = Path(value).expanduser()
        p = p if p.is_absolute() else base / p
        if not p.is_file():
            self.fail(where, f"no such file {str(p)!r} (relative names are relative to the campaign "
                             f"file's folder {str(base)!r})")
        return p


def load_campaign(path, extra_params=()) -> CampaignSpec:
    """The CampaignSpec of a campaign YAML file (module docstring); `extra_params` after its params."""
    path = Path(path)
    src = str(path)
    r = _Reader(src)
    doc = read_yaml(path, "the campaign file")
    if not isinstance(doc, dict) or set(doc) != {"campaign"}:
        raise ConfigError(f"{src}: needs exactly one top-level mapping 'campaign:', got "
                          f"{sorted(doc) if isinstance(doc, dict) else type(doc).__name__}")
    c = r.mapping(doc["campaign"], "campaign",
                  {"seed", "params", "dems", "paths", "seeds", "settings", "require_clearance"},
                  required=("seed", "settings"))
    base = path.resolve().parent
    seed = r.integer(c["seed"], "campaign.seed", 0)
    params = c.get("params", [])
    if isinstance(params, str):
        params = [params]
    if not isinstance(params, list):
        r.fail("campaign.params", f"must be a list of params files, got {params!r}")
    files = [r.file(p, f"campaign.params[{i}]", base) for i, p in enumerate(params)]
    files += [Path(p) for p in extra_params]
    config = load_config(files)

    kind, args = _paths(r, c["paths"], "campaign.paths", base) if "paths" in c else (None, {})
    dems = _dems(r, c["dems"], base, kind, args, config) if "dems" in c else ()
    if kind is None and not dems:
        r.fail("campaign.paths", "missing")
    if kind == "survey" and not dems:
        config = _survey_config(config, args["file"], f"{src}: campaign.paths.survey")

    seeds = c.get("seeds", 1)
    if isinstance(seeds, list):
        if not seeds:
            r.fail("campaign.seeds", "an explicit list needs at least one seed")
        seeds = tuple(r.integer(s, f"campaign.seeds[{i}]", 0, _MAX_SEED) for i, s in enumerate(seeds))
        if len(set(seeds)) != len(seeds):
            r.fail("campaign.seeds", f"repeats a seed: {list(seeds)}")
    else:
        seeds = r.integer(seeds, "campaign.seeds", 1)

    raw = c["settings"]
    if not isinstance(raw, list) or not raw:
        r.fail("campaign.settings", f"must be a non-empty list of settings, got {raw!r}")
    settings = []
    for i, s in enumerate(raw):
        settings.append(_setting(r, s, f"campaign.settings[{i}]", config))
    names = [s.name for s in settings]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        r.fail("campaign.settings", f"setting name {dup[0]!r} is used twice")

    req = c.get("require_clearance")
    if req is None:
        req = tuple(s.name for s in settings if s.design == "terrain_safe")
    else:
        if not isinstance(req, list) or not all(isinstance(n, str) for n in req):
            r.fail("campaign.require_clearance", f"must be a list of setting names, got {req!r}")
        for n in req:
            if n not in names:
                r.fail("campaign.require_clearance", f"{n!r} is not a setting (settings: {', '.join(names)})")
        req = tuple(req)
    return CampaignSpec(source=src, seed=seed, config=config, paths_kind=kind, paths_args=args, seeds=seeds,
                        settings=tuple(settings), require_clearance=req, params_files=tuple(files), dems=dems,
                        folder=str(base))


def flag_spec(config: Config, paths: int, seed: int, length_m: float, margin_m: float, designs,
              params_files=()) -> CampaignSpec:
    """The built-in spec of `tfnmpc campaign --paths K --seed S --designs ...` (no campaign file):
    random paths from S, one replicate flown with the params' own truth.seed, one setting per design."""
    settings = tuple(Setting(name=d, design=d) for d in designs)
    return CampaignSpec(source="command line", seed=seed, config=config, paths_kind="random",
                        paths_args={"count": paths, "length_m": length_m, "margin_m": margin_m},
                        seeds=(config.truth.seed,), settings=settings,
                        require_clearance=tuple(d for d in designs if d == "terrain_safe"),
                        params_files=tuple(params_files))


def _paths(r: _Reader, value, where: str, base: Path) -> tuple[str, dict]:
    """(kind, arguments) of a paths mapping at `where` (campaign.paths or a DEM's own)."""
    paths = r.mapping(value, where, set(PATH_KINDS))
    if len(paths) != 1:
        r.fail(where, f"needs exactly one of {', '.join(PATH_KINDS)}, got {sorted(paths) or 'none'}")
    kind, args = next(iter(paths.items()))
    return kind, _path_args(r, kind, args, base, f"{where}.{kind}")


def _dems(r: _Reader, value, base: Path, kind: str | None, args: dict, config: Config) -> tuple:
    """The DemEntry of campaign.dems (module docstring, DEMs); each DEM is read once here, so a bad
    file is an input error before anything is flown."""
    from ...core.terrain.dem import DemError, load_dem

    own = config.dem_path()
    own_digest = _sha256(own) if own.is_file() else None

    if not isinstance(value, list) or not value:
        r.fail("campaign.dems", f"must be a non-empty list of DEM files (or {{file, paths}} mappings), got {value!r}")
    entries, seen = [], {}
    for i, item in enumerate(value):
        where = f"campaign.dems[{i}]"
        mapping = isinstance(item, dict)
        if mapping:
            item = r.mapping(item, where, {"file", "paths"}, required=("file",))
        name, file_where = (item["file"], f"{where}.file") if mapping else (item, where)
        path = r.file(name, file_where, base)
        if mapping and "paths" in item:
            d_kind, d_args = _paths(r, item["paths"], f"{where}.paths", base)
            paths_where = f"{where}.paths"
        elif kind is None:
            r.fail(f"{where}.paths", "missing (campaign.paths is not given)")
        elif kind == "waypoints":
            r.fail("campaign.paths.waypoints", f"polylines lie on one DEM; with campaign.dems give them as a DEM's "
                                               f"own paths ({where}: {{file: {name}, paths: {{waypoints: ...}}}})")
        else:
            d_kind, d_args, paths_where = kind, args, "campaign.paths"
        if d_kind == "survey":
            r.fail(f"{paths_where}.survey", "cannot be flown with campaign.dems (a survey sets h_c, h_min and the "
                                            "speed of the whole campaign): give it a campaign of its own")
        try:
            load_dem(path)
        except DemError as exc:
            r.fail(file_where, f"{name!r} is not a readable DEM: {exc}")
        digest = _sha256(path)
        if digest in seen:
            r.fail(file_where, f"{name!r} has the same contents as {seen[digest]} (a DEM may be listed once)")
        seen[digest] = where
        entries.append(DemEntry(name=str(name), file=str(path), key=None if digest == own_digest else dem_key(path),
                                paths_kind=d_kind, paths_args=d_args, where=paths_where))
    return tuple(entries)


def _path_args(r: _Reader, kind: str, args, base: Path, where: str) -> dict:
    if kind == "random":
        a = r.mapping(args, where, {"count", "length_m", "margin_m"}, required=("count", "length_m"))
        return {"count": r.integer(a["count"], f"{where}.count", 1),
                "length_m": r.number(a["length_m"], f"{where}.length_m", 0.0, strict=True),
                "margin_m": r.number(a.get("margin_m", 100.0), f"{where}.margin_m", 0.0)}
    if kind == "grid":
        a = r.mapping(args, where, {"rows", "cols", "heading_deg", "length_m", "margin_m"},
                      required=("rows", "cols", "length_m"))
        return {"rows": r.integer(a["rows"], f"{where}.rows", 1), "cols": r.integer(a["cols"], f"{where}.cols", 1),
                "heading_deg": r.number(a.get("heading_deg", 0.0), f"{where}.heading_deg"),
                "length_m": r.number(a["length_m"], f"{where}.length_m", 0.0, strict=True),
                "margin_m": r.number(a.get("margin_m", 100.0), f"{where}.margin_m", 0.0)}
    if kind == "survey":
        return {"file": str(r.file(args, where, base))}
    if not isinstance(args, list) or not args:
        r.fail(where, f"must be a non-empty list of polylines [[x, y], ...], got {args!r}")
    lines = []
    for i, line in enumerate(args):
        try:
            a = np.array(line, dtype=float)
        except (TypeError, ValueError):
            a = np.zeros((0,))
        if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 2 or not np.all(np.isfinite(a)):
            r.fail(f"{where}[{i}]", f"must be at least two finite [x, y] points, got {line!r}")
        lines.append(a.tolist())
    return {"lines": lines}


def _survey_config(config: Config, file: str, where: str) -> Config:
    """The base parameters with the survey's h_c, h_min and speed."""
    from ...core.mission.survey import load_survey
    from ...core.terrain.dem import load_dem

    s = load_survey(file, load_dem(config.dem_path()))
    values = {"guidance.clearance_m": float(s.clearance_m), "guidance.min_clearance_m": float(s.min_clearance_m)}
    if s.speed_mps != config.vehicle.nominal_speed_mps:
        values.update({"vehicle.nominal_speed_mps": float(s.speed_mps), "sim.initial_speed_mps": float(s.speed_mps)})
    return apply_setting(config, Setting(name="survey", overrides=tuple(values.items())), f"{where} ({file})")


def _setting(r: _Reader, s, where: str, config: Config) -> Setting:
    s = r.mapping(s, where, {"name", "design", "overrides", "tick_budget"}, required=("name",))
    name = s["name"]
    if not isinstance(name, str) or not _NAME.match(name):
        r.fail(f"{where}.name", f"must be a name of letters, digits and _.+- , got {name!r}")
    design = s.get("design", "terrain_safe")
    if design not in DESIGNS:
        r.fail(f"{where}.design", f"must be one of {', '.join(DESIGNS)}, got {design!r}")
    ov = s.get("overrides", {}) or {}
    if not isinstance(ov, dict):
        r.fail(f"{where}.overrides", f"must be a mapping of section.field: value, got {ov!r}")
    flat: dict[str, Any] = {}
    _flatten("", ov, flat)
    for key in flat:
        section, _, fname = key.partition(".")
        if section not in SECTIONS or not fname:
            r.fail(f"{where}.overrides.{key}", f"unknown parameter (sections: {', '.join(SECTIONS)})")
        if key in RESERVED:
            r.fail(f"{where}.overrides.{key}", f"is set by campaign.{RESERVED[key]}, not by a setting")
    tick_budget = s.get("tick_budget", "off")
    if tick_budget not in CAMPAIGN_TICK_BUDGETS:
        r.fail(f"{where}.tick_budget", f"must be one of {', '.join(CAMPAIGN_TICK_BUDGETS)}, got {tick_budget!r}")
    setting = Setting(name=name, design=design, overrides=tuple(flat.items()), tick_budget=tick_budget)
    prefix = f"{r.source}: {where}.overrides"
    try:
        apply_setting(config, setting, prefix)  # types, names, cross-field rules: now, not in a worker
    except ConfigError as exc:
        raise ConfigError(str(exc) if str(exc).startswith(prefix) else f"{prefix}: {exc}") from None
    return setting


def _flatten(prefix: str, tree: dict, out: dict) -> None:
    for key, value in tree.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict):
            _flatten(name, value, out)
        else:
            out[name] = value


def apply_setting(config: Config, setting: Setting, where: str = "overrides") -> Config:
    """The parameters a setting flies: the design, then its overrides (module docstring); `where`
    starts the message of a bad override."""
    if setting.design == "paper":
        config = config.replace(guidance=config.guidance.paper_design())
    grouped: dict[str, dict] = {}
    for key, value in setting.overrides:
        section, _, name = key.partition(".")
        grouped.setdefault(section, {})[name] = value
    for section, values in grouped.items():
        current = getattr(config, section)
        merged = {f.name: getattr(current, f.name) for f in dataclasses.fields(current)}
        merged.update(values)
        config = config.replace(**{section: section_from_flat(SECTIONS[section], merged, where)})
    return config


def spec_lines(spec: CampaignSpec, dem) -> list[np.ndarray]:
    """The campaign's paths on the params' DEM `dem` (no campaign.dems), (K_i, 2) arrays in DEM coordinates."""
    return _lines(spec.paths_kind, spec.paths_args, dem, spec.seed, "campaign.paths", spec.source)


def path_groups(spec: CampaignSpec, load) -> list[PathGroup]:
    """The paths of every DEM of the campaign, in run order; `load(file)` gives the Dem of a file."""
    if not spec.dems:
        dem = load(str(spec.config.dem_path()))
        return [PathGroup(spec.config.terrain.dem_file, None, tuple(spec_lines(spec, dem)))]
    return [PathGroup(e.name, e.key, tuple(_lines(e.paths_kind, e.paths_args, load(e.file),
                                                  spec.seed if e.key is None else dem_paths_seed(spec.seed, e.key),
                                                  e.where, spec.source)))
            for e in spec.dems]


def _lines(kind: str, a: dict, dem, seed: int, where: str, src: str) -> list[np.ndarray]:
    """The paths of one paths mapping (set at `where` of the file `src`) on `dem`."""
    if kind == "random":
        return random_paths(dem, a["count"], seed, a["length_m"], a["margin_m"])
    if kind == "grid":
        return grid_paths(dem, a["rows"], a["cols"], a["heading_deg"], a["length_m"], a["margin_m"], src,
                          f"{where}.grid")
    if kind == "survey":
        from ...core.mission.survey import lawnmower, load_survey

        plan = lawnmower(load_survey(a["file"], dem), dem)
        return [np.asarray(leg.waypoints, dtype=float) for leg in plan.legs]
    lines = [np.asarray(line, dtype=float) for line in a["lines"]]
    xmin, xmax, ymin, ymax = dem.extent
    for i, line in enumerate(lines):
        out = np.flatnonzero((line[:, 0] < xmin) | (line[:, 0] > xmax) | (line[:, 1] < ymin) | (line[:, 1] > ymax))
        if out.size:
            raise ConfigError(f"{src}: {where}.waypoints[{i}]: point {int(out[0])} {line[out[0]].tolist()} "
                              f"is outside the DEM {dem.source} ({dem._describe_extent()})")
    return lines


def random_paths(dem, count: int, seed: int, length_m: float, margin_m: float) -> list[np.ndarray]:
    """`count` straight paths (2, 2) in DEM coordinates (module docstring, paths: random)."""
    rng = np.random.default_rng(seed)
    xmin, xmax, ymin, ymax = dem.extent
    sx, sy = dem.local_frame().scales
    mx, my = margin_m / sx, margin_m / sy
    if xmax - xmin <= 2 * mx or ymax - ymin <= 2 * my:
        raise ValueError(f"{dem.source}: DEM is too small for paths with a {margin_m} m margin")
    paths = []
    for _ in range(1000 * count):
        if len(paths) == count:
            break
        x0, y0 = rng.uniform(xmin + mx, xmax - mx), rng.uniform(ymin + my, ymax - my)
        heading = rng.uniform(0.0, 2.0 * math.pi)
        local = dem.local_frame(x0, y0)
        x1, y1 = local.inverse(length_m * math.sin(heading), length_m * math.cos(heading))
        if xmin + mx <= x1 <= xmax - mx and ymin + my <= y1 <= ymax - my:
            paths.append(np.array([[x0, y0], [float(x1), float(y1)]]))
    if len(paths) < count:
        raise ValueError(f"{dem.source}: found only {len(paths)} of {count} paths of {length_m} m inside the DEM")
    return paths


def grid_paths(dem, rows: int, cols: int, heading_deg: float, length_m: float, margin_m: float,
               source: str = "grid", where: str = "campaign.paths.grid") -> list[np.ndarray]:
    """rows x cols straight paths of one heading whose centres sit on a regular grid (module docstring)."""
    xmin, xmax, ymin, ymax = dem.extent
    frame = dem.local_frame()
    sx, sy = frame.scales
    psi = math.radians(heading_deg)
    # half the path's extent in DEM units, so both ends of every path keep the margin
    hx, hy = 0.5 * length_m * abs(math.sin(psi)) / sx, 0.5 * length_m * abs(math.cos(psi)) / sy
    lo_x, hi_x = xmin + margin_m / sx + hx, xmax - margin_m / sx - hx
    lo_y, hi_y = ymin + margin_m / sy + hy, ymax - margin_m / sy - hy
    if lo_x > hi_x or lo_y > hi_y:
        raise ConfigError(f"{source}: {where}: a {length_m} m path at {heading_deg} deg with a "
                          f"{margin_m} m margin does not fit on the DEM {dem.source}")
    paths = []
    for i in range(rows):
        cy = lo_y + (i + 0.5) * (hi_y - lo_y) / rows
        for j in range(cols):
            cx = lo_x + (j + 0.5) * (hi_x - lo_x) / cols
            local = dem.local_frame(cx, cy)
            d = 0.5 * length_m
            x, y = local.inverse(np.array([-d * math.sin(psi), d * math.sin(psi)]),
                                 np.array([-d * math.cos(psi), d * math.cos(psi)]))
            line = np.column_stack([x, y])
            if np.any((line[:, 0] < xmin) | (line[:, 0] > xmax) | (line[:, 1] < ymin) | (line[:, 1] > ymax)):
                raise ConfigError(f"{source}: {where}: path at row {i}, col {j} leaves the DEM "
                                  f"{dem.source}; use a larger margin_m")
            paths.append(line)
    return paths


def expand_runs(spec: CampaignSpec, lines: list[np.ndarray]) -> list[dict]:
    """Every run of a campaign without campaign.dems over `lines` (spec_lines), in run order."""
    return expand_groups(spec, [PathGroup(spec.config.terrain.dem_file, None, tuple(lines))])


def expand_groups(spec: CampaignSpec, groups: list[PathGroup]) -> list[dict]:
    """Every run of the campaign (path_groups) as plain data (the argument of campaign.fly), in run order."""
    configs = {s.name: apply_setting(spec.config, s) for s in spec.settings}
    tasks = []
    n_rep, n_set = spec.replicates, len(spec.settings)
    path = 0
    for g in groups:
        group_configs = configs if g.key is None else {  # this DEM, named as in the campaign's folder
            name: c.replace(terrain=dataclasses.replace(c.terrain, dem_file=g.dem), base_dir=Path(spec.folder))
            for name, c in configs.items()}
        for i, line in enumerate(g.lines):
            for j in range(n_rep):
                seed = run_seed(spec.seed, i, j, g.key) if isinstance(spec.seeds, int) else spec.seeds[j]
                for k, s in enumerate(spec.settings):
                    cfg = group_configs[s.name]
                    cfg = cfg.replace(truth=dataclasses.replace(cfg.truth, seed=seed))
                    tasks.append({"run": (path * n_rep + j) * n_set + k, "path": path, "replicate": j, "seed": seed,
                                  "setting": s.name, "design": s.design, "dem": g.dem, "tick_budget": s.tick_budget,
                                  "overrides": s.overrides_text(), "waypoints": np.asarray(line, dtype=float),
                                  "config": cfg, "config_sha": config_digest(cfg)})
            path += 1
    return tasks
