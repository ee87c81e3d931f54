"""A study over a grid (``matsm sweep CONFIG``): an experiment played at every point, each
point trained and played once, cached and resumable, its results kept as it completes.

A sweep config names the experiment (``table1`` or ``box-bumper``: any of ``EXPERIMENTS``, a
module with the interface below), the experiment config every point starts from (``config``),
and a grid of dotted field names to lists of values:

* a field of the experiment config (``rollouts``, ``planner.iterations``);
* a field of one of its run configs (``tsm.train.epochs``, ``single_step.data.episodes``;
  box bumper's ``conditional.*``, ``disentangled.*``), or of all (``models.data.episodes``:
  the models' data budget).

``fixed`` sets fields the same way for every point (``rollouts``, ``prey``).

Every combination is one point, named by its values (``episodes=1000,epochs=10``; a grid
that lists a value twice is refused). The driver resolves every config before any work
(``plan``). The sweep is a graph: each distinct run config is trained once, in a folder named
by its content (``OUT/models/tsm-HASH``), and the points that use it follow it (every point of
a grid over ``rollouts``, the single-step model of a grid over the TSM's epochs); a killed
sweep resumes each run where it stopped (``matsm.models.train``). A finished point has its
``point.json``, which records its resolved configs: it is not played again while they hash the
same (``key``), whatever its name.

Each point's result files (the experiment's, such as ``table1.{json,md,csv,png}``, and
``point.json``; no checkpoints)
are copied to ``results/POINT/`` as it completes, and with ``commit`` committed to git,
so that a study that runs for days loses no finished point when its machine goes.
``sweep.{json,md,png}`` (in ``results/``, committed with the points; ``matsm sweep
--summary`` writes them from the finished points alone, playing none) summarise the points:
for Table 1, per row, ours minus single step with its paired interval, the verdict, the
headroom to the true-physics ceiling, each model's plans through the wall, and each model's
predicted against achieved plan cost; and with ``target``, the extrapolation to it; for box
bumper, each model's predicted and executed reach and their paired difference.

With ``ray`` (an address, or ``"local"`` for a Ray instance of ``cpus`` CPUs on this machine,
whatever cluster the environment names) the graph runs as Ray tasks of ``cpus`` CPUs and
``memory_gb`` each, XLA's threads limited to them: a training task gets its resolved run
config (and its data file's bytes) and returns the finished run folder's, which the driver
keeps in its own ``OUT/models`` and hands, as an object, to the points that use it; a point
task gets its resolved experiment config and those objects and returns its result files'
bytes, which the driver writes and commits. So workers read no config file and share no disk
with the driver (each works in its own temporary folder). A task whose worker dies is
submitted again, up to ``retries`` times, with one line each; a point that fails for good is
one line, the others go on, and the sweep ends with them listed (exit status 1).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import itertools
import json
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from matsm.config import ConfigError, from_dict, load_toml, merge, to_dict
from matsm.io import atomic_path

# The experiments a sweep plays: each module's MODELS (its config's run-config fields), preflight,
# models_of (run_models' models from the trained folders), run_models, write and summary (a point in numbers).
EXPERIMENTS = {"table1": "matsm.experiments.table1", "box-bumper": "matsm.experiments.box_bumper"}
RESULT_SUFFIXES = (".json", ".md", ".csv", ".png")


@dataclass(frozen=True)
class SweepConfig:
    experiment: str = "table1"
    config: str = "configs/table1_medium.toml"  # the experiment config every point starts from
    out: str = "runs/sweep"  # points' outputs and the models' runs
    results: str = ""  # where each finished point's result files are copied (default: OUT/results)
    commit: bool = False  # git-commit each point's results as it completes
    grid: dict = field(default_factory=dict)  # dotted field -> list of values
    fixed: dict = field(default_factory=dict)  # dotted field -> one value, for every point (not in its name)
    cpus: int = 2  # per task, on Ray (XLA's threads follow)
    memory_gb: float = 0.0  # per task, on Ray (0: not reserved)
    retries: int = 2  # per task, on Ray, where its worker dies
    target: dict = field(default_factory=dict)  # dotted field -> the paper's value (extrapolate)

    def __post_init__(self):
        if self.experiment not in EXPERIMENTS:
            raise ValueError(f"unknown experiment {self.experiment!r}; sweeps run {', '.join(EXPERIMENTS)}")
        if not self.grid:
            raise ValueError("grid is empty: name at least one field and its values")
        for key, values in self.grid.items():
            if not isinstance(values, list) or not values:
                raise ValueError(f"grid.{key}: expected a non-empty list of values, got {values!r}")
            seen = [json.dumps(v, sort_keys=True) for v in values]
            if len(set(seen)) < len(seen):
                raise ValueError(f"grid.{key} lists {', '.join(sorted({v for v in seen if seen.count(v) > 1}))} "
                                 "more than once")
        if set(self.grid) & set(self.fixed):
            raise ValueError(f"fields both in grid and fixed: {', '.join(sorted(set(self.grid) & set(self.fixed)))}")
        if self.cpus < 1 or self.memory_gb < 0 or self.retries < 0:
            raise ValueError("cpus must be positive, memory_gb and retries >= 0")
        if set(self.target) - set(self.grid):
            raise ValueError(f"target fields not in the grid: {', '.join(sorted(set(self.target) - set(self.grid)))}")

    @property
    def results_dir(self) -> Path:
        return Path(self.results or Path(self.out) / "results")

    @property
    def module(self) -> Any:
        return importlib.import_module(EXPERIMENTS[self.experiment])

    @property
    def model_keys(self) -> tuple[str, ...]:
        """The grid prefixes that vary run configs: each run-config field, and ``models`` for all."""
        return (*self.module.MODELS, "models")


def load(path: str | Path, **overrides) -> SweepConfig:
    """A SweepConfig from a TOML file; keyword arguments that are not None replace its fields.

    Args:
        path: the TOML file (a ``base`` file that it names is merged under it).
        **overrides: top-level fields to replace (the command line's options); None leaves the file's.

    Returns:
        The config, checked.
    """
    return load_toml(SweepConfig, path, **overrides)


def points(cfg: SweepConfig) -> list[dict]:
    """Every combination of the grid's values, in the grid's order.

    Args:
        cfg: the sweep config.

    Returns:
        One dict per point, each grid field to its value.
    """
    keys = list(cfg.grid)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(cfg.grid[k] for k in keys))]


def name(values: dict) -> str:
    """A point's folder name: its values by their fields' last names (``episodes=1000``).

    Args:
        values: a point's grid values, by dotted field.

    Returns:
        The name; where two fields share a last name, every field by its full name, dots as underscores.
    """
    short = [k.rsplit(".", 1)[-1] for k in values]
    keys = short if len(set(short)) == len(short) else [k.replace(".", "_") for k in values]
    return ",".join(f"{k}={v}" for k, v in zip(keys, values.values()))


def nested(flat: dict) -> dict:
    """{"a.b": 1} -> {"a": {"b": 1}}.

    Args:
        flat: values by dotted field name.

    Returns:
        The same values in nested dicts.
    """
    out: dict = {}
    for key, value in flat.items():
        *path, last = key.split(".")
        node = out
        for part in path:
            node = node.setdefault(part, {})
        node[last] = value
    return out


def merged(config, flat: dict, where: str):
    """A config dataclass with dotted fields replaced (checked as a config file would be).

    Args:
        config: a config dataclass.
        flat: new values by dotted field name.
        where: what an error names first (the config file, and which run config).

    Returns:
        A new config of the same class.
    """
    return from_dict(type(config), merge(to_dict(config), nested(flat)), where=where)


def run_configs(cfg: SweepConfig, exp, values: dict) -> dict:
    """The point's run configs, by the experiment field that names each, with the grid's
    (and the fixed) model fields applied and ``out`` the folder their content names.

    Args:
        cfg: the sweep config.
        exp: the point's experiment config, whose fields of ``MODELS`` name the run-config files.
        values: the point's grid values (over ``fixed``'s).

    Returns:
        Per field of the experiment's ``MODELS``, its ``RunConfig`` with ``out`` ``OUT/models/FIELD-HASH``.
    """
    from matsm.models.config import load_config

    values = cfg.fixed | values
    out = {}
    for which in cfg.module.MODELS:
        flat = {k.split(".", 1)[1]: v for k, v in values.items() if k.split(".", 1)[0] in (which, "models")}
        rc = merged(load_config(getattr(exp, which)), flat, f"{cfg.config}: {which}")
        content = json.dumps({k: v for k, v in to_dict(rc).items() if k != "out"}, sort_keys=True)
        digest = hashlib.sha256(content.encode()).hexdigest()[:12]
        out[which] = dataclasses.replace(rc, out=str(Path(cfg.out) / "models" / f"{which}-{digest}"))
    return out


def experiment_config(cfg: SweepConfig, values: dict):
    """The point's experiment config: the base with the grid's experiment fields applied.

    Args:
        cfg: the sweep config.
        values: the point's grid values (over ``fixed``'s; the run-config fields left to ``run_configs``).

    Returns:
        The experiment config, checked by its module's ``preflight``, with ``out`` ``OUT/points/NAME``.

    Raises:
        ConfigError: when a Table 1 point's columns leave out ``single_step``.
    """
    flat = {k: v for k, v in (cfg.fixed | values).items() if k.split(".", 1)[0] not in cfg.model_keys}
    exp = merged(cfg.module.load(cfg.config), flat, str(cfg.config))
    cfg.module.preflight(exp)  # the run configs' envs and kinds, before any work
    if cfg.experiment == "table1" and "single_step" not in exp.columns:
        raise ConfigError(f"{cfg.config}: a sweep compares ours with single_step; columns must hold both")
    return dataclasses.replace(exp, out=str(Path(cfg.out) / "points" / name(values)))


@dataclass(frozen=True)
class Point:
    """A point resolved by the driver: its grid values, experiment config and run configs."""

    values: dict
    experiment: Any
    runs: dict

    @property
    def name(self) -> str:
        return name(self.values)

    @property
    def key(self) -> str:
        return key(type(self.experiment), to_dict(self.experiment), {w: to_dict(rc) for w, rc in self.runs.items()})


def key(kind: type, experiment: dict, runs: dict) -> str:
    """A point's hash: of its experiment (a ``kind``) and run configs as their classes read them
    (defaults of fields added since filled in), their folders left out.

    Args:
        kind: the experiment's config class.
        experiment: its config as a dict (``to_dict``'s, or a point.json's).
        runs: each run config as a dict, by the experiment field that names it.

    Returns:
        The hash, 16 hex digits of SHA-256.
    """
    from matsm.models.config import RunConfig

    def content(cls, d: dict) -> dict:
        return {k: v for k, v in to_dict(from_dict(cls, d, where="point.json")).items() if k != "out"}
    blob = {"experiment": content(kind, experiment),
            "runs": {w: content(RunConfig, d) for w, d in runs.items()}}
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:16]


def plan(cfg: SweepConfig) -> list[Point]:
    """Every point's configs resolved before any work (a bad field fails here, in one line), and
    with ``commit`` the results folder inside a git work tree.

    Args:
        cfg: the sweep config.

    Returns:
        The points, in the grid's order.

    Raises:
        ConfigError: when ``commit`` is set and the results folder is not inside a git work tree.
    """
    out = []
    for values in points(cfg):
        exp = experiment_config(cfg, values)
        out.append(Point(values, exp, run_configs(cfg, exp, values)))
    if cfg.commit:
        where = next(p for p in [cfg.results_dir, *cfg.results_dir.absolute().parents] if p.exists())
        inside = subprocess.run(["git", "-C", str(where), "rev-parse", "--is-inside-work-tree"], capture_output=True)
        if inside.returncode:
            raise ConfigError(f"commit = true, but {cfg.results_dir} is not inside a git work tree (set commit = "
                              "false, or results to a folder of a repository)")
    return out


def check(cfg: SweepConfig) -> list[dict]:
    """``plan``'s checks; the points' grid values.

    Args:
        cfg: the sweep config.

    Returns:
        The grid values of every point, in order.
    """
    return [p.values for p in plan(cfg)]


def play_point(point: Point, folders: dict, progress: bool = True) -> dict:
    """Play a point's experiment on its trained models ({which: run folder}), and return its
    result files {name: bytes} (``point.json``, with its summary, among them).

    Args:
        point: the point, resolved.
        folders: its finished run folders, by the experiment field that names each.
        progress: whether to show the experiment's progress bar.

    Returns:
        The bytes of its result files, by file name.
    """
    exp = point.experiment
    module = importlib.import_module(type(exp).__module__)
    result = module.run_models(exp, module.models_of(folders), progress)
    module.write(result, exp.out)
    record = {"point": point.name, "values": point.values, "key": point.key, "experiment": to_dict(exp),
              "runs": {w: to_dict(rc) for w, rc in point.runs.items()}, "summary": module.summary(result)}
    with atomic_path(Path(exp.out) / "point.json") as tmp:
        tmp.write_text(json.dumps(record, indent=2))
    return {p.name: p.read_bytes() for p in sorted(Path(exp.out).iterdir()) if p.suffix in RESULT_SUFFIXES}


def keep(cfg: SweepConfig, point: str, files: dict) -> Path:
    """Write a finished point's result files to ``results/POINT`` and commit them if asked.

    Args:
        cfg: the sweep config (its results folder and ``commit``).
        point: the point's name.
        files: the bytes of its result files, by file name (``play_point``'s).

    Returns:
        The folder written.
    """
    folder = cfg.results_dir / point
    folder.mkdir(parents=True, exist_ok=True)
    for fname, data in files.items():
        with atomic_path(folder / fname) as tmp:
            tmp.write_bytes(data)
    commit(cfg, folder, f"point {point}")
    return folder


def commit(cfg: SweepConfig, folder: Path, what: str) -> None:
    """With ``commit``, git-commit what is new in ``folder`` (nothing else).

    Args:
        cfg: the sweep config (its ``commit``; its ``out`` names the commit).
        folder: the folder whose new files are committed.
        what: the end of the commit message (``point NAME``).
    """
    if cfg.commit:
        git = ["git", "-C", str(folder)]
        try:
            subprocess.run([*git, "add", "."], check=True, capture_output=True)
            if subprocess.run([*git, "diff", "--cached", "--quiet", "--", "."]).returncode:  # something new
                subprocess.run([*git, "commit", "-q", "-m", f"sweep {Path(cfg.out).name}: {what}", "--", "."],
                               check=True, capture_output=True)
        except subprocess.CalledProcessError as err:  # the results are written; only the commit failed
            said = err.stderr.decode(errors="replace").strip().splitlines()
            raise OSError(f"git could not commit {folder} ({said[-1] if said else err}); the results are "
                          "there: commit them by hand") from None


def done(cfg: SweepConfig, point: Point) -> dict | None:
    """A finished point's point.json (in its results) where its configs hash as ``point``'s; else None.

    Args:
        cfg: the sweep config (its results folder).
        point: the point, resolved.

    Returns:
        The point.json's record, or None.
    """
    path = cfg.results_dir / point.name / "point.json"
    if not path.exists():
        return None
    record = json.loads(path.read_text())
    try:
        same = key(type(point.experiment), record["experiment"], record["runs"]) == point.key
    except (KeyError, TypeError, ValueError):  # a point.json of another shape, or configs that no longer load
        same = False
    return record if same else None


def models(todo: list[Point]) -> dict[str, Any]:
    """The distinct run configs of the points, by their folders (named by their content).

    Args:
        todo: the points to play.

    Returns:
        Each distinct run config, by its folder.
    """
    return {rc.out: rc for p in todo for rc in p.runs.values()}


def run(cfg: SweepConfig, ray: str | None = None, progress: bool = True) -> dict:
    """Every point not yet finished, locally in order (each model first) or as a Ray task graph;
    then the summary, with the points that failed for good on Ray (``failed``; each said in one
    line, the others kept).

    Args:
        cfg: the sweep config.
        ray: a Ray address (``local``, ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT``), or None to play here.
        progress: whether to show progress bars.

    Returns:
        ``summarize``'s result, with ``failed`` the names of the points that failed for good (none locally).
    """
    todo = [p for p in plan(cfg) if done(cfg, p) is None]
    failed: list[str] = []
    if ray is None:
        from matsm.experiments.runs import trained

        folders = {out: trained(rc, progress) for out, rc in models(todo).items()}
        for p in todo:
            keep(cfg, p.name, play_point(p, {w: folders[rc.out] for w, rc in p.runs.items()}, progress))
    elif todo:
        from matsm.experiments import cluster

        try:
            failed = cluster.run(cfg, todo, models(todo), ray, keep, play_point, progress)
        finally:
            cluster.disconnect()
    return summarize(cfg) | {"failed": failed}


def summarize(cfg: SweepConfig) -> dict:
    """The sweep's finished points (the others left out) and the extrapolation through them.

    Args:
        cfg: the sweep config.

    Returns:
        The config as a dict, the finished points' records (their point.json) and ``extrapolate``'s.
    """
    result = {"config": to_dict(cfg), "points": [r for p in plan(cfg) if (r := done(cfg, p))]}
    return result | {"extrapolation": extrapolate(result)}


def extrapolate(result: dict) -> dict:
    """Ours minus single step at the paper's budget (``target``), per row: a line in log10 of
    the grid's first field through the points at the largest value of every other field,
    weighted by the inverse squared standard errors (from each paired 95% interval), its
    value and standard error at the target's first field; and, for every target field, how
    many times the grid's largest value it is. {} without a target or two such points.

    Args:
        result: the config as a dict and the finished points' records (``summarize``'s).

    Returns:
        Along which field, at which values of the others, how far beyond the grid the target lies, and per
            row the line's slope a decade and its value at the target, each with its standard error.
    """
    import numpy as np

    cfg = result["config"]
    if cfg["experiment"] != "table1":  # a line through Table 1's ours minus single step
        return {}
    first, target = next(iter(cfg["grid"])), cfg["target"]
    top = {k: max(v) for k, v in cfg["grid"].items() if k != first}
    line = [p for p in result["points"] if all(p["values"][k] == v for k, v in top.items())]
    if first not in target or len({p["values"][first] for p in line}) < 2:
        return {}
    out = {"along": first, "at": top, "beyond": {k: target[k] / max(cfg["grid"][k]) for k in target}, "rows": {}}
    for row in line[0]["summary"]["rows"]:
        x = np.log10([p["values"][first] for p in line])
        y = np.array([p["summary"]["rows"][row]["ours_minus_single_step"] for p in line])
        se = np.array([np.diff(p["summary"]["rows"][row]["ci"])[0] / 3.92 for p in line])
        a = np.stack([np.ones_like(x), x], 1) / se[:, None]
        cov = np.linalg.inv(a.T @ a)
        coef = cov @ a.T @ (y / se)
        at = np.array([1.0, np.log10(target[first])])
        out["rows"][row] = {"slope_per_decade": float(coef[1]), "slope_se": float(np.sqrt(cov[1, 1])),
                            "value": float(at @ coef), "se": float(np.sqrt(at @ cov @ at))}
    return out


def markdown(result: dict) -> str:
    """The sweep's summary as markdown: for Table 1 a table of every point and row (ours minus single step
    with its interval, MDE, n and verdict, the headroom, the plans through the wall and predicted minus achieved
    cost) and the extrapolation; for box bumper ``box_bumper_markdown``'s.

    Args:
        result: ``summarize``'s (or ``run``'s) result.

    Returns:
        The markdown.
    """
    from matsm.experiments import table1

    cfg = result["config"]
    if cfg["experiment"] == "box-bumper":
        return box_bumper_markdown(result)
    lines = [f"# Sweep of {cfg['experiment']} from {cfg['config']}", "",
             "Per point and row of the headline prey: ours minus single step, paired, with its 95% interval and "
             "minimal detectable difference (80% power); the verdict against the paper's difference; the "
             "headroom single step leaves to the true-physics ceilings; each model's plans through the wall, and "
             "its predicted minus achieved plan cost (negative: the plans promise more than they achieve).", "",
             "| point | start | ours - single step [95% CI] | MDE | n | verdict | headroom (oracle actions / prior) | "
             "through the wall (ours / single step) | predicted - achieved (ours / single step) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for p in result["points"]:
        s = p["summary"]
        for row, r in s["rows"].items():
            room = " / ".join(f"{r[k]:+.3f}" for k in (f"headroom_{c}" for c in table1.CEILINGS) if k in r)
            lines.append(f"| {p['point']} | {row.replace('_', ' ')} | {r['ours_minus_single_step']:+.3f} "
                         f"[{r['ci'][0]:+.3f}, {r['ci'][1]:+.3f}] | {r['mde']:.3f} | {r['n']} | "
                         f"{s['claim'][row]['single_step']} | {room} | {s['through_wall']['ours']:.0%} / "
                         f"{s['through_wall']['single_step']:.0%} | {s['predicted_minus_achieved']['ours']:+.1f} / "
                         f"{s['predicted_minus_achieved']['single_step']:+.1f} |")
    ex = result.get("extrapolation")
    if ex:
        beyond = ", ".join(f"{k} {v:g}x" for k, v in ex["beyond"].items())
        lines += ["", f"Extrapolated to the paper's budget (beyond the grid's largest: {beyond}): ours minus single "
                  f"step on a line in log10 {ex['along']} through the points at "
                  + ", ".join(f"{k} = {v}" for k, v in ex["at"].items()) + " (weighted by their intervals): "
                  + "; ".join(f"{row.replace('_', ' ')} {r['value']:+.3f} ± {r['se']:.3f} (slope "
                              f"{r['slope_per_decade']:+.3f} ± {r['slope_se']:.3f} a decade)"
                              for row, r in ex["rows"].items())
                  + ". A line through few points, and no extrapolation along the other fields: read it as a trend."]
    return "\n".join(lines) + "\n"


def box_bumper_markdown(result: dict) -> str:
    """A box-bumper sweep's summary as markdown: per point each model's predicted and executed reach,
    and the disentangled model's minus the conditional one's, paired, with its verdict.

    Args:
        result: ``summarize``'s (or ``run``'s) result.

    Returns:
        The markdown.
    """
    cfg = result["config"]
    lines = [f"# Sweep of box-bumper from {cfg['config']}", "",
             "Per point: how often x's first worst-case plan predicts reaching the goal and how often x reaches it, "
             "on each model; the disentangled model's reach minus the conditional one's, paired, and its verdict.",
             "", "| point | conditional: predicted / executed | disentangled: predicted / executed | "
             "disentangled - conditional [95% CI] | n | verdict |", "|---|---|---|---|---|---|"]
    for p in result["points"]:
        s, m = p["summary"], p["summary"]["models"]
        lines.append(f"| {p['point']} | {m['conditional']['predicted']:.0%} / {m['conditional']['executed']:.0%} | "
                     f"{m['disentangled']['predicted']:.0%} / {m['disentangled']['executed']:.0%} | "
                     f"{s['disentangled_minus_conditional']:+.2f} [{s['ci'][0]:+.2f}, {s['ci'][1]:+.2f}] | {s['n']} | "
                     f"{s['claim']['disentangled_reaches_more']} |")
    return "\n".join(lines) + "\n"


def plot(result: dict, out) -> Path:
    """Ours minus single step (paired 95% interval) against the grid's first field, one line
    per row and combination of the other fields.

    Args:
        result: a Table 1 sweep's ``summarize`` result.
        out: the folder.

    Returns:
        The path of sweep.png.
    """
    import numpy as np

    from matsm.experiments import table1
    from matsm.plot import plt, save_figure

    grid = result["config"]["grid"]
    first = next(iter(grid))
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    series: dict = {}
    for p in result["points"]:
        rest = ",".join(f"{k.rsplit('.', 1)[-1]}={v}" for k, v in p["values"].items() if k != first)
        for row, r in p["summary"]["rows"].items():
            series.setdefault(f"{row.replace('_', ' ')} {rest}".strip(), []).append(
                (p["values"][first], r["ours_minus_single_step"], *r["ci"]))
    log = all(isinstance(v, (int, float)) and v > 0 for v in grid[first]) and len(grid[first]) > 1
    for i, (label, pts) in enumerate(series.items()):
        x, y, lo, hi = (np.array(v, float) for v in zip(*sorted(pts)))
        shift = (i - (len(series) - 1) / 2) * 0.02  # side by side, not on top of each other
        ax.errorbar(x * 10 ** shift if log else x + shift, y, [y - lo, hi - y], fmt="o-", ms=3, capsize=3,
                    label=label)
    ax.axhline(0.0, color="black", lw=0.8)
    for row, ls in zip(table1.ROWS, ("--", ":")):
        ax.axhline(table1.paper_effect(row, "single_step"), color="0.5", lw=0.8, ls=ls,
                   label=f"the paper's, {row.replace('_', ' ')}")
    if log:
        ax.set_xscale("log")
        ax.set_xlim(min(grid[first]) / 1.5, max(grid[first]) * 1.5)
        ax.set_xticks(grid[first], [f"{v:,}" for v in grid[first]])
        ax.minorticks_off()
    ax.set_xlabel(first)
    ax.set_ylabel("ours minus single step (lower: ours better)")
    ax.legend(fontsize=7)
    return save_figure(fig, Path(out) / "sweep.png")


def write(result: dict, out: str | Path) -> list[Path]:
    """sweep.{json,md} in out, and for Table 1 sweep.png (``plot``).

    Args:
        result: ``summarize``'s (or ``run``'s) result.
        out: the folder.

    Returns:
        Every path written.
    """
    from matsm.experiments import report

    figures = (plot,) if result["config"]["experiment"] == "table1" else ()
    return report.write(out, "sweep", result, markdown(result), figures=figures)

