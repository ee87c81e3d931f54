"""MPC on any registered JAX env, every agent planning: ours against the baselines, paired.

``matsm evaluate CONFIG`` trains the config's models unless their runs are finished, then
plays each column on the same start states and episode keys: ``ours`` (every agent plans
with Algorithm 1 on the config's model, ``matsm.planning.mpc.Planner``), ``single_step``
(the same planner on the single-step model), ``random`` (the data's exploration policy)
and ``maddpg`` (a MADDPG run's policy), and the two ceilings (``ceilings``: the same planner
on the env's own step from its true state, ``matsm.planning.oracle.EnvPhysics``):
``oracle_actions`` over raw actions, ``oracle_prior`` over ours' latents, decoded and
executed in the env; each for every agent of the first team; the other
teams play ``opponent`` (the same column, or one fixed column for every row). A planner's
objective follows the registry entry's teams: one team shares its task cost (simple
spread); two teams play it zero-sum, the first minimising it.

The score of an episode is the first team's return: its agents' rewards summed over the
episode, averaged over them (higher is better). Every column is compared with ours pair
by pair (``stats.paired``: ours minus the column, its interval, tests and MDE), and the gap
between them decomposed (``matsm.experiments.gap``: what the latent space, ours' model and the
single-step model each cost against the ceilings).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import jax
import numpy as np

from matsm.data import policy_of
from matsm.envs import config_of, entry, make_from_dict
from matsm.envs.base import JaxEnv
from matsm.experiments import gap, report, stats
from matsm.planning.episode import fits_episodes, play, starts
from matsm.planning.latent import PlannerConfig
from matsm.planning.mpc import Planner
from matsm.planning.oracle import CEILINGS, EnvPhysics
from matsm.planning.policies import Explore
from matsm.progress import progress_bar

COLUMNS = ("ours", "single_step", "random", "maddpg", *CEILINGS)


@dataclass(frozen=True)
class Column(stats.Sample):
    """A column's returns, and the seconds its episodes took."""

    seconds: float = 0.0


@dataclass(frozen=True)
class EvaluateConfig:
    """One evaluation. ``ours`` and ``single_step`` are run configs (trained first unless
    finished; the same env), ``maddpg`` a MADDPG run config and ``maddpg_policy`` its
    policy (trained first unless it exists); an empty one leaves its column out."""

    out: str = "runs/evaluate"
    ours: str = ""
    single_step: str = ""
    maddpg: str = ""
    maddpg_policy: str = "final"
    rollouts: int = 100
    seed: int = 0  # of the start states and episode keys
    planner: PlannerConfig = field(default_factory=PlannerConfig)  # every planner's (action_residual: ours' and
    # oracle_prior's only)
    warmup: bool = True  # H steps of the data's exploration policy before the first plan
    opponent: str = "same"  # the teams after the first: "same" (the column's policy) or a column
    horizon: int = 0  # steps per decision where ours is a single-step model (0: ours' segment length)
    chunk: int = 0  # rollouts per compiled batch (episode.play; 0: all at once)
    ceilings: bool = True  # play oracle_actions and oracle_prior (ours a TSM) on the env's own step
    cost: str = "registry"  # the planners' cost: the registry's (the env's reward where it has none), or "reward":
    # the env's own reward, learned from ours' data (matsm.models.reward)
    reward_steps: int = 3000  # AdamW updates of the learned reward (matsm.models.reward.fit)

    def __post_init__(self):
        if not self.ours:
            raise ValueError("ours must name a run config (the model every agent plans on)")
        if self.rollouts < 2:
            raise ValueError("rollouts must be at least 2 (a standard deviation needs two)")
        if self.opponent != "same" and self.opponent not in COLUMNS:
            raise ValueError(f"opponent must be 'same' or one of {', '.join(COLUMNS)}, got {self.opponent!r}")
        if self.cost not in ("registry", "reward"):
            raise ValueError(f"cost must be 'registry' or 'reward', got {self.cost!r}")
        if self.reward_steps < 1:
            raise ValueError(f"reward_steps must be at least 1, got {self.reward_steps}")
        if self.chunk < 0 or self.horizon < 0:
            raise ValueError(f"chunk and horizon must be >= 0, got {self.chunk} and {self.horizon}")

    @property
    def columns(self) -> tuple[str, ...]:
        given = {"ours": True, "single_step": bool(self.single_step), "random": True, "maddpg": bool(self.maddpg),
                 "oracle_actions": self.ceilings, "oracle_prior": self.ceilings}
        return tuple(c for c in COLUMNS if given[c])


