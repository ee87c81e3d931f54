"""Figures in the style of the paper's Figure 3: the arena, its wall, safe zone and goal,
and trajectories marked every 10 steps (the models' segment length)."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle as CirclePatch  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from matsm.envs.particle import ParticleEnv  # noqa: E402
from matsm.io import atomic_path  # noqa: E402

AGENT_COLORS = ("tab:blue", "tab:red")  # agent x (predator) blue, agent y (prey) red, as in the paper
MARK_EVERY = 10


def draw_arena(ax, env: ParticleEnv) -> None:
    a = env.arena
    ax.add_patch(Rectangle((-a, -a), 2 * a, 2 * a, fill=False, lw=1.5, color="black"))
    for r in env.obstacles:
        ax.add_patch(Rectangle((r.center[0] - r.half[0], r.center[1] - r.half[1]), 2 * r.half[0], 2 * r.half[1],
                               color="0.35", zorder=2))
    zone = getattr(env.config, "safe_zone", None)
    if zone is not None:
        ax.add_patch(Rectangle((zone.center[0] - zone.half[0], zone.center[1] - zone.half[1]),
                               2 * zone.half[0], 2 * zone.half[1], color="tab:green", alpha=0.25, lw=0,
                               label="safe zone"))
    goal = getattr(env.config, "goal", None)
    if goal is not None:
        ax.add_patch(CirclePatch(goal, env.config.goal_radius, color="tab:green", alpha=0.5, label="goal"))
    ax.set_xlim(-a * 1.12, a * 1.12)  # soft contacts let agents' centres sink a little into the sides
    ax.set_ylim(-a * 1.12, a * 1.12)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def draw_trajectory(ax, xy: np.ndarray, color, radius: float, label: str | None = None, **line) -> None:
    """xy: [T, 2]. The agent's body at the start, dots every MARK_EVERY steps."""
    ax.plot(xy[:, 0], xy[:, 1], color=color, lw=1.2, label=label, **line)
    ax.plot(xy[::MARK_EVERY, 0], xy[::MARK_EVERY, 1], "o", color=color, ms=3.5)
    ax.add_patch(CirclePatch(xy[0], radius, color=color, alpha=0.35, zorder=3))


def draw_episodes(ax, env: ParticleEnv, positions: np.ndarray) -> None:
    """positions: [episodes, T, agents, 2]."""
    draw_arena(ax, env)
    for e, traj in enumerate(positions):
        for i, agent in enumerate(env.agents):
            draw_trajectory(ax, traj[:, i], AGENT_COLORS[i], env.scene.circles[i].size,
                            label=agent if e == 0 else None, alpha=0.9)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=4, fontsize=8, frameon=False)


def draw_occupancy(ax, env: ParticleEnv, positions: np.ndarray) -> None:
    """A log-scale histogram of where all agents were, over all of positions [..., 2]."""
    a = env.arena
    h, xe, ye = np.histogram2d(positions[..., 0].ravel(), positions[..., 1].ravel(), bins=60,
                               range=[[-a, a], [-a, a]])
    ax.imshow(np.log1p(h.T), origin="lower", extent=(xe[0], xe[-1], ye[0], ye[-1]), cmap="viridis")
    draw_arena(ax, env)
    ax.set_title("where the agents were (log count)", fontsize=9)


def save_figure(fig, out: str | os.PathLike) -> Path:
    """Write a PNG atomically (temporary file, then rename) and close the figure."""
    try:
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=130, bbox_inches="tight", format="png")
    finally:
        plt.close(fig)
    return Path(out)


def plot_data(env: ParticleEnv, obs: np.ndarray, title: str, out, shown: int = 4) -> Path:
    """Sample episodes next to the occupancy of the whole dataset. obs: [E, T + 1, A, D]."""
    positions = obs[..., :2]
    fig, (left, right) = plt.subplots(1, 2, figsize=(9.5, 4.8))
    draw_episodes(left, env, positions[:shown])
    left.set_title(f"{min(shown, len(obs))} episodes, dots every {MARK_EVERY} steps", fontsize=9)
    draw_occupancy(right, env, positions)
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, out)


