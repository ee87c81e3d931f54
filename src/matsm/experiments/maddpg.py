"""MADDPG checked three ways (``matsm reproduce maddpg``):

* ``spread``: JaxMARL's MPE simple spread (cooperative navigation) with continuous actions,
  trained with the original implementation's settings; its episodes scored the way Lowe et
  al. (2017) describe: the sum over landmarks of the distance to the nearest agent (mean over
  the 25 steps of the original's episodes) and collisions between agents, against a random
  and a still policy.
* ``predator``: our predator-prey; the MADDPG predator (trained against a MADDPG prey)
  against the data's exploration prey, and the exploration policy as the predator against the
  same prey from the same starts and keys: the predator's mean distance to the prey,
  compared paired (``matsm.experiments.stats``).
* ``curve``: the cooperative two-robot task over the paper's budget: every saved policy's
  return over 20 episodes without noise, beside the training returns and the paper's
  MADDPG figures (Table 2: -1.79 at 650k steps, -0.79 at 3.3M).

Every policy is scored on evaluation seeds that its training never used.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from matsm.baselines.maddpg import Actor
from matsm.baselines.maddpg_run import MADDPGRun, evaluate, load_policy
from matsm.baselines.steppers import make_env
from matsm.config import load_toml
from matsm.envs.jaxmarl import JaxMARL
from matsm.experiments import report, stats
from matsm.experiments.runs import maddpg_run
from matsm.progress import progress_bar

PAPER_CURVE = {650_000: -1.79, 3_300_000: -0.79}  # Table 2, MADDPG (the appendix's table drops the long one's sign)
PAPER_CURVE_STD = {650_000: 0.76, 3_300_000: 0.12}
LOWE = {"distance": 1.767, "collisions": 0.209, "source": "Lowe et al. 2017, appendix, cooperative navigation "
        "(N = 3), MADDPG; DDPG 1.858 / 0.375. Quoted from memory: our search tools could not retrieve the table, "
        "so check it against the paper before relying on it."}


@dataclass(frozen=True)
class Point(stats.Record):
    """A saved policy's returns: its env step, and its sample of episodes."""

    step: int
    sample: stats.Sample = stats.merged()


@dataclass(frozen=True)
class MADDPGChecksConfig:
    out: str = "runs/maddpg/checks"
    spread: str = "configs/maddpg_simple_spread.toml"
    predator_prey: str = "configs/maddpg_predator_prey.toml"
    two_robot: str = "configs/maddpg_two_robot_coop.toml"
    episodes: int = 200  # spread and predator-prey evaluation episodes
    curve_episodes: int = 20  # the paper's episodes per table cell
    seed: int = 1000  # of the evaluation episodes; the runs train on their own seeds (0)

    def __post_init__(self):
        if min(self.episodes, self.curve_episodes) < 2:
            raise ValueError("episodes and curve_episodes must be at least 2 (for the t-test and spreads)")


def load(path, **overrides) -> MADDPGChecksConfig:
    """A MADDPGChecksConfig from a TOML file; keyword arguments that are not None replace its fields.

    Args:
        path: the TOML file.
        **overrides: fields to replace; None leaves the file's value.

    Returns:
        The checks' config.
    """
    return load_toml(MADDPGChecksConfig, path, **overrides)


def trained(config: str, progress: bool = True) -> MADDPGRun:
    """The run of a MADDPG config, trained first (or to its end) unless it is finished.

    Args:
        config: a MADDPG run config (a TOML file).
        progress: show training's progress.

    Returns:
        The run, its final policy saved.
    """
    return maddpg_run(config, "final", progress)


# -- simple spread ---------------------------------------------------------------------------


SPREAD_POLICIES = {"maddpg": lambda alg, actor, k, o: alg.policy(actor, o),
                   "random": lambda alg, actor, k, o: jax.random.uniform(k, (o.shape[0], alg.action_dim),
                                                                         minval=jnp.asarray(alg.low),
                                                                         maxval=jnp.asarray(alg.high)),
                   "still": lambda alg, actor, k, o: jnp.zeros((o.shape[0], alg.action_dim))}