def load(path: str | Path, **overrides) -> EvaluateConfig:
    """An EvaluateConfig from a TOML file; keyword arguments that are not None replace its fields.

    Args:
        path: the TOML file.
        **overrides: fields to replace; None leaves the file's value.

    Returns:
        The evaluation's config.
    """
    from matsm.config import load_toml

    return load_toml(EvaluateConfig, path, **overrides)


def preflight(cfg: EvaluateConfig) -> tuple[str, tuple[int, ...]]:
    """Every check that the configs allow, before any model trains.

    Args:
        cfg: the evaluation.

    Returns:
        (the env's name, the first team's agents as indices).

    Raises:
        ValueError: when the env steps on the host, the runs' envs differ, or horizon or opponent do not fit.
    """
    from matsm.baselines.maddpg_run import load_config as maddpg_config
    from matsm.models.config import load_config

    ours = load_config(cfg.ours)
    name = ours.data.env
    e = entry(name)
    if e.host:
        raise ValueError(f"evaluate plays JAX envs; {name} steps on the host (matsm reproduce table2-4 plays it)")
    if ours.model == "single_step" and cfg.horizon < 1:
        raise ValueError("ours is a single-step model: set horizon, the steps it executes per decision")
    if cfg.single_step and (other := load_config(cfg.single_step).data.env) != name:
        raise ValueError(f"ours trains on {name}, single_step on {other}")
    if cfg.maddpg and (other := maddpg_config(cfg.maddpg).env) != name:
        raise ValueError(f"the MADDPG run {cfg.maddpg} trains on {other}, ours on {name}")
    if cfg.opponent not in ("same", *cfg.columns):
        raise ValueError(f"opponent {cfg.opponent!r} is not among the columns played ({', '.join(cfg.columns)})")
    if cfg.opponent == "oracle_prior" and ours.model == "single_step":
        raise ValueError("opponent oracle_prior needs ours to be a TSM (its latents)")
    env = e.build(config_of(name))
    fits_episodes(env.spec, env.max_steps, cfg.rollouts)
    return name, e.team_of(env.agents)


def task_cost(cfg: EvaluateConfig, name: str, env: JaxEnv, data, team: tuple[int, ...]) -> tuple[Callable, Any, str]:
    """The planners' cost: the registry's task cost, or the env's own reward learned from ours'
    data (``cost = "reward"``, or an entry without a cost).

    Args:
        cfg: the evaluation (its ``cost``, and ``seed`` for the reward's fit).
        name: the env's registry name.
        env: the env.
        data: ours' training data, which the reward is fit on.
        team: the first team's agents (indices), whose reward is learned.

    Returns:
        (the cost, its parameters or None, how it was made).
    """
    e = entry(name)
    if cfg.cost == "registry" and e.cost is not None:
        return e.cost(env), None, "the registry's task cost"
    from matsm.models.reward import fit

    learned = fit(data, team, steps=cfg.reward_steps, seed=cfg.seed)
    return learned.cost, learned.params, learned.describe()


