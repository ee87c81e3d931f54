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

# agent x (predator) blue, agent y (prey) red, as in the paper; then any others
AGENT_COLORS = ("tab:blue", "tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:olive")
MARK_EVERY = 10


def extent(env, positions: np.ndarray) -> float:
    """The half size of the square to draw: a particle env's arena, else what the positions span.

    Args:
        env: the env drawn.
        positions: the positions to fit, [..., 2].

    Returns:
        The half size (1.0 for no positions and no arena).
    """
    if isinstance(env, ParticleEnv):
        return env.arena
    return float(np.abs(positions).max()) if positions.size else 1.0


def draw_arena(ax, env, a: float | None = None) -> None:
    """The arena's square, and a particle env's walls, safe zone and goal.

    Args:
        ax: the matplotlib axes to draw on.
        env: the env drawn.
        a: the square's half size; None: a particle env's arena.

    Raises:
        ValueError: when ``a`` is None and ``env`` is not a particle env.
    """
    if isinstance(env, ParticleEnv):
        a = env.arena if a is None else a
        ax.add_patch(Rectangle((-a, -a), 2 * a, 2 * a, fill=False, lw=1.5, color="black"))
        for r in env.obstacles:
            ax.add_patch(Rectangle((r.center[0] - r.half[0], r.center[1] - r.half[1]),
                                   2 * r.half[0], 2 * r.half[1],
                                   color="0.35", zorder=2))
        zone = getattr(env.config, "safe_zone", None)
        if zone is not None:
            ax.add_patch(Rectangle((zone.center[0] - zone.half[0], zone.center[1] - zone.half[1]),
                                   2 * zone.half[0], 2 * zone.half[1], color="tab:green", alpha=0.25, lw=0,
                                   label="safe zone"))
        goal = getattr(env.config, "goal", None)
        if goal is not None:
            ax.add_patch(CirclePatch(goal, env.config.goal_radius, color="tab:green", alpha=0.5, label="goal"))
    elif a is None:
        raise ValueError("draw_arena needs the half size a of an env without an arena")
    ax.set_xlim(-a * 1.12, a * 1.12)  # soft contacts let agents' centres sink a little into the sides
    ax.set_ylim(-a * 1.12, a * 1.12)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def draw_trajectory(ax, xy: np.ndarray, color, radius: float, label: str | None = None, start=None,
                    **line) -> None:
    """One agent's path: its body at the start, dots every MARK_EVERY steps.

    Args:
        ax: the matplotlib axes to draw on.
        xy: the agent's positions, [T, 2].
        color: the line's, dots' and body's colour.
        radius: the body's radius.
        label: the line's legend label; None: none.
        start: [2], the true start of a predicted path (its body drawn there, joined to the path's first
            point, so that a prediction that begins off the true state shows it); None: ``xy``'s first.
        **line: more keywords of the line's ``ax.plot`` (``alpha``, ``ls``).
    """
    path = xy if start is None else np.concatenate([np.reshape(start, (1, 2)), xy])
    ax.plot(path[:, 0], path[:, 1], color=color, lw=1.2, label=label, **line)
    ax.plot(xy[::MARK_EVERY, 0], xy[::MARK_EVERY, 1], "o", color=color, ms=3.5)
    ax.add_patch(CirclePatch(path[0], radius, color=color, alpha=0.35, zorder=3))


def draw_episodes(ax, env, positions: np.ndarray, a: float | None = None) -> None:
    """Episodes' paths in the arena, each agent in its colour, with a legend of the agents beneath.

    Args:
        ax: the matplotlib axes to draw on.
        env: the env (its spec names the agents).
        positions: the agents' positions, [episodes, T, agents, 2].
        a: the arena's half size; None: ``extent``'s.
    """
    draw_arena(ax, env, extent(env, positions) if a is None else a)
    for e, traj in enumerate(positions):
        for i, agent in enumerate(env.spec.agents):  # the spec: host envs too
            size = env.scene.circles[i].size if isinstance(env, ParticleEnv) else 0.05
            draw_trajectory(ax, traj[:, i], AGENT_COLORS[i % len(AGENT_COLORS)], size,
                            label=agent if e == 0 else None, alpha=0.9)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=4, fontsize=8, frameon=False)


def draw_occupancy(ax, env, positions: np.ndarray) -> None:
    """A log-scale histogram of where all agents were, in the arena.

    Args:
        ax: the matplotlib axes to draw on.
        env: the env drawn.
        positions: every agent's positions, [..., 2], all counted.
    """
    a = extent(env, positions)
    h, xe, ye = np.histogram2d(positions[..., 0].ravel(), positions[..., 1].ravel(), bins=60,
                               range=[[-a, a], [-a, a]])
    ax.imshow(np.log1p(h.T), origin="lower", extent=(xe[0], xe[-1], ye[0], ye[-1]), cmap="viridis")
    draw_arena(ax, env, a)
    ax.set_title("where the agents were (log count)", fontsize=9)


def save_figure(fig, out: str | os.PathLike) -> Path:
    """Write a PNG atomically (temporary file, then rename) and close the figure.

    Args:
        fig: the matplotlib figure; closed even where writing fails.
        out: the PNG's path.

    Returns:
        ``out``, as a Path.
    """
    try:
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=130, bbox_inches="tight", format="png")
    finally:
        plt.close(fig)
    return Path(out)


def plot_data(env, obs: np.ndarray, title: str, out, shown: int = 4) -> Path:
    """Sample episodes next to the occupancy of the whole dataset, at the spec's positions.

    Args:
        env: the dataset's env; its spec's ``position`` names the two features plotted.
        obs: the dataset's observations, [E, T + 1, A, D].
        title: the figure's title.
        out: the PNG's path.
        shown: how many episodes are drawn (the first ones).

    Returns:
        The PNG's path.

    Raises:
        ValueError: when the env's spec names no 2-D position.
    """
    if len(env.spec.position) != 2:
        raise ValueError(f"{env.name}'s spec names no 2-D position to plot (position: {env.spec.position})")
    positions = obs[..., list(env.spec.position)]
    fig, (left, right) = plt.subplots(1, 2, figsize=(9.5, 4.8))
    draw_episodes(left, env, positions[:shown], extent(env, positions))
    left.set_title(f"{min(shown, len(obs))} episodes, dots every {MARK_EVERY} steps", fontsize=9)
    draw_occupancy(right, env, positions)
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, out)
