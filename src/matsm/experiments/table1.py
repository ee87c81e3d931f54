"""The paper's Table 1 and Figure 3: MPC in safe-zone predator-prey (Section 5.1).

The predator is controlled by one of three policies, the table's columns:

* ``ours``: MPC with Algorithm 1 on the TSM (the paper's conditional model: with the
  agents' independent dynamics it factorizes into one TSM for both agents, our ``tsm``
  model), max-min selection, the paper's N, m, k;
* ``single_step``: the same MPC and planner budget over action sequences of the
  single-step MLP, trained on the same data;
* ``random``: the exploration policy that collected the data, acting as the predator.

Rows are the starts: ``same_side`` (both left of the wall) and ``different_sides``
(predator left, prey right), each with the env's start jitter. Every cell runs the same
``rollouts`` start states and episode keys (fixed by ``seed``), so the columns differ only
in the predator's policy.

The metric, for one episode of T = 50 steps: the mean over the steps t = 1..T at which
the prey is outside the safe zone of the predator-prey distance at t (an episode in which
the prey never leaves the zone has none and is left out; the output counts them). Lower
is better. The paper's caption calls it the "average distance to prey"; its text, "the
sum of distances to the prey, as long as the prey is not in the safe zone": we average.

The paper does not say how its prey moved. The headline table's prey is the first of
``prey``; by default the ``planner`` prey (MPC on ours, with the mirrored objective: a
learned adversary, the same in every column), whose baseline columns (random, single step)
come nearest the paper's. The table is also reported against the scripted ``evader``
(flee the predator, head for the safe zone), the ``exploration`` prey (semi-random) and the
``mirror`` prey, which plays the column's own policy: the same planner on the same model
kind as the predator (random against random, each oracle against itself).

Ceilings (in ``columns`` by default): two more predators plan with the same planner and budget on the
true physics (``matsm.planning.oracle``): ``oracle_actions`` over raw actions (the
single-step planner's search space) and ``oracle_prior`` over the TSM's latents and
decoded actions (ours'). The headroom is single step minus a ceiling; ours' share of it,
how much of that ours closes.

Statistics (``matsm.experiments.stats``): every cell's mean, sd and IQM with bootstrap 95%
intervals; every column against ours paired, episode by episode (the same starts and
keys), with the paired difference's interval, the paired t-test, Wilcoxon's signed-rank
test, Welch's unpaired test (the paper's kind), and the minimal detectable difference at
80% power. The claim, per row and baseline: ours minus the baseline lies below 0, decided by
``stats.verdict``'s one rule against the paper's difference.

Figure 3: (a, b) from the first different-sides start of the headline table, each model's
first plan, predicted (dashed) against the episode executed (solid), and (c) the TSM's
worst-case (max-min) and best-case (cooperative) predictions from the same start. With it,
how often a model's plan takes the predator through the wall, over every plan of every
cell: deeper into the wall than any executed step of the whole experiment went (the soft
contact lets centres sink in a little; a predicted path deeper than reality ever goes is
impossible). The paper draws (a, b) in plain predator-prey; ours are the table's own
safe-zone episodes, whose physics is the same.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from matsm.data import policy_of
from matsm.envs import PredatorPrey, config_of, make
from matsm.envs.config import SAFE_ZONE
from matsm.experiments import report, stats
from matsm.experiments.gauges import depth_limit, episode_plan_gauges, summarize
from matsm.experiments.runs import pair, trained_pair
from matsm.planning import PlannerConfig, plan
from matsm.planning.episode import play, starts
from matsm.planning.mpc import Planner, zero_sum
from matsm.planning.oracle import CEILINGS, TruePhysics
from matsm.planning.policies import Evader, Explore
from matsm.progress import progress_bar

ROWS = ("same_side", "different_sides")
COLUMNS = ("ours", "single_step", "random")
PREY = ("planner", "evader", "exploration", "mirror")
PAPER = {"same_side": {"ours": 0.7204, "single_step": 0.9223, "random": 1.5512},
         "different_sides": {"ours": 0.9486, "single_step": 1.2537, "random": 1.7213}}


MODELS = ("tsm", "single_step")  # the config's run-config fields


@dataclass(frozen=True)
class Table1Config:
    """One Table 1 experiment. The model configs are trained first unless their runs are finished."""

    out: str = "runs/table1"
    tsm: str = "configs/predator_prey_tsm.toml"  # run config of ours (model "tsm")
    single_step: str = "configs/predator_prey_single_step.toml"  # and of the baseline, on the same data
    rollouts: int = 20  # per cell (paper: 20)
    steps: int = 50  # per episode (paper: 50, as in the data)
    seed: int = 0  # of the start states and episode keys
    prey: tuple[str, ...] = PREY  # prey policies, one table each; the first is the headline
    planner: PlannerConfig = field(default_factory=PlannerConfig)  # N, m, k, iterations (both models)
    warm_start: bool = False  # MPC: start one restart from the previous plan, shifted
    warmup: bool = True  # H steps of the data's exploration policy before the first plan (episode.episode)
    chunk: int = 0  # rollouts per compiled batch (episode.play; 0: a cell's all at once)
    columns: tuple[str, ...] = (*COLUMNS, *CEILINGS)  # the predators played: ours and any of the others

    def __post_init__(self):
        if self.steps < 1:
            raise ValueError("steps must be positive")
        if self.chunk < 0:
            raise ValueError(f"chunk must be >= 0 (0: all rollouts at once), got {self.chunk}")
        if self.rollouts < 2:
            raise ValueError("rollouts must be at least 2 (a standard deviation needs two)")
        if not self.prey or any(p not in PREY for p in self.prey) or len(set(self.prey)) < len(self.prey):
            raise ValueError(f"prey must be distinct names among {', '.join(PREY)}, got {list(self.prey)}")
        known = (*COLUMNS, *CEILINGS)
        if "ours" not in self.columns or any(c not in known for c in self.columns) or len(set(self.columns)) < len(
                self.columns):
            raise ValueError(f"columns must be distinct names among {', '.join(known)}, ours among them (the others "
                             f"are compared with it), got {list(self.columns)}")
        if self.planner.cooperative:
            raise ValueError("the predator plays against the prey: planner.aggregate cannot be 'best'")


@dataclass(frozen=True)
class Ceiling(stats.Ceiling):
    """A ceiling column against ours, and the paired rollouts that would detect a difference
    of its headroom between ours and single step (None without headroom)."""

    rollouts_to_detect_headroom: int | None = None


def load(path: str | Path, **overrides) -> Table1Config:
    """A Table1Config from a TOML file; keyword arguments that are not None replace its fields.

    Args:
        path: the TOML file (a ``base`` file that it names is merged under it).
        **overrides: top-level fields to replace (the command line's options); None leaves the file's.

    Returns:
        The config, checked.
    """
    from matsm.config import load_toml

    return load_toml(Table1Config, path, **overrides)


def preflight(cfg: Table1Config) -> None:
    """What the configs can tell before any model trains: both run configs are of predator-prey,
    ours a TSM and the baseline single step (``ConfigError``), and a cell's episodes fit in
    memory (``matsm.io.TooLarge``).

    Args:
        cfg: the experiment config, whose run configs ``tsm`` and ``single_step`` are read.

    Raises:
        ConfigError: when a run config is not of predator-prey, or not of its model kind.
    """
    from matsm.config import ConfigError
    from matsm.envs import spec_of
    from matsm.models.config import load_config
    from matsm.planning.episode import fits_episodes

    fits_episodes(spec_of("predator_prey"), cfg.steps, cfg.rollouts)
    for path, kind in ((cfg.tsm, "tsm"), (cfg.single_step, "single_step")):
        rc = load_config(path)
        if rc.data.env not in ("predator_prey", "predator_prey_safe_zone") or rc.model != kind:
            raise ConfigError(f"{path}: Table 1 needs a {kind} model of predator-prey, not a {rc.model} model of "
                              f"{rc.data.env}")


def table_env(data_meta: dict, start: str, steps: int) -> PredatorPrey:
    """The training data's predator-prey physics with the safe zone, a named start and episodes of ``steps``.

    Args:
        data_meta: the training data's meta (its ``env`` and ``env_config``).
        start: ``same_side``, ``different_sides`` or ``random`` (uniform over free space).
        steps: the episodes' length T (the env's ``max_steps``).

    Returns:
        The env.
    """
    if data_meta["env"] not in ("predator_prey", "predator_prey_safe_zone"):
        from matsm.folder import TrainError
        raise TrainError(f"Table 1 needs models of predator-prey, these were trained on {data_meta['env']}")
    config = config_of(data_meta["env"], data_meta["env_config"])
    return PredatorPrey(dataclasses.replace(config, safe_zone=SAFE_ZONE, start=start, max_steps=steps))


def distance_outside_safe_zone(env: PredatorPrey, pos) -> jax.Array:
    """Table 1's metric: the predator's mean distance to the prey over the steps 1..T at
    which the prey is outside the safe zone (NaN if it never is).

    Args:
        env: the table's env (its safe zone).
        pos: [T + 1, 2, 2] positions of the predator and the prey, the start included (not counted).

    Returns:
        The metric, a scalar.
    """
    pos = pos[1:]
    outside = ~env.prey_safe(pos[:, 1])
    dist = jnp.linalg.norm(pos[:, 0] - pos[:, 1], axis=-1)
    return jnp.sum(jnp.where(outside, dist, 0.0)) / jnp.where(jnp.any(outside), jnp.sum(outside), jnp.nan)


def run(cfg: Table1Config, progress: bool = True) -> dict:
    """Table 1 of the config: its checks, its two models trained unless finished, then ``run_models``.

    Args:
        cfg: the experiment config.
        progress: whether to show progress bars (training, then the cells).

    Returns:
        ``run_models``' result.
    """
    preflight(cfg)
    return run_models(cfg, trained_pair(cfg.tsm, cfg.single_step, progress=progress), progress)


def run_models(cfg: Table1Config, models: tuple, progress: bool = True) -> dict:
    """Table 1 and Figure 3's data.

    Args:
        cfg: the experiment config.
        models: (tsm model, params, single-step model, params, their data), as
            ``matsm.experiments.runs.pair`` returns them.
        progress: whether to show a progress bar over the cells.

    Returns:
        The result, a dict of the config, the headline prey, the cells (``stats.Sample`` by prey, row and
            column), the comparisons (``judged``), ``PAPER``, Figure 3's data (``figure3``), the headline
            claim and ``paper_fit``.
    """
    tsm_model, tsm_params, ss_model, ss_params, data = models
    env = table_env(data.meta, "random", cfg.steps)  # the episodes' physics and reward; each row draws its own starts
    explore = policy_of(data.meta)
    every = {"ours": Planner(tsm_model, tsm_params, env.cost, cfg.planner, warm_start=cfg.warm_start),
             "single_step": Planner(ss_model, ss_params, env.cost, cfg.planner, tsm_model.horizon, cfg.warm_start),
             "random": Explore(explore),
             "oracle_actions": Planner(TruePhysics(env, steps=tsm_model.horizon), {}, env.cost, cfg.planner,
                                       warm_start=cfg.warm_start),
             "oracle_prior": Planner(TruePhysics(env, tsm_model), tsm_params, env.cost, cfg.planner,
                                     warm_start=cfg.warm_start)}
    predators = {c: every[c] for c in every if c in cfg.columns}  # in the table's order
    fixed = {"evader": Evader(env), "exploration": Explore(explore), "planner": predators["ours"]}  # its own MPC
    base = jax.random.PRNGKey(cfg.seed)
    deepest = depth_limit(env, jnp.asarray(data.obs[..., :2]))  # grown by every executed step below
    cells: dict[str, dict] = {}
    plans: dict[str, list] = {c: [] for c in ("ours", "single_step") if c in predators}
    with progress_bar("Table 1", total=len(cfg.prey) * len(ROWS) * len(predators), unit="cells",
                      enabled=progress) as bar:
        for prey in cfg.prey:
            cells[prey] = {}
            for r, row in enumerate(ROWS):
                states, keys = starts(table_env(data.meta, row, cfg.steps), jax.random.fold_in(base, r), cfg.rollouts)
                cells[prey][row] = {}
                for column, predator in predators.items():
                    opponent = predator if prey == "mirror" else fixed[prey]
                    ep = play(env, (predator, opponent), keys, states, cfg.warmup, explore, chunk=cfg.chunk)
                    deepest = jnp.maximum(deepest, depth_limit(env, ep.pos))
                    if column in plans:
                        plans[column].append(ep)
                    metric = np.asarray(jax.vmap(lambda p: distance_outside_safe_zone(env, p))(ep.pos))
                    cells[prey][row][column] = stats.sample(metric)
                    bar.advance(1, cell=f"{prey}/{row}/{column}", mean=cells[prey][row][column].mean)
    figure = figure3(cfg, env, predators, plans, deepest)
    j = judged(cells, cfg.prey[0])
    return {"config": dataclasses.asdict(cfg), "headline_prey": cfg.prey[0], "cells": cells,
            "comparisons": j["comparisons"], "paper": PAPER, "figure3": figure, "claim": j["claim"],
            "paper_fit": paper_fit(cells)}


def models_of(folders: dict) -> tuple:
    """``run_models``' models from trained run folders ({field of MODELS: folder}).

    Args:
        folders: the finished run folders of ``tsm`` and ``single_step``.

    Returns:
        (tsm model, params, single-step model, params, the TSM's data), as ``runs.pair`` returns them.
    """
    return pair(folders["tsm"], folders["single_step"])


def summary(result: dict) -> dict:
    """A Table 1 in a few numbers (a sweep's point), per row of the headline prey.

    Args:
        result: ``run_models``' (or ``rescore``'s) result.

    Returns:
        The headline prey, its claim, per row ours minus single step (its interval, MDE, n and the headroom
            to each ceiling played), and per model its plans' share through the wall and predicted minus
            achieved cost.
    """
    prey = result["headline_prey"]
    chase = result["figure3"]["chase"]
    out = {"prey": prey, "claim": result["claim"], "rows": {}}
    for row, vs in result["comparisons"][prey].items():
        ss = vs["single_step"]
        out["rows"][row] = {"ours_minus_single_step": ss.diff, "ci": list(ss.diff_ci), "mde": ss.mde,
                            "n": ss.n, **{f"headroom_{c}": vs[c].headroom for c in CEILINGS if c in vs}}
    out["through_wall"] = {m: chase[m]["gauges"]["through_wall"] for m in chase}
    out["predicted_minus_achieved"] = {m: chase[m]["gauges"]["predicted_cost"] - chase[m]["gauges"]["achieved_cost"]
                                       for m in chase}
    return out


def judged(cells: dict, headline: str) -> dict:
    """From the cells' values: every row's columns compared with ours, and the headline prey's claim.

    Args:
        cells: {prey: {row: {column: ``stats.Sample``}}}, ours among the columns.
        headline: the prey whose claim is decided.

    Returns:
        The comparisons (``compare``'s, by prey and row) and the headline prey's ``claim``.
    """
    comparisons = {prey: {row: compare(c) for row, c in rows.items()} for prey, rows in cells.items()}
    return {"comparisons": comparisons, "claim": claim(comparisons[headline])}


def paper_fit(cells: dict) -> dict:
    """Per prey, how near its baseline columns (single step, random: never ours) come to the
    paper's: the mean absolute difference of their cell means from the paper's numbers. The
    headline prey is chosen by it, on validation seeds.

    Args:
        cells: {prey: {row: {column: ``stats.Sample``}}}.

    Returns:
        Per prey, the mean absolute difference (None where no baseline column was played).
    """
    out = {}
    for prey, rows in cells.items():
        gaps = [abs(rows[row][c].mean - PAPER[row][c]) for row in ROWS for c in COLUMNS[1:] if c in rows[row]]
        out[prey] = float(np.mean(gaps)) if gaps else None
    return out


def compare(row: dict) -> dict:
    """One row's columns against ours, paired (``stats.paired``: ours minus the column), and
    for each ceiling the headroom it leaves the single-step baseline, ours' share of it, and
    the rollouts whose MDE of ours against single step lies below that headroom.

    Args:
        row: one row's cells, {column: ``stats.Sample``}, ours among them.

    Returns:
        Per column but ours, the ``stats.Paired`` of ours minus it (a ceiling's a ``Ceiling``).
    """
    ours = row["ours"].values
    out = {col: stats.paired(ours, c.values) for col, c in row.items() if col != "ours"}
    for col in CEILINGS:
        if col in row and "single_step" in row:
            room = stats.headroom(row["single_step"].mean, row["ours"].mean, row[col].mean)
            need = stats.rollouts_for(out["single_step"].sd, room.headroom) if room.headroom > 0 else None
            out[col] = Ceiling.of(out[col], room, rollouts_to_detect_headroom=need)
    return out


def paper_effect(row: str, column: str) -> float:
    """The paper's ours minus the column, in a row.

    Args:
        row: ``same_side`` or ``different_sides``.
        column: ``ours``, ``single_step`` or ``random``.

    Returns:
        The difference, from ``PAPER``.
    """
    return PAPER[row]["ours"] - PAPER[row][column]


def claim(comparisons: dict) -> dict:
    """Per row and baseline: the verdict (``stats.verdict``) of the paired ours minus the
    baseline against the paper's difference.

    Args:
        comparisons: one prey's {row: ``compare``'s}.

    Returns:
        Per row, the verdict of each baseline played (single step, random).
    """
    return {row: {c: stats.verdict(comparisons[row][c], -1, paper_effect(row, c)) for c in COLUMNS[1:]
                  if c in comparisons[row]} for row in ROWS}


def rescore(result: dict) -> dict:
    """A table's JSON (``write``'s) scored again with today's statistics from its cells'
    values: the cells, the comparisons and the claim (``matsm rescore``); plays nothing.

    Args:
        result: the table's JSON, loaded (every cell's ``values`` in it).

    Returns:
        The result with its cells as ``stats.Sample``, and its comparisons and claim decided again.
    """
    cells = {prey: {row: {col: stats.sample(c["values"]) for col, c in cols.items()} for row, cols in rows.items()}
             for prey, rows in result["cells"].items()}
    return {**result, "cells": cells, **judged(cells, result["headline_prey"])}


def figure3(cfg: Table1Config, env: PredatorPrey, predators: dict, plans: dict, deepest) -> dict:
    """The data of Figure 3 (drawn by ``matsm.plot.plot_figure3``) and the gauges of every plan.

    (a, b): the first rollout of the headline prey's different-sides row, each model's first
    plan against the executed episode. The gauges (``matsm.experiments.gauges``), over every
    plan of every cell, with the wall-depth limit the deepest that the training data or any
    executed step of the experiment went, per agent: each plan's consistency, continuity, overspeed and inside
    shares, whether it goes through the wall, and its predicted and achieved cost.
    (c): the TSM's max-min and cooperative plans from that rollout's start.

    Args:
        cfg: the experiment config (its planner and seed).
        env: the episodes' env.
        predators: {column: policy} as played; ``ours`` plans (c).
        plans: {model: its episodes, one batch per cell}, per prey then row, for ``ours`` and ``single_step``
            among the columns.
        deepest: [A] the wall-depth limit per agent.

    Returns:
        Per model (a, b) its first plan, the prey's path it was chosen against, the executed episode, the
            count of plans, the gauges and ``fidelity``; (c)'s worst and best cases (each agent's path and the
            predicted cost); the start; and ``deepest``.
    """
    row = ROWS.index("different_sides")
    chase = {}
    for name, eps in plans.items():
        ep = eps[row]  # the headline prey comes first
        measured = [episode_plan_gauges(env, zero_sum(env.cost, 0), 0, deepest, e) for e in eps]
        gauges = summarize({k: np.concatenate([np.ravel(m[k]) for m in measured]) for k in measured[0]})
        chase[name] = {"predicted": np.asarray(ep.predicted[0][0, 0, :, :2]).tolist(),
                       "predicted_prey": np.asarray(ep.against[0][0][0, 0, :, :2]).tolist(),
                       "executed": np.asarray(ep.pos[0]).tolist(),
                       "plans": int(sum(np.size(m["through_wall"]) for m in measured)),
                       "gauges": gauges, **fidelity(eps)}
    ours = predators["ours"]
    start = plans["ours"][row].pos[0, 0]
    past = plans["ours"][row].past[0]
    cases = {}
    for case in ("worst", "best"):
        pc = dataclasses.replace(cfg.planner, aggregate=case)
        p = open_loop(ours.replace(cfg=pc), zero_sum(env.cost, 0), past, jax.random.PRNGKey(cfg.seed))
        cases[case] = {"predator": np.asarray(p.x[:, :2]).tolist(), "prey": np.asarray(p.y[0][:, :2]).tolist(),
                       "cost": float(p.losses[p.i, p.j])}
    return {"chase": chase, "safe_zone": cases, "start": np.asarray(start).tolist(),
            "deepest_executed": np.asarray(deepest).tolist()}


@partial(jax.jit, static_argnames="objective")
def open_loop(planner: Planner, objective, past, key):
    """Algorithm 1 once from ``past`` [H, 2, C], both agents on ``planner``'s model (of independent dynamics).

    Args:
        planner: the ``Planner`` whose config plans and whose model rolls out either agent.
        objective: the predator's objective (static).
        past: [H, 2, C] the past steps of the predator and the prey.
        key: the PRNG key of the plan.

    Returns:
        Algorithm 1's ``Plan``, with the predator's path ``x``, the prey's (``y``, a tuple of one), the
            losses [N, m] and the chosen restart and sample.
    """
    return plan(planner.cfg, lambda z: planner.rollout(past[:, 0], z), lambda z: (planner.rollout(past[:, 1], z[0]),),
                objective, planner.shape(), key, others=1)


def fidelity(eps: list) -> dict:
    """Whether the predator does what it plans, over the episodes of every cell: the mean
    distance between each plan's first segment (its step h predicts the state h steps after
    the decision) and the executed one, and the mean magnitude of the executed actions.

    Args:
        eps: one model's ``Episode`` batches, one per cell.

    Returns:
        The mean error (``first_segment_error``) and the mean action magnitude (``action_magnitude``).
    """
    errors, actions = [], []
    for e in eps:
        r, s, _, _ = e.predicted[0].shape
        h = e.actions.shape[1] // s
        executed = e.pos[:, :-1, 0].reshape(r, s, h, 2)
        errors.append(np.asarray(jnp.linalg.norm(e.predicted[0][:, :, :h, :2] - executed, axis=-1)).ravel())
        actions.append(np.asarray(jnp.linalg.norm(e.actions[:, :, 0], axis=-1)).ravel())
    return {"first_segment_error": float(np.concatenate(errors).mean()),
            "action_magnitude": float(np.concatenate(actions).mean())}


def interval(ci) -> str:
    """A 95% interval as text, ``[lo, hi]`` to three decimals.

    Args:
        ci: (lo, hi).

    Returns:
        The text.
    """
    return f"[{ci[0]:.3f}, {ci[1]:.3f}]"


def markdown(result: dict) -> str:
    """Table 1 as markdown: the metric and planner, per prey its cells and comparisons with ours and the
    ceilings' headroom, the headline claim, each prey's fit to the paper and the gauges of every plan.

    Args:
        result: ``run_models``' (or ``rescore``'s) result.

    Returns:
        The markdown.
    """
    cfg = result["config"]
    pc = cfg["planner"]
    lines = [f"# Table 1: safe-zone predator-prey, {cfg['rollouts']} rollouts per cell (seed {cfg['seed']})", "",
             "Metric: the predator's mean distance to the prey over the steps 1..50 at which the prey is outside "
             "the safe zone (lower is better). Each cell: mean with its bootstrap 95% interval, sd, interquartile "
             "mean; each column against ours on the same starts and keys: the paired difference ours minus the "
             "column with its 95% interval, the paired t-test's and Wilcoxon's p, Welch's unpaired p (the paper's "
             "kind of test), and the paired minimal detectable difference (MDE, 80% power). Oracle columns plan "
             "on the true physics (the ceilings). Planner: N = {restarts}, m = {opponent_samples}, k = {segments}, "
             "{iterations} Adam iterations, aggregate {aggregate}{prior}{warm}.".format(
                 **pc, prior=f", prior weight {pc['prior_weight']}" if pc["prior_weight"] else "",
                 warm=", warm start" if cfg["warm_start"] else ""), ""]
    for prey, rows in result["cells"].items():
        title = "headline" if prey == result["headline_prey"] else "also"
        lines += [f"## Prey: {prey} ({title})", "",
                  "| start | predator | mean [95% CI] | sd | IQM | ours - it [95% CI] | paired t p | Wilcoxon p | "
                  "Welch p | MDE | paper |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        for row in ROWS:
            for col, c in rows[row].items():
                d = result["comparisons"][prey][row].get(col)
                vs = (f"{d.diff:+.3f} {interval(d.diff_ci)} | {d.p_t:.2g} | {d.p_wilcoxon:.2g} | "
                      f"{d.p_welch:.2g} | {d.mde:.3f}") if d else "| | | |"
                missing = f" ({c.missing} left out)" if c.missing else ""
                lines.append(f"| {row.replace('_', ' ')} | {col.replace('_', ' ')}{missing} | {c.mean:.3f} "
                             f"{interval(c.mean_ci)} | {c.std:.3f} | {c.iqm:.3f} | {vs} | "
                             f"{PAPER[row].get(col, '')} |")
        for row in ROWS:
            for col in CEILINGS:
                d = result["comparisons"][prey][row].get(col)
                if d:
                    need = d.rollouts_to_detect_headroom
                    lines.append(f"- {row.replace('_', ' ')}, ceiling {col}: headroom (single step minus it) "
                                 f"{d.headroom:+.3f}, ours' share of it {d.share:.0%}; "
                                 + (f"{need} paired rollouts detect a difference of the headroom (80% power)"
                                    if need else "no headroom to detect"))
        lines.append("")
    lines.append(f"Claim (prey {result['headline_prey']}): ours lower than each baseline, decided by the paired 95% "
                 f"interval of ours minus it ({stats.RULE}): " + "; ".join(
                     f"{row.replace('_', ' ')}: " + ", ".join(
                         f"vs {c.replace('_', ' ')} {v} (paper {paper_effect(row, c):+.3f})" for c, v in vs.items())
                     for row, vs in result["claim"].items()) + ".")
    fit = {p: f for p, f in result.get("paper_fit", {}).items() if f is not None}
    if len(fit) > 1:
        lines += ["", "How near each prey's baseline columns (single step, random) come to the paper's, the mean "
                  "absolute difference of their cell means (the headline prey is chosen by it on validation seeds): "
                  + ", ".join(f"{p} {f:.3f}" for p, f in sorted(fit.items(), key=lambda x: x[1])) + "."]
    chase = result["figure3"]["chase"]
    deepest = ", ".join(f"{d:.3f}" for d in result["figure3"]["deepest_executed"])
    lines += ["", f"Gauges of every plan of every cell (`matsm.experiments.gauges`; the wall-depth limit is the "
              f"deepest the training data or any executed step went, predator, prey: {deepest}):", "",
              "| model | plans | through the wall | consistency | continuity | overspeed steps | inside steps | "
              "predicted cost | achieved cost | first segment vs executed | action magnitude |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, v in chase.items():
        g = v["gauges"]
        lines.append(f"| {name} | {v['plans']} | {g['through_wall']:.1%} | {g['consistency']:.3f} | "
                     f"{g['continuity']:.3f} | {g['overspeed']:.1%} | {g['inside']:.1%} | {g['predicted_cost']:.2f} | "
                     f"{g['achieved_cost']:.2f} | {v['first_segment_error']:.3f} | {v['action_magnitude']:.2f} |")
    lines += ["", "Consistency: mean distance between a plan's positions and those its actions reach in the true "
              "physics from the decision's state (against the opponent's predicted actions); continuity: its "
              "first position against the true one; costs: the plan's summed cost as predicted, and with its "
              "replayed path, both against the opponent path it was chosen against."]
    return "\n".join(lines) + "\n"


def write(result: dict, out: str | Path) -> list[Path]:
    """table1.{json,csv,md,png} and figure3_{chase,safe_zone}.png in out.

    Args:
        result: ``run_models``' (or ``rescore``'s) result.
        out: the folder.

    Returns:
        Every path written.
    """
    rows = [["prey", "start", "column", "mean", "mean_lo", "mean_hi", "std", "iqm", "n", "missing", "diff_ours",
             "diff_lo", "diff_hi", "p_paired_t", "p_wilcoxon", "p_welch", "mde", "paper"]]
    for prey, cells in result["cells"].items():
        for row in ROWS:
            for col, c in cells[row].items():
                d = result["comparisons"][prey][row].get(col)
                vs = ([f"{x:.6g}" for x in (d.diff, *d.diff_ci, d.p_t, d.p_wilcoxon, d.p_welch, d.mde)] if d
                      else [""] * 7)
                rows.append([prey, row, col, f"{c.mean:.6f}", *(f"{x:.6f}" for x in c.mean_ci),
                             f"{c.std:.6f}", f"{c.iqm:.6f}", c.n, c.missing, *vs,
                             str(PAPER[row].get(col, ""))])
    return report.write(out, "table1", result, markdown(result), rows,
                        (lambda r, o: plot_table1(r, o / "table1.png"), plot_figure3))


def plot_table1(result: dict, out) -> Path:
    """Table 1 as bars: each predator's mean with its bootstrap 95% interval per start, one
    panel per prey policy, the paper's numbers as black ticks.

    Args:
        result: ``run_models``' (or ``rescore``'s) result.
        out: the PNG's path.

    Returns:
        The path written.
    """
    from matsm.plot import plt, save_figure  # matplotlib only when drawing
    colors = {"ours": "tab:blue", "single_step": "tab:orange", "random": "0.6", "oracle_actions": "tab:green",
              "oracle_prior": "tab:olive"}
    preys = list(result["cells"])
    columns = list(result["cells"][preys[0]][ROWS[0]])
    fig, axes = plt.subplots(1, len(preys), figsize=(4.2 * len(preys), 3.8), sharey=True, squeeze=False)
    width = 0.8 / len(columns)
    for ax, prey in zip(axes[0], preys):
        for c, col in enumerate(columns):
            x = np.arange(len(ROWS)) + (c - (len(columns) - 1) / 2) * width
            cells = [result["cells"][prey][row][col] for row in ROWS]
            mean = np.array([v.mean for v in cells])
            err = np.abs(np.array([v.mean_ci for v in cells]).T - mean)
            ax.bar(x, mean, width, yerr=err, capsize=3, color=colors[col], label=col.replace("_", " "))
            if col in PAPER[ROWS[0]]:
                ax.plot(x, [PAPER[row][col] for row in ROWS], "_", color="black", ms=10, mew=2,
                        label="paper" if c == 0 else None)
        ax.set_xticks(np.arange(len(ROWS)), [r.replace("_", " ") for r in ROWS])
        ax.set_title(f"prey: {prey}" + (" (headline)" if prey == result["headline_prey"] else ""), fontsize=10)
    axes[0, 0].set_ylabel("mean distance to the prey outside the safe zone")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"Table 1: {result['config']['rollouts']} rollouts per bar (95% intervals), lower is better",
                 fontsize=10)
    return save_figure(fig, out)


def plot_figure3(result: dict, out) -> list[Path]:
    """figure3_chase.png (each model's first plan, predicted against executed) and
    figure3_safe_zone.png (the TSM's worst- and best-case predictions).

    Args:
        result: ``run_models``' (or ``rescore``'s) result.
        out: the folder.

    Returns:
        The two paths written.
    """
    from matsm.plot import AGENT_COLORS, draw_arena, draw_trajectory, plt, save_figure  # matplotlib only when drawing
    fig3, out = result["figure3"], Path(out)
    env = make("predator_prey_safe_zone")
    fig, axes = plt.subplots(1, len(fig3["chase"]), figsize=(4.6 * len(fig3["chase"]), 4.9), squeeze=False)
    for ax, (name, c) in zip(axes[0], fig3["chase"].items()):
        draw_arena(ax, env)
        executed = np.asarray(c["executed"])
        for i, agent in enumerate(env.agents):
            draw_trajectory(ax, executed[:, i], AGENT_COLORS[i], env.scene.circles[i].size, label=f"{agent}, executed")
        draw_trajectory(ax, np.asarray(c["predicted"]), AGENT_COLORS[0], env.scene.circles[0].size,
                        label="predator, first plan", start=executed[0, 0], ls="--")
        draw_trajectory(ax, np.asarray(c["predicted_prey"]), AGENT_COLORS[1], env.scene.circles[1].size,
                        label="prey, worst case of the plan", start=executed[0, 1], ls="--")
        ax.set_title(f"{name.replace('_', ' ')}: plans through the wall {c['gauges']['through_wall']:.0%}", fontsize=9)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=2, fontsize=7, frameon=False)
    fig.suptitle("predicted (dashed) and executed (solid): the predator's first 5-segment plan", fontsize=10)
    paths = [save_figure(fig, out / "figure3_chase.png")]
    fig, axes = plt.subplots(1, 2, figsize=(9.2, 4.9))
    for ax, (case, p) in zip(axes, fig3["safe_zone"].items()):
        draw_arena(ax, env)
        for i, who in enumerate(("predator", "prey")):
            draw_trajectory(ax, np.asarray(p[who]), AGENT_COLORS[i], env.scene.circles[i].size, label=who,
                            start=np.asarray(fig3["start"])[i])
        ax.set_title(f"{case} case for the predator (predicted cost {p['cost']:.1f})", fontsize=9)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=2, fontsize=8, frameon=False)
    fig.suptitle("TSM predictions in the safe-zone domain: max-min (left) and cooperative (right)", fontsize=10)
    paths.append(save_figure(fig, out / "figure3_safe_zone.png"))
    return paths