def plot_errors(result: dict, out) -> Path:
    """Open-loop position error against prediction step, one line per model (+- 1 s.e.)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    colors = {"single_step": "tab:orange", "tsm_encoder": "tab:blue"}  # other columns: the TSM's prior
    labels = {"single_step": "single-step MLP (true actions)", "tsm_encoder": "TSM, latents from its encoder"}
    for name, series in result["per_step"].items():
        mean, sem = np.asarray(series["mean"]), np.asarray(series["sem"])
        color, label = colors.get(name, "tab:green"), labels.get(name, name.replace("_", " "))
        steps = np.arange(1, len(mean) + 1)
        line, = ax.plot(steps, mean, color=color, label=label)
        ax.fill_between(steps, mean - sem, mean + sem, color=line.get_color(), alpha=0.2, lw=0)
    for s in range(result["horizon"], len(mean) + 1, result["horizon"]):
        ax.axvline(s + 0.5, color="0.85", lw=0.8, zorder=0)
    ax.set_xlabel("steps predicted open loop")
    ax.set_ylabel("position error")
    ax.set_title(f"{result['env']}: {result['episodes']} held-out episodes x {result['agents']} agents", fontsize=10)
    ax.legend(fontsize=8)
    return save_figure(fig, out)


def plot_table1(result: dict, out) -> Path:
    """Table 1 as bars: mean +- standard deviation per start and predator, one panel per prey
    policy, the paper's numbers as black ticks."""
    from matsm.experiments.table1 import COLUMNS, PAPER, ROWS

    colors = {"ours": "tab:blue", "single_step": "tab:orange", "random": "0.6"}
    preys = list(result["cells"])
    fig, axes = plt.subplots(1, len(preys), figsize=(4.2 * len(preys), 3.8), sharey=True, squeeze=False)
    width = 0.26
    for ax, prey in zip(axes[0], preys):
        for c, col in enumerate(COLUMNS):
            x = np.arange(len(ROWS)) + (c - 1) * width
            cells = [result["cells"][prey][row][col] for row in ROWS]
            ax.bar(x, [v["mean"] for v in cells], width, yerr=[v["std"] for v in cells], capsize=3,
                   color=colors[col], label=col.replace("_", " "))
            ax.plot(x, [PAPER[row][col] for row in ROWS], "_", color="black", ms=14, mew=2,
                    label="paper" if c == 0 else None)
        ax.set_xticks(np.arange(len(ROWS)), [r.replace("_", " ") for r in ROWS])
        ax.set_title(f"prey: {prey}" + (" (headline)" if prey == result["headline_prey"] else ""), fontsize=10)
    axes[0, 0].set_ylabel("mean distance to the prey outside the safe zone")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"Table 1: {result['config']['rollouts']} rollouts per bar, lower is better", fontsize=10)
    return save_figure(fig, out)


def plot_figure3(result: dict, out) -> list[Path]:
    """figure3_chase.png (each model's first plan, predicted against executed) and
    figure3_safe_zone.png (the TSM's worst- and best-case predictions)."""
    from matsm.envs import make

    fig3, out = result["figure3"], Path(out)
    env = make("predator_prey_safe_zone")
    fig, axes = plt.subplots(1, len(fig3["chase"]), figsize=(4.6 * len(fig3["chase"]), 4.9), squeeze=False)
    for ax, (name, c) in zip(axes[0], fig3["chase"].items()):
        draw_arena(ax, env)
        executed = np.asarray(c["executed"])
        for i, agent in enumerate(env.agents):
            draw_trajectory(ax, executed[:, i], AGENT_COLORS[i], env.scene.circles[i].size, label=f"{agent}, executed")
        draw_trajectory(ax, np.asarray(c["predicted"]), AGENT_COLORS[0], env.scene.circles[0].size,
                        label="predator, first plan", ls="--")
        draw_trajectory(ax, np.asarray(c["predicted_prey"]), AGENT_COLORS[1], env.scene.circles[1].size,
                        label="prey, worst case of the plan", ls="--")
        ax.set_title(f"{name.replace('_', ' ')}: plans through the wall {c['gauges']['through_wall']:.0%}", fontsize=9)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=2, fontsize=7, frameon=False)
    fig.suptitle("predicted (dashed) and executed (solid): the predator's first 5-segment plan", fontsize=10)
    paths = [save_figure(fig, out / "figure3_chase.png")]
    fig, axes = plt.subplots(1, 2, figsize=(9.2, 4.9))
    for ax, (case, p) in zip(axes, fig3["safe_zone"].items()):
        draw_arena(ax, env)
        for i, who in enumerate(("predator", "prey")):
            draw_trajectory(ax, np.asarray(p[who]), AGENT_COLORS[i], env.scene.circles[i].size, label=who)
        ax.set_title(f"{case} case for the predator (predicted cost {p['cost']:.1f})", fontsize=9)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=2, fontsize=8, frameon=False)
    fig.suptitle("TSM predictions in the safe-zone domain: max-min (left) and cooperative (right)", fontsize=10)
    paths.append(save_figure(fig, out / "figure3_safe_zone.png"))
    return paths


