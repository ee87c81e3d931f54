"""An env's own reward as its planners' task cost, learned from a dataset's rewards.

Where a registry entry has no task cost (``matsm.envs.registry.Entry.cost``), the planners
minimise the negation of the first team's reward, predicted as Dreamer's and TD-MPC2's reward
heads do: a small MLP from every agent's model features after a step (in agent order,
concatenated) to the team's mean reward for that step. So it sees what the segment models
predict and nothing else: a reward that reads features outside ``model_features`` (a landmark
the models do not see) is fit only as far as those explain it, which the held-out R^2 says.
``fit`` trains it on a dataset's episodes and scores it on held-out ones; ``RewardCost`` is
the planners' cost, its parameters an argument (a planner's ``cost_params``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from matsm.data.dataset import Dataset


class RewardNet(nn.Module):
    hidden: tuple[int, ...] = (128, 128)

    @nn.compact
    def __call__(self, x):
        """The standardised reward predicted from standardised features.

        Args:
            x: every agent's model features after a step, standardised, [..., A F].

        Returns:
            The predictions [...].
        """
        for h in self.hidden:
            x = nn.relu(nn.Dense(h)(x))
        return nn.Dense(1)(x)[..., 0]


@dataclass(frozen=True)
class RewardCost:
    """The first team's cost per step, minus its predicted reward, from every agent's rows [T, C]
    (their first ``features`` channels), its parameters first. A value: planners take it as a
    static argument, and its parameters as arrays."""

    net: RewardNet
    features: int

    def __call__(self, params, *rows):
        """The cost of each step: minus the team's predicted reward.

        Args:
            params: the learned reward's parameters (``Fit.params``: "net", "x_mean", "x_scale", "r_mean",
                "r_scale").
            *rows: every agent's rows [T, C], in agent order.

        Returns:
            The cost per step [T].
        """
        x = jnp.concatenate([r[..., :self.features] for r in rows], -1)
        return -self.reward(params, x)

    def reward(self, params, x):
        """The team's mean reward per step.

        Args:
            params: the learned reward's parameters, as for ``__call__``.
            x: every agent's model features after the step, concatenated in agent order, [..., A F].

        Returns:
            The predicted rewards [...].
        """
        return self.net.apply(params["net"], (x - params["x_mean"]) / params["x_scale"]) * params["r_scale"] \
            + params["r_mean"]


@dataclass(frozen=True)
class Fit:
    """A learned reward: the cost, its parameters, and its held-out fit (R^2 and RMSE, on the
    ``validation`` episodes)."""

    cost: RewardCost
    params: dict
    r2: float
    rmse: float
    validation: int

    def describe(self) -> str:
        """One line for reports: what the cost is, and its held-out R^2 and RMSE.

        Returns:
            The line.
        """
        return (f"the env's reward, learned from the data (held-out R^2 {self.r2:.2f}, RMSE {self.rmse:.3g} "
                f"on {self.validation} episodes)")


def examples(data: Dataset, team: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reward's training examples, one per step of the dataset.

    Args:
        data: the dataset.
        team: the team's agents' indices.

    Returns:
        (every agent's model features after each step [S, A F], the team's mean reward [S], each
        step's episode [S]).
    """
    f = data.spec.model_features
    episode = np.repeat(np.arange(data.episodes), data.lengths)
    after = data.obs[np.arange(data.actions.shape[0]) + episode + 1, :, :f]
    return after.reshape(len(after), -1), data.rewards[:, list(team)].mean(-1), episode


def fit(data: Dataset, team: tuple[int, ...], steps: int = 3000, batch: int = 512, seed: int = 0,
        validation: float = 0.1, learning_rate: float = 1e-3, weight_decay: float = 1.0) -> Fit:
    """The first team's reward (``team``: its agents' indices) learned from ``data``: ``steps``
    AdamW updates on batches of its training episodes' steps, scored on a ``validation``
    fraction of its episodes (drawn by ``seed``). The weight decay is strong because episodes,
    not steps, are the independent samples: on simple spread's 2,000 exploration episodes it
    lifts the held-out R^2 from 0.55 (none) to 0.73 (1.0; 0.1: 0.60, 3: 0.61, 10: 0.41).

    Args:
        data: the dataset (its rewards and the spec's model features).
        team: the first team's agents' indices.
        steps: the AdamW updates.
        batch: the steps per batch, drawn with replacement.
        seed: draws the held-out episodes, the initialization and the batches.
        validation: the fraction of episodes held out (at least one).
        learning_rate: AdamW's learning rate.
        weight_decay: AdamW's decoupled weight decay.

    Returns:
        The fit: its cost, parameters and held-out R^2 and RMSE.

    Raises:
        ValueError: when the split leaves no training or no held-out episode (fewer than 2 episodes).
    """
    x, y, episode = examples(data, team)
    order = np.random.default_rng(seed).permutation(data.episodes)
    held = np.isin(episode, order[:max(1, int(round(validation * data.episodes)))])
    if held.all() or not held.any():
        raise ValueError(f"learning the reward needs at least 2 episodes of data, got {data.episodes}")
    xt, yt = x[~held], y[~held]
    net = RewardNet()
    params = {"net": net.init(jax.random.PRNGKey(seed), jnp.zeros((1, x.shape[1]))),
              "x_mean": xt.mean(0), "x_scale": xt.std(0) + 1e-6,
              "r_mean": np.float32(yt.mean()), "r_scale": np.float32(yt.std() + 1e-6)}
    cost = RewardCost(net, data.spec.model_features)
    params = train(cost, params, jnp.asarray(xt), jnp.asarray(yt), jax.random.PRNGKey(seed + 1), steps, batch,
                   learning_rate, weight_decay)
    pred = np.asarray(cost.reward(params, jnp.asarray(x[held])))
    err = pred - y[held]
    var = float(np.var(y[held]))
    r2 = 1 - float(np.mean(err ** 2)) / var if var > 0 else float("nan")
    return Fit(cost, params, r2, float(np.sqrt(np.mean(err ** 2))), int(len(np.unique(episode[held]))))


@partial(jax.jit, static_argnames=("cost", "steps", "batch", "learning_rate", "weight_decay"))
def train(cost: RewardCost, params: dict, x, y, key, steps: int, batch: int, learning_rate: float,
          weight_decay: float) -> dict:
    """``steps`` Adam updates of the net's parameters on the mean squared error of the
    standardised reward (the standardisation fixed). Jitted.

    Args:
        cost: the reward cost (its net).
        params: the initial parameters, with the fixed standardisation.
        x: the training features [S, A F].
        y: the team's mean rewards [S].
        key: the PRNG key of the batches.
        steps: the updates.
        batch: the examples per batch, drawn with replacement.
        learning_rate: AdamW's learning rate.
        weight_decay: AdamW's decoupled weight decay.

    Returns:
        ``params`` with the trained "net".
    """
    opt = optax.adamw(learning_rate, weight_decay=weight_decay)

    def loss(net, idx):
        p = {**params, "net": net}
        return jnp.mean(jnp.square((cost.reward(p, x[idx]) - y[idx]) / params["r_scale"]))

    def update(carry, k):
        net, state = carry
        grads = jax.grad(loss)(net, jax.random.randint(k, (batch,), 0, x.shape[0]))
        updates, state = opt.update(grads, state, net)
        return (optax.apply_updates(net, updates), state), None

    (net, _), _ = jax.lax.scan(update, (params["net"], opt.init(params["net"])), jax.random.split(key, steps))
    return {**params, "net": net}
