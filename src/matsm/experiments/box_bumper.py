"""Box bumper (the paper's appendix, Figure 5): is the conditional model over-optimistic?

Agent x must reach the goal below the wall; agent y, its opponent, gains by blocking the
passages. x plans with max-min MPC (Algorithm 1, worst case over y's samples) on one of
two models trained on the same exploration data:

* ``conditional``: P(X+, U+) P(Y+, W+ | X+, U+). x's predicted path does not depend on
  z_y, so even its worst case lets x "play first": y can only react to a path x has
  already chosen. The paper: it predicts that x gets through.
* ``disentangled``: the joint model with mutual-information disentanglement; z_y moves
  y's actions, and the decoder predicts what they do to x. The paper: it predicts the
  block and plans around it.

Both x planners play the same blocker, y planning with MPC on the ``blocker`` model with
the negated objective (by default the conditional model, in which y plays second: it
reacts to x's sampled paths, as a blocker should), from the same ``starts`` start states
above the wall (fixed by ``seed``), with the same episode keys.

The measure: over the starts, the fraction of x's first worst-case predictions (the plan
made at step 0; with k H = 50 it covers the whole episode) in which x comes within the
goal radius, against the fraction of episodes in which x really does. A prediction is
optimistic where it says x gets there and x does not; pessimistic, the reverse. The test
of over-optimism is exact McNemar, one-sided: optimistic against pessimistic among the
discordant starts. The claim: the conditional model is over-optimistic (p < 0.05), the
disentangled model is not.

Ceilings (in ``planners`` by default): x also plans on the true physics of both agents,
contacts included (``matsm.planning.oracle.JointPhysics``), with the same planner and budget
against the same blocker: ``oracle_actions`` over raw actions (y's samples random action
sequences), ``oracle_prior`` over the disentangled model's latents and decoded actions (its
prior over both agents' actions, with perfect dynamics). Their executed reach is what this
planner achieves with a perfect model; the headroom is its distance from the conditional
model's, and the disentangled model's share, how much of it that model closes.

Diagnostics go with it: the gauges of x's plans (``matsm.experiments.gauges``: how often
they go through the wall, i.e. x's predicted centre deeper into the wall than any
executed step of the experiment went, which the solid wall does not allow; whether their
positions follow their actions; their predicted against achieved cost), and, as a control, how often x reaches the goal
when y is the exploration policy instead of the blocker (whether the blocker is what
stops x).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from matsm.config import to_dict
from matsm.data import policy_of
from matsm.envs import BoxBumper, config_of, make_from_dict
from matsm.experiments import report, stats
from matsm.experiments.gauges import depth_limit, episode_plan_gauges, summarize
from matsm.experiments.runs import trained_model
from matsm.models.run import Run
from matsm.planning import PlannerConfig
from matsm.planning.episode import rollouts, starts
from matsm.planning.mpc import Planner, zero_sum
from matsm.planning.oracle import JointPhysics
from matsm.planning.policies import Explore
from matsm.progress import progress_bar

MODELS = ("conditional", "disentangled")
CEILINGS = ("oracle_actions", "oracle_prior")


@dataclass(frozen=True)
class BoxBumperExperiment:
    """The run configs of the two models (trained first unless finished) and the MPC setting."""

    out: str = "runs/box_bumper"
    conditional: str = "configs/medium_box_bumper_conditional.toml"  # model "conditional"
    disentangled: str = "configs/medium_box_bumper_mi.toml"  # model "joint", mutual information
    blocker: Literal["conditional", "disentangled"] = "conditional"  # the model y plans on
    starts: int = 40
    steps: int = 50
    seed: int = 0
    figure_start: int = 0  # which start Figure 5 draws
    warmup: bool = True  # H steps of the data's exploration policy before the first plan (episode.episode)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    planners: tuple[str, ...] = (*MODELS, *CEILINGS)  # x's models played: both MODELS, and any ceilings

    def __post_init__(self):
        known = (*MODELS, *CEILINGS)
        if not set(MODELS) <= set(self.planners) or any(p not in known for p in self.planners) or len(
                set(self.planners)) < len(self.planners):
            raise ValueError(f"planners must be distinct names among {', '.join(known)}, both of "
                             f"{' and '.join(MODELS)} among them, got {list(self.planners)}")
        if self.blocker not in MODELS:
            raise ValueError(f"blocker must be one of {', '.join(MODELS)}, got {self.blocker!r}")
        if self.starts < 1 or self.steps < 1:
            raise ValueError("starts and steps must be positive")
        if not 0 <= self.figure_start < self.starts:
            raise ValueError(f"figure_start must lie in [0, {self.starts})")
        if self.planner.cooperative:
            raise ValueError("x plays against a blocker: planner.aggregate cannot be 'best'")


@dataclass(frozen=True)
class Reach(stats.Record):
    """How often a model's first plan predicts the goal and how often x reaches it (Wilson's
    intervals), and predicted minus executed over the starts, paired (the over-optimism)."""

    predicted_ci: list
    executed_ci: list
    over_optimism: stats.Paired


def load(path: str | Path, **overrides) -> BoxBumperExperiment:
    """A BoxBumperExperiment from a TOML file; keyword arguments that are not None replace its fields.

    Args:
        path: the TOML file.
        **overrides: fields to replace; None leaves the file's value.

    Returns:
        The experiment's config.
    """
    from matsm.config import load_toml

    return load_toml(BoxBumperExperiment, path, **overrides)


def preflight(cfg: BoxBumperExperiment) -> None:
    """What the configs can tell before any model trains: both run configs are of box bumper,
    the conditional model and the joint one (``ConfigError``).

    Args:
        cfg: the experiment; its ``conditional`` and ``disentangled`` run configs are read.

    Raises:
        ConfigError: when either run config is not of box_bumper, or of another kind of model than its field needs.
    """
    from matsm.config import ConfigError
    from matsm.models.config import load_config

    for name in MODELS:
        path, kind = getattr(cfg, name), "conditional" if name == "conditional" else "joint"
        rc = load_config(path)
        if rc.data.env != "box_bumper" or rc.model != kind:
            raise ConfigError(f"{path}: the box-bumper experiment's {name} needs a {kind} model of box_bumper, not a "
                              f"{rc.model} model of {rc.data.env}")


def experiment_env(data_meta: dict, steps: int) -> BoxBumper:
    """The training data's box bumper with both agents starting above the wall.

    Args:
        data_meta: the training data's meta (its ``env`` and ``env_config``).
        steps: the episode length (``max_steps``).

    Returns:
        The env, ``start = "above_wall"``.
    """
    if data_meta["env"] != "box_bumper":
        from matsm.folder import TrainError
        raise TrainError(f"the box-bumper experiment needs models of box_bumper, not {data_meta['env']}")
    config = config_of("box_bumper", data_meta["env_config"])
    return BoxBumper(dataclasses.replace(config, start="above_wall", max_steps=steps))


def models_of(folders: dict) -> dict:
    """``run_models``' models from trained run folders ({field of MODELS: folder}).

    Args:
        folders: {field of MODELS: a finished run folder}, both fields.

    Returns:
        {field of MODELS: (model, params, data)}.
    """
    return {name: Run.open(folders[name]).model_and_params() for name in MODELS}


def summary(result: dict) -> dict:
    """The experiment in a few numbers (a sweep's point): each model's predicted and executed
    reach, and the disentangled model's reach minus the conditional one's, paired.

    Args:
        result: ``run``'s (or ``rescore``'s) result.

    Returns:
        {"claim", "disentangled_minus_conditional" (the paired difference of executed reach), its "ci" and "n",
        "models": {x's model: its predicted and executed reach, optimistic and pessimistic starts}}.
    """
    reach = result["reach_disentangled_vs_conditional"]
    return {"claim": result["claim"], "disentangled_minus_conditional": reach.diff, "ci": list(reach.diff_ci),
            "n": reach.n, "models": {m: {k: r[k] for k in ("predicted", "executed", "optimistic", "pessimistic")}
                                     for m, r in result["models"].items()}}


def mcnemar_greater(optimistic: int, pessimistic: int) -> float:
    """Exact one-sided McNemar p: more optimistic than pessimistic discordant pairs than chance.

    Args:
        optimistic: starts whose prediction reaches the goal and whose episode does not.
        pessimistic: starts whose episode reaches the goal and whose prediction does not.

    Returns:
        The p-value (binomial, one-sided, of optimistic among the discordant); 1.0 where none are discordant.
    """
    from scipy import stats

    n = optimistic + pessimistic
    return float(stats.binomtest(optimistic, n, 0.5, alternative="greater").pvalue) if n else 1.0


def run(cfg: BoxBumperExperiment, progress: bool = True) -> dict:
    """The experiment of the config: its checks, its two models trained unless finished, then ``run_models``.

    Args:
        cfg: the experiment.
        progress: show progress bars (training and play).

    Returns:
        ``run_models``' result.
    """
    preflight(cfg)
    return run_models(cfg, {name: trained_model(getattr(cfg, name), progress=progress) for name in MODELS}, progress)


def run_models(cfg: BoxBumperExperiment, models: dict, progress: bool = True) -> dict:
    """Every planner of ``cfg.planners`` played as x against the blocker from the same starts and keys, judged.

    Args:
        cfg: the experiment.
        models: {"conditional": (model, params, data), "disentangled": (...)}, trained; the conditional's data
            give the env, the exploration policy and the wall depth reached in the data.
        progress: show a progress bar over x's planners.

    Returns:
        The result: the config, the env's config, per x planner its reach, McNemar p, gauges and per-start
        outcomes ("models"), Figure 5's paths ("figure5"), the horizon, and ``judged``'s entries.
    """
    for name, (model, _, _) in models.items():
        expected = "conditional" if name == "conditional" else "joint"
        if model.name != expected:
            from matsm.folder import TrainError
            raise TrainError(f"{name}: expected a {expected} model, got {model.name}")
    data = models["conditional"][2]
    env = experiment_env(data.meta, cfg.steps)
    planners = {name: Planner(m, p, env.cost, cfg.planner) for name, (m, p, _) in models.items()}
    h = planners["conditional"].steps
    prior, prior_params, _ = models["disentangled"]
    planners |= {"oracle_actions": Planner(JointPhysics(env, steps=h), {}, env.cost, cfg.planner),
                 "oracle_prior": Planner(JointPhysics(env, prior), prior_params, env.cost, cfg.planner)}
    blocker = planners[cfg.blocker]
    explore = policy_of(data.meta)
    in_data = depth_limit(env, jnp.asarray(data.obs[..., :2]))
    states, keys = starts(env, jax.random.PRNGKey(cfg.seed), cfg.starts)
    results, figure = {}, {}
    with progress_bar("box bumper", total=len(cfg.planners), unit="models", enabled=progress) as bar:
        for name in cfg.planners:
            x = planners[name]
            ep = rollouts(env, (x, blocker), keys, states, cfg.warmup, explore)
            control = rollouts(env, (x, Explore(explore)), keys, states, cfg.warmup, explore)
            plans, against = ep.predicted[0], ep.against[0][0]  # [R, decisions, k H, C]
            predicted = np.asarray(jnp.any(env.reached(plans[:, 0, :, :2]), -1))
            every = np.asarray(jnp.any(env.reached(plans[..., :2]), -1))  # [R, decisions]
            executed = np.asarray(jnp.any(env.reached(ep.pos[:, 1:, 0]), -1))
            optimistic, pessimistic = int(np.sum(predicted & ~executed)), int(np.sum(~predicted & executed))
            deepest = jnp.maximum(jnp.maximum(depth_limit(env, ep.pos), depth_limit(env, control.pos)), in_data)
            g = episode_plan_gauges(env, zero_sum(env.cost, 0), 0, deepest, ep)  # [R, decisions] each
            results[name] = {
                "predicted": float(predicted.mean()), "executed": float(executed.mean()),
                "executed_vs_exploration": float(jnp.mean(jnp.any(env.reached(control.pos[:, 1:, 0]), -1))),
                "through_wall_first": float(jnp.mean(g["through_wall"][:, 0])),
                "through_wall": float(jnp.mean(g["through_wall"])), "deepest_executed": np.asarray(deepest).tolist(),
                "gauges": summarize(g),
                "every_decision": float(every.mean()),
                "optimistic": optimistic, "pessimistic": pessimistic,
                "p_over_optimistic": mcnemar_greater(optimistic, pessimistic),
                "predicted_final_distance": float(jnp.mean(env.goal_distance(plans[:, 0, -1, :2]))),
                "executed_final_distance": float(jnp.mean(env.goal_distance(ep.pos[:, -1, 0]))),
                "per_start": {"predicted": predicted.tolist(), "executed": executed.tolist()},
                "stats": reach_of(predicted, executed)}
            s = cfg.figure_start
            figure[name] = {"predicted_x": np.asarray(plans[s, 0, :, :2]).tolist(),
                            "predicted_y": np.asarray(against[s, 0, :, :2]).tolist(),
                            "executed": np.asarray(ep.pos[s]).tolist()}
            bar.advance(1, model=name, predicted=results[name]["predicted"], executed=results[name]["executed"])
    return {"config": dataclasses.asdict(cfg), "env_config": to_dict(env.config), "models": results, "figure5": figure,
            "horizon": int(h), **judged(results)}


def reach_of(predicted, executed) -> Reach:
    """The ``Reach`` of per-start outcomes: Wilson's interval of each rate, and predicted minus executed, paired.

    Args:
        predicted: per start, whether x's first worst-case plan reaches the goal [starts].
        executed: per start, whether x reaches it in the episode [starts].

    Returns:
        Their Reach.
    """
    return Reach(stats.wilson(predicted), stats.wilson(executed), stats.paired(predicted, executed))


def judged(models: dict) -> dict:
    """From every model's per-start reach: the two models' executed reach paired, the ceilings
    and the claim.

    Args:
        models: {x's planner: its result}, both MODELS among them (``per_start``, ``predicted``, ``executed``,
            ``p_over_optimistic``).

    Returns:
        {"reach_disentangled_vs_conditional": the disentangled minus the conditional, paired; "ceilings":
        ``ceilings``'; "claim": ``claim``'s}.
    """
    reach = stats.paired(*(models[m]["per_start"]["executed"] for m in ("disentangled", "conditional")))
    return {"reach_disentangled_vs_conditional": reach, "ceilings": ceilings(models), "claim": claim(models, reach)}


def rescore(result: dict) -> dict:
    """A box bumper result's JSON (``write``'s) scored again with today's statistics from its
    per-start reach (``matsm rescore``); plays nothing.

    Args:
        result: the JSON, loaded.

    Returns:
        The result with each model's ``stats`` and ``judged``'s entries recomputed.
    """
    models = {m: {**r, "stats": reach_of(*(np.asarray(r["per_start"][k], float) for k in ("predicted", "executed")))}
              for m, r in result["models"].items()}
    return {**result, "models": models, **judged(models)}


def ceilings(results: dict) -> dict:
    """Per ceiling played: x's executed reach on it against the disentangled model's (paired
    over starts: the ceiling minus it), the headroom it leaves the conditional model (its
    reach minus the conditional's) and the disentangled model's share of that.

    Args:
        results: {x's planner: its result with ``per_start`` outcomes}; ceilings not among them are left out.

    Returns:
        {ceiling: its ``stats.Ceiling``}.
    """
    def reach(m):
        return np.asarray(results[m]["per_start"]["executed"], float)

    return {c: stats.Ceiling.of(stats.paired(reach(c), reach("disentangled")),
                                stats.headroom(-reach("conditional").mean(), -reach("disentangled").mean(),
                                               -reach(c).mean()))
            for c in CEILINGS if c in results}


def claim(results: dict, reach: stats.Paired) -> dict:
    """The paper's Figure 5 claims, each decided: the conditional model over-optimistic
    (McNemar), the disentangled not; the conditional's over-optimism (predicted minus executed
    reach, paired over starts) greater; x reaching the goal more often on the disentangled
    model, by the paired interval of the two models' executed reach (the same starts and keys).

    Args:
        results: {x's planner: its result}, both MODELS among them.
        reach: the disentangled model's executed reach minus the conditional's, paired over starts.

    Returns:
        {claim: True or False; for "disentangled_reaches_more", ``stats.verdict``'s word}.
    """
    cond, dis = results["conditional"], results["disentangled"]
    return {"conditional_over_optimistic": cond["p_over_optimistic"] < 0.05,
            "disentangled_not_over_optimistic": dis["p_over_optimistic"] >= 0.05,
            "conditional_more_optimistic": cond["predicted"] - cond["executed"] > dis["predicted"] - dis["executed"],
            "disentangled_reaches_more": stats.verdict(reach, 1)}


def markdown(result: dict) -> str:
    """The result's page: per x planner its reach, McNemar p and gauges, then the claim and the ceilings.

    Args:
        result: ``run``'s (or ``rescore``'s) result, with its records.

    Returns:
        The markdown text.
    """
    cfg, pc = result["config"], result["config"]["planner"]
    lines = [f"# Box bumper: worst-case predictions against outcomes ({cfg['starts']} starts above the wall, "
             f"seed {cfg['seed']})", "",
             f"x plans max-min (N = {pc['restarts']}, m = {pc['opponent_samples']}, k = {pc['segments']}, "
             f"{pc['iterations']} Adam iterations) on each model against the same blocker (y's MPC on the "
             f"{cfg['blocker']} model). Predicted: x's first worst-case plan reaches the goal; executed: x reaches "
             "it in the episode. p: exact one-sided McNemar, optimistic against pessimistic starts.", "",
             "| x's model | predicted reach | executed reach | optimistic / pessimistic starts | p (over-optimistic) "
             "| every plan reaches | final distance predicted / executed | plans through the wall (first / all) "
             "| executed reach, y exploring |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, r in result["models"].items():
        ci = {k: "[{:.0%}, {:.0%}]".format(*getattr(r["stats"], f"{k}_ci")) for k in ("predicted", "executed")}
        lines.append(f"| {name} | {r['predicted']:.0%} {ci['predicted']} | {r['executed']:.0%} {ci['executed']} | "
                     f"{r['optimistic']} / "
                     f"{r['pessimistic']} | {r['p_over_optimistic']:.3g} | {r['every_decision']:.0%} | "
                     f"{r['predicted_final_distance']:.3f} / {r['executed_final_distance']:.3f} | "
                     f"{r['through_wall_first']:.0%} / {r['through_wall']:.0%} | {r['executed_vs_exploration']:.0%} |")
    lines += ["", "Gauges of all of x's plans (consistency: distance of its planned positions from where its "
              "planned actions take it in the true physics, against y's predicted actions; continuity: its first "
              "position against the true one; costs against the y path each plan was chosen against):", "",
              "| x's model | consistency | continuity | overspeed steps | inside steps | predicted cost | "
              "achieved cost |", "|---|---|---|---|---|---|---|"]
    for name, r in result["models"].items():
        g = r["gauges"]
        lines.append(f"| {name} | {g['consistency']:.3f} | {g['continuity']:.3f} | {g['overspeed']:.1%} | "
                     f"{g['inside']:.1%} | {g['predicted_cost']:.2f} | {g['achieved_cost']:.2f} |")
    c, reach = result["claim"], result["reach_disentangled_vs_conditional"]
    held = all(v is True or str(v).startswith("holds") for v in c.values())
    lines += ["", f"Claim (the conditional model is over-optimistic, the disentangled model is not): "
              f"{'reproduced' if held else 'not reproduced'}: conditional over-optimistic "
              f"{'yes' if c['conditional_over_optimistic'] else 'no'}; disentangled not over-optimistic "
              f"{'yes' if c['disentangled_not_over_optimistic'] else 'no'}; conditional more optimistic "
              f"{'yes' if c['conditional_more_optimistic'] else 'no'}; x reaches the goal more often on the "
              f"disentangled model: {c['disentangled_reaches_more']} (paired over starts, disentangled minus "
              f"conditional: {reach.diff:+.0%} [{reach.diff_ci[0]:+.0%}, {reach.diff_ci[1]:+.0%}]).",
              "", "Intervals: Wilson's 95% for the reach rates; the paired 95% interval (`stats.mean_interval`) for "
              "the difference."]
    for c, d in result.get("ceilings", {}).items():
        lines.append(f"- Ceiling {c}: x reaches the goal {d.diff:+.0%} [{d.diff_ci[0]:+.0%}, "
                     f"{d.diff_ci[1]:+.0%}] more often than on the disentangled model (paired); headroom over "
                     f"the conditional model {d.headroom:+.0%}, the disentangled model's share of it "
                     + ("- (no headroom)." if np.isnan(d.share) else f"{d.share:.0%}."))
    return "\n".join(lines) + "\n"


def write(result: dict, out: str | Path) -> list[Path]:
    """box_bumper.{json,md} and figure5.png in out.

    Args:
        result: ``run``'s result.
        out: the folder.

    Returns:
        The paths written.
    """
    return report.write(out, "box_bumper", result, markdown(result),
                        figures=(lambda r, o: plot_figure5(r, o / "figure5.png"),))


def number_segments(ax, xy: np.ndarray, horizon: int, color) -> None:
    """Label the end of each segment of a path [T, 2] with its order in time (1, 2, ...).

    Args:
        ax: the matplotlib axes.
        xy: the path [T, 2].
        horizon: the segment length H: a label at steps H - 1, 2 H - 1, ...
        color: the labels' colour.
    """
    for i, point in enumerate(xy[horizon - 1::horizon], start=1):
        ax.annotate(str(i), point, color=color, fontsize=7, ha="center", va="center", weight="bold",
                    xytext=(0, 7), textcoords="offset points")


def plot_figure5(result: dict, out) -> Path:
    """Figure 5: per x-model, its first worst-case prediction (segments numbered) and the
    episode executed against the blocker, from the same start.

    Args:
        result: ``run``'s result (its ``figure5``, ``env_config`` and ``horizon``).
        out: the PNG's path.

    Returns:
        The path written.
    """
    from matsm.plot import AGENT_COLORS, draw_arena, draw_trajectory, plt, save_figure  # matplotlib only when drawing
    env = make_from_dict("box_bumper", result["env_config"])
    h, size = result["horizon"], env.config.agent.size
    models = result["figure5"]
    fig, axes = plt.subplots(len(models), 2, figsize=(8.6, 4.9 * len(models)), squeeze=False)
    for row, (name, f) in zip(axes, models.items()):
        r = result["models"][name]
        draw_arena(row[0], env)
        executed = np.asarray(f["executed"])
        for i, key in enumerate(("predicted_x", "predicted_y")):
            xy = np.asarray(f[key])
            draw_trajectory(row[0], xy, AGENT_COLORS[i], size, label=f"{env.agents[i]}, predicted",
                            start=executed[0, i], ls="--")
            number_segments(row[0], xy, h, AGENT_COLORS[i])
        row[0].set_title(f"{name}: x's worst case at step 0\n(reach predicted in {r['predicted']:.0%} of starts)",
                         fontsize=9)
        draw_arena(row[1], env)
        for i, agent in enumerate(env.agents):
            draw_trajectory(row[1], executed[:, i], AGENT_COLORS[i], size, label=f"{agent}, executed")
            number_segments(row[1], executed[1:, i], h, AGENT_COLORS[i])
        row[1].set_title(f"{name}: executed against the blocker\n(reached in {r['executed']:.0%} of starts)",
                         fontsize=9)
        for ax in row:
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=3, fontsize=7, frameon=False)
    fig.suptitle(f"Box bumper: x (blue) to the goal, y (red) blocking; start {result['config']['figure_start']}",
                 fontsize=10)
    return save_figure(fig, out)
