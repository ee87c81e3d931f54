"""The paper's single-step baseline: a 3-layer MLP f(x_t, u_t) -> x_{t+1} - x_t.

It sees what the TSM sees: the model features of x_t with positions offset by
themselves (so zero: only the vector to the wall tells where the agent is) and the
action u_t, and predicts the change of every feature. Trained on the same data as the
TSM, as windows of one step (``Segments(horizon=1)``); rolled out open loop by summing
its predicted changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import flax.linen as nn
import jax
import jax.numpy as jnp


@dataclass(frozen=True)
class SingleStepConfig:
    hidden: tuple[int, ...] = (256, 256)  # two hidden layers and the output: 3 layers

    def __post_init__(self):
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden widths must be positive, got {self.hidden}")


class MLP(nn.Module):
    hidden: tuple[int, ...]
    out: int

    @nn.compact
    def __call__(self, x):
        """The predicted change of every feature, x_{t+1} - x_t.

        Args:
            x: the step inputs [..., F + U] (``step_inputs``).

        Returns:
            The changes [..., out].
        """
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.out)(x)


def step_inputs(x, u, offset: tuple[int, ...]):
    """[x with its positions zeroed, u]: the MLP's input.

    Args:
        x: the state's model features [..., F].
        u: the action [..., U].
        offset: the indices of the position features, zeroed.

    Returns:
        The input [..., F + U].
    """
    if offset:
        x = x.at[..., jnp.asarray(offset)].set(0.0)
    return jnp.concatenate([x, u], -1)


def loss(model: MLP, params, past, future, offset: tuple[int, ...]):
    """0.5 * squared error of the predicted change, on windows of one step (positions already
    offset by x_t's).

    Args:
        model: the MLP (its ``out``: F).
        params: its parameters.
        past: [B, 1, C] = (x_t, u_t).
        future: [B, 1, C] = (x_{t+1}, .).
        offset: the indices of the position features, zeroed in the input.

    Returns:
        (the batch mean; {"mse": the same}).
    """
    features = model.out
    x, u = past[:, 0, :features], past[:, 0, features:]
    change = future[:, 0, :features] - x
    err = model.apply(params, step_inputs(x, u, offset)) - change
    mse = jnp.mean(0.5 * jnp.sum(jnp.square(err), -1))
    return mse, {"mse": mse}


def rollout(model: MLP, params, x0, actions, offset: tuple[int, ...]):
    """Open loop from x0 under the actions, summing the predicted changes.

    Args:
        model: the MLP.
        params: its parameters.
        x0: the first state's model features [F].
        actions: the actions u_0 .. u_{T-1} [T, U].
        offset: the indices of the position features, zeroed in the input.

    Returns:
        The states x_1 .. x_T [T, F].
    """
    def body(x, u):
        x = x + model.apply(params, step_inputs(x, u, offset))
        return x, x
    return jax.lax.scan(body, x0, actions)[1]