@partial(jax.jit, static_argnames=("env", "alg", "policy", "steps"))
def spread_episodes(env: JaxMARL, alg, policy: str, steps: int, actor, keys):
    """Per key, one simple-spread episode of ``SPREAD_POLICIES[policy]``: (distance, collisions, return).

    Args:
        env: the registry's simple-spread env (JaxMARL's inside its wrapper).
        alg: the MADDPG algorithm (its action dimension and bounds, and ``policy``).
        policy: a name of SPREAD_POLICIES: "maddpg", "random" or "still".
        steps: steps per episode.
        actor: the MADDPG actor's parameters ("maddpg" only uses them).
        keys: one key per episode, leading axis E.

    Returns:
        (the sum over landmarks of the nearest agent's distance, mean over steps; agent pairs touching, summed
        over steps; agent 0's return), [E] each.
    """
    n, agents, act = env.num_agents, env.agents, SPREAD_POLICIES[policy]
    rad = env.env.rad  # the JaxMARL env inside the registry's wrapper

    def episode(key):
        k_reset, k_run = jax.random.split(key)
        obs, state = env.reset(k_reset)

        def body(carry, k):
            obs, state = carry
            k_act, k_step = jax.random.split(k)
            actions = act(alg, actor, k_act, jnp.stack([obs[a] for a in agents]))
            obs, state, rewards, _, _ = env.step_env(k_step, state, {a: actions[i] for i, a in enumerate(agents)})
            pos = state.p_pos
            to_landmarks = jnp.linalg.norm(pos[:n, None] - pos[None, n:], axis=-1)  # [agents, landmarks]
            apart = jnp.linalg.norm(pos[:n, None] - pos[None, :n], axis=-1)
            touch = (apart < rad[:n, None] + rad[None, :n]) & ~jnp.eye(n, dtype=bool)
            return (obs, state), (to_landmarks.min(0).sum(), touch.sum() / 2, rewards[agents[0]])

        _, (dist, coll, reward) = jax.lax.scan(body, (obs, state), jax.random.split(k_run, steps))
        return dist.mean(), coll.sum(), reward.sum()

    return jax.vmap(episode)(keys)


def spread(run: MADDPGRun, episodes: int, seed: int, steps: int = 25) -> dict:
    """Each policy's episodes of ``steps`` steps: the sum over landmarks of the nearest
    agent's distance (mean over steps), collisions (agent pairs closer than their radii,
    summed over steps) and the return of agent 0 (JaxMARL's reward, PettingZoo's).

    Args:
        run: the trained simple-spread MADDPG run.
        episodes: episodes per policy.
        seed: of the episode keys, the same for every policy.
        steps: steps per episode (25, as in the original's episodes).

    Returns:
        {policy: {"distance", "collisions", "return"}, each a ``stats.Sample``; "distance_maddpg_vs_random":
        MADDPG's distance minus random's, paired}.
    """
    env = make_env(run.cfg)
    alg, actor = load_policy(run)
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    out: dict[str, Any] = {}
    for name in SPREAD_POLICIES:
        dist, coll, ret = (np.asarray(x) for x in spread_episodes(env, alg, name, steps, actor, keys))
        out[name] = {"distance": stats.sample(dist), "collisions": stats.sample(coll), "return": stats.sample(ret)}
    out["distance_maddpg_vs_random"] = stats.paired(out["maddpg"]["distance"].values, out["random"]["distance"].values)
    return out


# -- predator-prey ---------------------------------------------------------------------------


def predator(run: MADDPGRun, episodes: int, seed: int) -> dict:
    """The MADDPG predator and the exploration policy as the predator, against the exploration
    prey from the same starts and keys: the predator's mean distance to the prey over the steps.

    Args:
        run: the trained predator-prey MADDPG run.
        episodes: episodes per predator.
        seed: of the start states and episode keys.

    Returns:
        {"maddpg", "random": each predator's distances (``stats.Sample``), "maddpg_vs_random": MADDPG minus random,
        paired, "claim": {"maddpg_closer": whether that paired interval lies below 0}}.
    """
    from matsm.envs import entry
    from matsm.planning.episode import rollouts, starts
    from matsm.planning.policies import Explore

    env = make_env(run.cfg)
    alg, actor = load_policy(run)
    explore = Explore(entry(run.cfg.env).explore)
    states, keys = starts(env, jax.random.PRNGKey(seed), episodes)
    out: dict[str, Any] = {}
    for name, first in (("maddpg", Actor(alg, actor)), ("random", explore)):
        eps = rollouts(env, (first, explore), keys, states, horizon=10)
        dist = np.asarray(jnp.linalg.norm(eps.pos[:, 1:, 0] - eps.pos[:, 1:, 1], axis=-1).mean(-1))
        out[name] = stats.sample(dist)
    out["maddpg_vs_random"] = stats.paired(out["maddpg"].values, out["random"].values)
    out["claim"] = {"maddpg_closer": out["maddpg_vs_random"].diff_ci[1] < 0}  # the paired interval below 0
    return out


