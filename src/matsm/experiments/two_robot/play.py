"""Playing a cell's episodes on the host, and what they measure: returns, the planners' gauges
of every decision, the statistics against MADDPG's cell, and a model's decodings of held-out windows."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from functools import partial

import jax
import numpy as np

from matsm.experiments import stats
from matsm.experiments.two_robot.config import Cell, TwoRobotTablesConfig
from matsm.planning.episode import host_episode
from matsm.planning.mpc import OBJECTIVES, Planner
from matsm.progress import progress_bar


def decision_gauges(cost, objective: str, agent: int, ep, h: int) -> dict:
    """Per planned decision of ``agent`` in a host episode: its first segment's predicted cost
    and the cost the executed steps achieved (both as the agent's objective: negated for the
    keeper), and the mean distance between predicted and real object and own hand over them.

    Args:
        cost: the task's cost per step (``PushCost``).
        objective: the agent's planner's objective, "shared" or "zero_sum" (``mpc.OBJECTIVES``).
        agent: the planning agent, 0 or 1.
        ep: the host episode (``host_episode``'s), with the agent's plans.
        h: the steps of a segment (the planner's ``steps``).

    Returns:
        {"predicted_cost", "achieved_cost", "object_error", "hand_error"}: a list each, a value per
        decision (the errors in m).
    """
    obj = OBJECTIVES[objective](cost, agent)
    real = np.asarray(ep.features)
    out: dict[str, list] = {"predicted_cost": [], "achieved_cost": [], "object_error": [], "hand_error": []}
    for d in range(ep.predicted[agent].shape[0]):
        steps = real[d * h:(d + 1) * h]  # the states at which the segment's actions were taken
        n = len(steps)
        own, (other,) = np.asarray(ep.predicted[agent][d, :n]), (np.asarray(o[d, :n]) for o in ep.against[agent])
        f = own.shape[-1] - 2
        out["predicted_cost"].append(float(obj(own[:, :f], (other[:, :f],))))
        out["achieved_cost"].append(float(obj(steps[:, agent], (steps[:, 1 - agent],))))
        out["object_error"].append(float(np.linalg.norm(own[:, 16:18] - steps[:, agent, 16:18], axis=-1).mean()))
        out["hand_error"].append(float(np.linalg.norm(own[:, 12:14] - steps[:, agent, 12:14], axis=-1).mean()))
    return out


def play(cfg: TwoRobotTablesConfig, cell: Cell, pols: tuple, cost, progress: bool = True) -> tuple[dict, list]:
    """The cell's episodes: both agents' returns, lengths, falls and, for each planning agent, its gauges.

    Args:
        cfg: the tables' config (its ``episodes``, ``seed`` and ``max_steps``).
        cell: the cell.
        pols: (agent 0's policy, agent 1's), ``policies``'s.
        cost: the task's cost per step (``PushCost``), for the gauges.
        progress: show a progress bar over the episodes.

    Returns:
        The measures, {"returns": [both agents'] per episode, "lengths", "fell": one per episode,
        "gauges": {"AGENT/GAUGE": values over every decision}}, and the episodes,
        [{"qpos": [T + 1, nq], "features": [T + 1, 2, 21]}].
    """
    from matsm.envs import config_of
    from matsm.envs.two_robot import TwoRobotHost

    env_cfg = config_of(f"two_robot_{cell.task}", max_steps=cfg.max_steps)
    returns, lengths, fell, episodes = [], [], [], []
    gauges: dict[str, list] = {}
    with progress_bar(f"{cell.table} {cell.group} {cell.row}", total=cfg.episodes, unit="episodes",
                      enabled=progress) as bar:
        for e in range(cfg.episodes):
            host = TwoRobotHost(env_cfg, seed=cfg.seed + e)
            ep = host_episode(host, pols, jax.random.PRNGKey(cfg.seed + e))
            returns.append(host.returns.tolist())
            lengths.append(int(ep.actions.shape[0]))
            fell.append(bool(host.env.fell[0]))
            episodes.append({"qpos": np.stack(host.trace), "features": np.asarray(ep.features)})
            for a, p in enumerate(pols):
                if isinstance(p, Planner):
                    g = decision_gauges(cost, p.objective, a, ep, p.steps)
                    for k, v in g.items():
                        gauges.setdefault(f"{a}/{k}", []).extend(v)
            bar.advance(1)
    return {"returns": returns, "lengths": lengths, "fell": fell, "gauges": gauges}, episodes


@dataclass(frozen=True)
class CellStats(stats.Estimate):
    """A cell's scores; against its baseline's, Welch's and Student's p and the paired
    comparison (``vs``: this cell minus the baseline, where both have as many episodes)."""

    welch_p: float | None = stats.omitted()
    student_p: float | None = stats.omitted()
    vs: stats.Paired | None = stats.omitted()


def cell_stats(values, against=None) -> CellStats:
    """A cell's ``stats.describe``; against its baseline's scores the paired comparison of the two
    (``vs``: this cell minus the baseline), and Welch's and Student's p (the paper's kind).

    Args:
        values: the cell's scores, one per episode.
        against: its baseline's scores (MADDPG's, from the same episode seeds, so episode e of each
            starts alike); None: none.

    Returns:
        The statistics; ``vs`` only where both hold as many scores.
    """
    from scipy import stats as st

    v = np.asarray(values, float)
    out = dict(vars(stats.describe(v)))
    if against is not None:
        a = np.asarray(against, float)
        with warnings.catch_warnings():  # scores of no spread give NaN, which the tables print as such
            warnings.simplefilter("ignore", RuntimeWarning)
            out |= {"welch_p": float(st.ttest_ind(v, a, equal_var=False).pvalue),
                    "student_p": float(st.ttest_ind(v, a).pvalue)}
            if v.shape == a.shape:
                out["vs"] = stats.paired(v, a)
    return CellStats(**out)


def summarize_gauges(gauges: dict) -> dict:
    """Each gauge's mean over the decisions (NaN where none), and per planning agent the mean cost gap
    (achieved minus predicted) and the number of decisions.

    Args:
        gauges: ``play``'s, {"AGENT/GAUGE": values}.

    Returns:
        {"AGENT/GAUGE": mean, "AGENT/cost_gap": mean, "AGENT/decisions": count}.
    """
    out = {}
    for key, v in gauges.items():
        out[key] = float(np.mean(v)) if v else math.nan
    for a in (0, 1):
        if f"{a}/predicted_cost" in gauges:
            gap = np.subtract(gauges[f"{a}/achieved_cost"], gauges[f"{a}/predicted_cost"])
            out[f"{a}/cost_gap"] = float(gap.mean())
            out[f"{a}/decisions"] = len(gap)
    return out


def prior_errors(model, params, data, episodes, windows: int = 256, seed: int = 0) -> dict:
    """Do a joint model's decodings continue the past they are given? On ``windows`` windows
    of the held-out ``episodes``: the mean distance over the segment between the decoded and
    the true object and hands (arm 0's view of the object, both hands), decoding the
    encoder's latent, the prior's mean (0) and prior samples; and how far the object truly
    moved. Prior decodings that miss by far more than the encoder's mean a model whose latent
    carries the future rather than what the past leaves open: planning from the prior then
    exploits it.

    Args:
        model: a joint model (of both agents).
        params: its parameters.
        data: its dataset.
        episodes: the held-out episodes' indices.
        windows: how many windows to draw (all where there are fewer).
        seed: of the windows' draw and of the decodings' keys.

    Returns:
        Mean distances in m: {"posterior" | "zero" | "prior": {"object", "hands"}, "object_moved"}.
    """
    from matsm.data import Segments

    seg = Segments(data, model.horizon, joint=True, episodes=episodes)
    idx = np.random.default_rng(seed).choice(len(seg), min(windows, len(seg)), replace=False)
    past, future = seg.batch(np.asarray(idx))
    f = np.asarray(future)

    def errors(out):
        out = np.asarray(out)
        return {"object": float(np.linalg.norm(out[:, :, 0, 16:18] - f[:, :, 0, 16:18], axis=-1).mean()),
                "hands": float(np.linalg.norm(out[:, :, :, 12:14] - f[:, :, :, 12:14], axis=-1).mean())}

    decoded = three_decodings(model, params, past, future, jax.random.PRNGKey(seed))
    return {k: errors(v) for k, v in decoded.items()} | {
        "object_moved": float(np.linalg.norm(f[:, :, 0, 16:18] - np.asarray(past)[:, -1:, 0, 16:18], axis=-1).mean())}


@partial(jax.jit, static_argnames="model")
def three_decodings(model, params, past, future, key) -> dict:
    """A joint model's futures [B, H, 2, C] from pasts [B, H, 2, C]: decoded from the encoder's
    latent of the true future, the prior's mean (0) and a prior sample.

    Args:
        model: the joint model (static).
        params: its parameters.
        past: the pasts, [B, H, 2, C].
        future: the true futures, [B, H, 2, C], that the encoder's latent is of.
        key: a PRNG key of the encoder's noise and the prior sample.

    Returns:
        {"posterior", "zero", "prior"}: the decoded futures, [B, H, 2, C] each.
    """
    from matsm.models import tsm

    b, h = past.shape[:2]
    k_eps, k_prior = jax.random.split(key)
    eps = jax.random.normal(k_eps, (b, model.latent))
    _, z = tsm.elbo_terms(model.module, params["tsm"], past.reshape(b, h, -1), future.reshape(b, h, -1), eps)
    return {"posterior": model.decode(params, past, z), "zero": model.decode(params, past, 0 * z),
            "prior": model.decode(params, past, jax.random.normal(k_prior, z.shape))}