def policies(cfg: EvaluateConfig, progress: bool = True) -> tuple[Any, dict, str]:
    """Every column's policy, the models trained first where needed.

    Args:
        cfg: the evaluation.
        progress: show training's progress.

    Returns:
        (the env, {column: its policy}, how the cost was made).

    Raises:
        ValueError: when ours and single_step were trained on different configs of the env (or ``preflight``'s).
    """
    from matsm.experiments.runs import trained_model

    name, team = preflight(cfg)
    model, params, data = trained_model(cfg.ours, progress)
    env = make_from_dict(name, data.meta["env_config"])
    objective = "shared" if len(entry(name).teams) < 2 else "zero_sum"
    cost, cost_params, made = task_cost(cfg, name, env, data, team)
    planner = partial(Planner, objective=objective, team=team, cost_params=cost_params,
                      action_mask=env.spec.action_mask)
    ours = planner(model, params, cost, cfg.planner, None if model.horizon > 1 else cfg.horizon)
    raw = dataclasses.replace(cfg.planner, action_residual=0.0)  # raw actions need no residual
    out: dict[str, Any] = {"ours": ours}
    if cfg.single_step:
        ss, ss_params, ss_data = trained_model(cfg.single_step, progress)
        if ss_data.meta["env_config"] != data.meta["env_config"]:
            raise ValueError("ours and single_step were trained on different configs of the environment")
        out["single_step"] = planner(ss, ss_params, cost, raw, ours.steps)
    out["random"] = Explore.of(policy_of(data.meta), env.spec)
    if cfg.maddpg:
        from matsm.experiments.runs import maddpg_actor

        out["maddpg"] = maddpg_actor(cfg.maddpg, cfg.maddpg_policy, progress)
    if cfg.ceilings:
        out["oracle_actions"] = planner(EnvPhysics(env, steps=ours.steps), {}, cost, raw)
        if hasattr(model, "actions"):  # a TSM: its latents decoded into actions
            out["oracle_prior"] = planner(EnvPhysics(env, model), params, cost, cfg.planner)
    return env, out, made


def run(cfg: EvaluateConfig, progress: bool = True) -> dict:
    """Every column's episodes on the same starts and keys, their first team's returns, and
    each column against ours, paired.

    Args:
        cfg: the evaluation.
        progress: show progress bars (training and the columns).

    Returns:
        The result: the config, env, agents, team, cost, horizon and exploration policy, each column's returns
        and seconds ("cells"), and ``judged``'s entries.
    """
    env, columns, made = policies(cfg, progress)
    team = columns["ours"].team
    explore = columns["random"].policy
    horizon = columns["ours"].steps
    states, keys = starts(env, jax.random.PRNGKey(cfg.seed), cfg.rollouts)
    cells = {}
    with progress_bar("evaluate", total=len(columns), unit="columns", enabled=progress) as bar:
        for name, policy in columns.items():
            other = policy if cfg.opponent == "same" else columns[cfg.opponent]
            agents = tuple(policy if a in team else other for a in range(env.num_agents))
            start = time.perf_counter()
            ep = play(env, agents, keys, states, cfg.warmup, explore, horizon, cfg.chunk, rewards=True)
            assert ep.rewards is not None  # play's, asked for
            returns = np.asarray(ep.rewards[:, :, np.asarray(team)].sum(1).mean(-1))
            cells[name] = Column(**vars(stats.sample(returns)), seconds=time.perf_counter() - start)
            bar.advance(1, column=name, mean=cells[name].mean)
    return {"config": dataclasses.asdict(cfg), "env": env.name, "agents": list(env.agents),
            "team": [env.agents[a] for a in team], "cost": made, "horizon": int(horizon),
            "explore": dataclasses.asdict(explore), "cells": cells, **judged(cells)}


def judged(cells: dict) -> dict:
    """Each column against ours, paired, and the gap decomposed: from the columns' values.

    Args:
        cells: {column: its ``Column``}, "ours" among them.

    Returns:
        {"ours_minus": {column: ours minus it, paired}, "gap": ``gap.decompose``'s terms}.
    """
    return {"ours_minus": {c: stats.paired(cells["ours"].values, cells[c].values) for c in cells if c != "ours"},
            "gap": gap.decompose({c: cell.values for c, cell in cells.items()}, higher_is_better=True)}