# -- the two-robot learning curve --------------------------------------------------------------


def curve(run: MADDPGRun, episodes: int, seed: int, progress: bool = True) -> dict:
    """Every saved policy's return (agent 0) over ``episodes`` episodes without noise, and
    the training returns (with noise) of metrics.jsonl.

    Args:
        run: the trained two-robot MADDPG run.
        episodes: evaluation episodes per saved policy.
        seed: of the evaluation episodes.
        progress: show a progress bar over the policies.

    Returns:
        {"policies": a ``Point`` per saved policy, by step; "training": (step, return) pairs; "paper" and
        "paper_std": the paper's MADDPG figures by step; "budget": the run's env steps}.
    """
    steps = sorted(int(p.name) for p in (run.out / "policies").iterdir() if p.name.isdigit())
    points = []
    with progress_bar("MADDPG policies", total=len(steps), unit="policies", enabled=progress) as bar:
        for step in steps:
            points.append(Point(step, stats.sample(evaluate(run, step, episodes, seed)[:, 0])))
            bar.advance(1, step=step, mean=points[-1].sample.mean)
    agent = make_env(run.cfg).agents[0]
    training = [(r["step"], r[f"return/{agent}"]) for r in map(json.loads, (run.out / "metrics.jsonl").open())
                if f"return/{agent}" in r]
    return {"policies": points, "training": training, "paper": {str(k): v for k, v in PAPER_CURVE.items()},
            "paper_std": {str(k): v for k, v in PAPER_CURVE_STD.items()}, "budget": run.cfg.steps}


# -- all three --------------------------------------------------------------------------------


def run(cfg: MADDPGChecksConfig, progress: bool = True) -> dict:
    """The three checks, each run trained first unless it is finished.

    Args:
        cfg: the checks.
        progress: show progress bars (training and the learning curve).

    Returns:
        {"config", "spread", "predator", "curve": each check's result, "runs": their folders, "lowe": LOWE}.
    """
    runs = {k: trained(getattr(cfg, k), progress) for k in ("spread", "predator_prey", "two_robot")}
    return {"config": asdict(cfg), "spread": spread(runs["spread"], cfg.episodes, cfg.seed),
            "predator": predator(runs["predator_prey"], cfg.episodes, cfg.seed),
            "curve": curve(runs["two_robot"], cfg.curve_episodes, cfg.seed, progress),
            "runs": {k: str(r.out) for k, r in runs.items()}, "lowe": LOWE}


def fmt(s: stats.Estimate, digits: int = 3) -> str:
    """An estimate as its mean ± standard deviation.

    Args:
        s: the estimate.
        digits: decimals of each.

    Returns:
        The text.
    """
    return f"{s.mean:.{digits}f} ± {s.std:.{digits}f}"


def paired(d: stats.Paired) -> str:
    """A paired comparison in words.

    Args:
        d: the comparison.

    Returns:
        The difference, its interval, the paired t, Wilcoxon and Welch p and the MDE.
    """
    return (f"{d.diff:+.3f} [{d.diff_ci[0]:.3f}, {d.diff_ci[1]:.3f}], paired t p = {d.p_t:.2g}, "
            f"Wilcoxon p = {d.p_wilcoxon:.2g}, Welch p = {d.p_welch:.2g}, MDE {d.mde:.3f}")