def number_segments(ax, xy: np.ndarray, horizon: int, color) -> None:
    """Label the end of each segment of a path [T, 2] with its order in time (1, 2, ...)."""
    for i, point in enumerate(xy[horizon - 1::horizon], start=1):
        ax.annotate(str(i), point, color=color, fontsize=7, ha="center", va="center", weight="bold",
                    xytext=(0, 7), textcoords="offset points")


def plot_figure5(result: dict, out) -> Path:
    """Figure 5: per x-model, its first worst-case prediction (segments numbered) and the
    episode executed against the blocker, from the same start."""
    from matsm.envs import make_from_dict

    env = make_from_dict("box_bumper", result["env_config"])
    h, size = result["horizon"], env.config.agent.size
    models = result["figure5"]
    fig, axes = plt.subplots(len(models), 2, figsize=(8.6, 4.9 * len(models)), squeeze=False)
    for row, (name, f) in zip(axes, models.items()):
        r = result["models"][name]
        draw_arena(row[0], env)
        for i, key in enumerate(("predicted_x", "predicted_y")):
            xy = np.asarray(f[key])
            draw_trajectory(row[0], xy, AGENT_COLORS[i], size, label=f"{env.agents[i]}, predicted", ls="--")
            number_segments(row[0], xy, h, AGENT_COLORS[i])
        row[0].set_title(f"{name}: x's worst case at step 0 (reach predicted in {r['predicted']:.0%} of starts)",
                         fontsize=9)
        draw_arena(row[1], env)
        executed = np.asarray(f["executed"])
        for i, agent in enumerate(env.agents):
            draw_trajectory(row[1], executed[:, i], AGENT_COLORS[i], size, label=f"{agent}, executed")
            number_segments(row[1], executed[1:, i], h, AGENT_COLORS[i])
        row[1].set_title(f"{name}: executed against the blocker (reached in {r['executed']:.0%})", fontsize=9)
        for ax in row:
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=3, fontsize=7, frameon=False)
    fig.suptitle(f"Box bumper: x (blue) to the goal, y (red) blocking; start {result['config']['figure_start']}",
                 fontsize=10)
    return save_figure(fig, out)


def plot_freeze(result: dict, out) -> Path:
    """Figure 6: per model, one held-out past with x's latents frozen (left) and y's (right):
    the frozen agent's predictions in blue, the sampled agent's in red, the episode's true
    paths (x magenta, y cyan) for reference."""
    from matsm.envs import make_from_dict

    models = result["models"]
    fig, axes = plt.subplots(len(models), 2, figsize=(8.6, 4.9 * len(models)), squeeze=False)
    for row, m in zip(axes, models):
        env = make_from_dict(m["env"], m["env_config"])
        for ax, frozen in zip(row, ("x", "y")):
            f = m["figure"][frozen]
            draw_arena(ax, env)
            original = np.asarray(f["original"])  # [(k + 1) H, 2, 2]
            start = original[m["horizon"] - 1]  # the last past step: where the predictions start
            for i, color in enumerate(("magenta", "cyan")):
                ax.plot(original[:, i, 0], original[:, i, 1], color=color, lw=1.5, label=f"{env.agents[i]}, true")
            predicted = np.asarray(f["predicted"])  # [S, k H, 2, 2]
            frozen_i = 0 if frozen == "x" else 1
            for s, traj in enumerate(predicted):
                for i in (0, 1):
                    xy = np.concatenate([start[None, i], traj[:, i]])
                    color = "tab:blue" if i == frozen_i else "tab:red"
                    label = (f"{env.agents[i]}, {'frozen' if i == frozen_i else 'sampled'}") if s == 0 else None
                    ax.plot(xy[:, 0], xy[:, 1], color=color, lw=0.8, alpha=0.5, label=label)
            spread = m["freeze"][frozen]
            ax.set_title(f"{Path(m['run']).name}: {frozen} frozen; action spread x {spread['actions_x']:.2g}, "
                         f"y {spread['actions_y']:.2g}", fontsize=8)
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=2, fontsize=7, frameon=False)
    fig.suptitle("Freeze experiment: one agent's latents fixed, the other's drawn from the prior", fontsize=10)
    return save_figure(fig, out)
