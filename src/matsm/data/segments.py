"""(past, future) segment windows for the Temporal Segment Models.

A window starting at step t of an episode covers steps t .. t + 2H - 1: the past segment
(X-, U-) is its first H steps and the future (X+, U+) the next H. A step is the
environment's model features of obs_t followed by the action taken there, u_t. As in the
paper's appendix, position features (the spec's ``offset_features``) are offset by their value
at the window's first step, so one model serves every place in the arena (and, in
predator-prey, both agents); the vector to the wall is left as it is.

Windows are per agent (``joint=False``: one window per episode, start and agent) or joint
(``joint=True``: both agents' steps side by side, for the two-agent models). A window lies
inside its episode: it starts at 0 .. length - 2H (``Dataset.lengths``). Batches are
gathered by index arithmetic inside jit from the dataset's steps, episode after episode as
the dataset keeps them (no padding): no Python loop per sample. Only the dataset's spec is
read; the env is not built.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from matsm.data.dataset import Dataset


class Segments:
    def __init__(self, data: Dataset, horizon: int, joint: bool = False, episodes=None):
        """episodes: indices of the episodes to draw windows from (default: all)."""
        if horizon < 1 or 2 * horizon > data.lengths.max():
            raise ValueError(f"segments of {horizon} steps need episodes of at least {2 * horizon} steps; "
                             f"this dataset's longest has {data.lengths.max()}")
        spec = data.spec
        self.horizon, self.joint = horizon, joint
        self.offset = spec.offset_features
        self.features = spec.model_features
        self.action_dim = spec.action_dim
        # steps: [S, A, features + action_dim], each episode's after the one before
        self.steps = jnp.asarray(np.concatenate([data.step_obs()[..., :self.features], data.actions], -1))
        e = np.arange(data.episodes) if episodes is None else np.asarray(episodes)
        in_range = e.size == 0 or (e.min() >= 0 and e.max() < data.episodes)
        if e.ndim != 1 or not np.issubdtype(e.dtype, np.integer) or not in_range:
            raise ValueError(f"episodes must be indices in [0, {data.episodes}), got {episodes!r}")
        a = np.zeros(1, int) if joint else np.arange(spec.num_agents)
        starts = np.maximum(data.lengths[e] - 2 * horizon + 1, 0)  # windows per episode and agent
        ep = np.repeat(e, starts * len(a))
        first = np.repeat(np.cumsum(starts) - starts, starts)  # where each episode's starts begin
        row = np.repeat(np.arange(starts.sum()) - first + np.repeat(data.first[e], starts), len(a))
        grid = np.stack([ep, row, np.tile(a, starts.sum())], -1)  # episode-major, then start, then agent
        # [N, 3]: episode, the window's first step as a row of steps, agent
        self.windows = jnp.asarray(grid, jnp.int32).reshape(-1, 3)

    @property
    def channels(self) -> int:
        """Features per step (per agent): model features then the action components."""
        return self.features + self.action_dim

    def __len__(self) -> int:
        return self.windows.shape[0]

    def order(self, seed: int) -> np.ndarray:
        """A permutation of the windows, the same for the same seed.

        Args:
            seed: the shuffle's seed.

        Returns:
            The window indices [N], shuffled.
        """
        return np.random.default_rng(seed).permutation(len(self))

    def epoch(self, batch_size: int, seed: int) -> jax.Array:
        """Window indices of one shuffled epoch (remainder dropped).

        Args:
            batch_size: B, the windows per batch.
            seed: the shuffle's seed (``order``).

        Returns:
            The indices [n_batches, batch_size].

        Raises:
            ValueError: when batch_size exceeds the windows.
        """
        n = len(self) // batch_size
        if n == 0:
            raise ValueError(f"batch size {batch_size} exceeds the {len(self)} windows")
        return jnp.asarray(self.order(seed)[: n * batch_size].reshape(n, batch_size))

    def batch(self, idx):
        """The (past, future) segments of some windows.

        Args:
            idx: the windows' indices [B], in [0, N) (IndexError otherwise, when not traced).

        Returns:
            (past, future), each [B, H, C] (joint: [B, H, A, C]).
        """
        if not isinstance(idx, jax.core.Tracer):
            i = np.asarray(idx)
            if i.size and (i.min() < 0 or i.max() >= len(self)):
                raise IndexError(f"window indices must lie in [0, {len(self)})")
        return gather(self.steps, self.windows[idx], self.horizon, self.offset, self.joint)


@partial(jax.jit, static_argnums=(2, 3, 4))
def gather(steps, windows, horizon: int, offset: tuple[int, ...], joint: bool):
    """The (past, future) segments of windows, positions offset by their value at each window's first step.

    Args:
        steps: the dataset's steps [S, A, C] (``Segments.steps``).
        windows: the windows' rows [B, 3] of ``Segments.windows``: episode, first step's row, agent.
        horizon: H; static.
        offset: the indices of the position features; static.
        joint: every agent's steps side by side (the agent column unused); static.

    Returns:
        (past, future), each [B, H, C] (joint: [B, H, A, C], each agent offset by its own first step).
    """
    t = windows[:, 1, None] + jnp.arange(2 * horizon)
    seg = steps[t] if joint else steps[t, windows[:, 2, None]]
    if offset:
        off = jnp.asarray(offset)
        seg = seg.at[..., off].add(-seg[:, :1, ..., off])
    return seg[:, :horizon], seg[:, horizon:]