def markdown(result: dict) -> str:
    """The checks' page: simple spread's policies, the predators' distances and the learning curve.

    Args:
        result: ``run``'s result.

    Returns:
        The markdown text.
    """
    sp, pr, cu = result["spread"], result["predator"], result["curve"]
    lines = ["## MADDPG checks", "",
             f"### Simple spread (JaxMARL MPE, continuous), {sp['maddpg']['distance'].n} episodes of 25 steps",
             "", "| policy | landmark distance (sum of nearest, mean over steps) | collisions per episode | "
                 "return of agent 0 |", "|---|---|---|---|"]
    for name in ("maddpg", "random", "still"):
        per_step = sp[name]["collisions"].mean / 25
        lines.append(f"| {name} | {fmt(sp[name]['distance'])} | {fmt(sp[name]['collisions'])} ({per_step:.3f} "
                     f"per step) | {fmt(sp[name]['return'], 2)} |")
    lines += [f"| Lowe et al., MADDPG (unit unknown; indicative only) | {LOWE['distance']} | {LOWE['collisions']} | |",
              "",
              f"MADDPG minus random, distance, paired on the same keys: {paired(sp['distance_maddpg_vs_random'])}. "
              f"{LOWE['source']}",
              "", f"### Predator-prey: the predator's mean distance to the exploration prey, "
                  f"{pr['maddpg'].n} episodes", "",
              "| predator | distance |", "|---|---|",
              f"| MADDPG | {fmt(pr['maddpg'])} |", f"| random (exploration policy) | {fmt(pr['random'])} |", "",
              f"MADDPG minus random, paired: {paired(pr['maddpg_vs_random'])}; MADDPG closer: "
              f"{pr['claim']['maddpg_closer']}.", "",
              f"### Two-robot cooperative task: return over {cu['policies'][0].sample.n} episodes without noise "
              f"(budget {cu['budget']:,} env steps)", "", "| env steps | MADDPG (ours) | paper's MADDPG |",
              "|---|---|---|"]
    for p in cu["policies"]:
        key = str(p.step)
        paper = f"{cu['paper'][key]} ± {cu['paper_std'][key]}" if key in cu["paper"] else ""
        lines.append(f"| {p.step:,} | {fmt(p.sample, 2)} | {paper} |")
    return "\n".join(lines) + "\n"


def plot_curve(result: dict, out) -> Path:
    """The two-robot learning curve: the training returns, every saved policy's and the paper's MADDPG.

    Args:
        result: ``run``'s result (its ``curve``).
        out: the folder; the PNG is maddpg_two_robot_curve.png in it.

    Returns:
        The PNG's path.
    """
    import matplotlib.pyplot as plt

    from matsm.plot import save_figure

    cu = result["curve"]
    fig, ax = plt.subplots(figsize=(6.4, 4))
    if cu["training"]:
        s, r = zip(*cu["training"])
        ax.plot(s, r, color="0.6", lw=1, label="training episodes (with noise)")
    p = cu["policies"]
    ax.errorbar([x.step for x in p], [x.sample.mean for x in p], [x.sample.std for x in p], fmt="o-", ms=3,
                color="tab:blue", capsize=2, label=f"policies, {p[0].sample.n} episodes without noise")
    ax.errorbar([int(k) for k in cu["paper"]], list(cu["paper"].values()), list(cu["paper_std"].values()), fmt="s",
                color="tab:red", capsize=3, label="paper's MADDPG (Table 2)")
    ax.axhline(-0.005 * 2000, color="k", ls=":", lw=0.8, label="the object never falls (-10)")
    ax.set_xlabel("env steps")
    ax.set_ylabel("return")
    ax.set_title("MADDPG, cooperative two-robot task")
    ax.legend(fontsize=7)
    return save_figure(fig, Path(out) / "maddpg_two_robot_curve.png")


def write(result: dict, out) -> list[Path]:
    """maddpg_checks.{json,md,csv} and maddpg_two_robot_curve.png in out.

    Args:
        result: ``run``'s result.
        out: the folder, made if missing.

    Returns:
        The paths written.
    """
    Path(out).mkdir(parents=True, exist_ok=True)
    rows = [["step", "mean", "std", "n"]] + [[p.step, p.sample.mean, p.sample.std, p.sample.n]
                                              for p in result["curve"]["policies"]]
    return report.write(out, "maddpg_checks", result, markdown(result), rows, figures=(plot_curve,))


__all__ = ["MADDPGChecksConfig", "curve", "load", "markdown", "predator", "run", "spread", "write"]