def rescore(result: dict) -> dict:
    """An evaluation's JSON (``write``'s) scored again with today's statistics from its columns'
    values (``matsm rescore``); plays nothing.

    Args:
        result: the JSON, loaded.

    Returns:
        The result with its cells, ``ours_minus`` and gap recomputed.
    """
    cells = {name: Column(**vars(stats.sample(c["values"])), seconds=c["seconds"])
             for name, c in result["cells"].items()}
    return {**result, "cells": cells, **judged(cells)}


def markdown(result: dict) -> str:
    """The evaluation's page: each column's returns and ours against it, then the gap decomposed.

    Args:
        result: ``run``'s (or ``rescore``'s) result, with its records.

    Returns:
        The markdown text.
    """
    cfg, pc = result["config"], result["config"]["planner"]
    lines = [f"# MPC on {result['env']}: every agent of the first team plans ({cfg['rollouts']} paired rollouts, "
             f"seed {cfg['seed']})", "",
             f"Agents {', '.join(result['agents'])}; first team {', '.join(map(str, result['team']))}; opponents: "
             f"{cfg['opponent']}. Cost: {result.get('cost', 'the registry task cost')}. "
             f"Planner: N = {pc['restarts']} restarts, m = {pc['opponent_samples']} samples of the others, "
             f"k = {pc['segments']} segments of H = {result['horizon']}, {pc['iterations']} "
             f"{'CEM' if pc.get('optimizer') == 'cem' else 'Adam'} iterations, "
             f"aggregate {pc['aggregate']}"
             + (f", action residual {pc['action_residual']:g} (ours and oracle_prior)" if pc.get("action_residual")
                else "") + ". Score: the first team's return (higher is better).", "",
             "| column | mean [95% CI] | IQM | sd | ours - column [95% CI] | MDE | paired t p | seconds |",
             "|---|---|---|---|---|---|---|---|"]
    for name, c in result["cells"].items():
        d = result["ours_minus"].get(name)
        diff = "" if d is None else f"{d.diff:+.3f} [{d.diff_ci[0]:+.3f}, {d.diff_ci[1]:+.3f}]"
        lines.append(f"| {name} | {c.mean:.3f} [{c.mean_ci[0]:.3f}, {c.mean_ci[1]:.3f}] | {c.iqm:.3f} | "
                     f"{c.std:.3f} | {diff} | {'' if d is None else format(d.mde, '.3f')} | "
                     f"{'' if d is None else format(d.p_t, '.2g')} | {c.seconds:.0f} |")
    if result.get("gap"):
        lines += ["", gap.LEGEND, "", *gap.table(result["gap"])]
    return "\n".join(lines) + "\n"


def write(result: dict, out: str | Path) -> list[Path]:
    """evaluate.{json,md,csv} in out.

    Args:
        result: ``run``'s result.
        out: the folder.

    Returns:
        The paths written.
    """
    rows = [["column", "mean", "mean_lo", "mean_hi", "std", "iqm", "n", "diff_ours", "diff_lo", "diff_hi", "p_paired_t",
             "p_wilcoxon", "mde", "seconds"]]
    for name, c in result["cells"].items():
        d = result["ours_minus"].get(name)
        vs = [f"{x:.6g}" for x in (d.diff, *d.diff_ci, d.p_t, d.p_wilcoxon, d.mde)] if d else [""] * 6
        rows.append([name, *(f"{x:.6f}" for x in (c.mean, *c.mean_ci, c.std, c.iqm)), c.n, *vs, f"{c.seconds:.1f}"])
    return report.write(out, "evaluate", result, markdown(result), rows)
