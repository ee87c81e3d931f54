"""Model-predictive control with the latent planner.

Every policy follows ``matsm.planning.policies.Policy``: planners, MADDPG's actor and the
scripted policies. The compiled functions here take the policies as arguments (pytrees:
their arrays leaves, their settings static fields), so there is one program per structure
(the env, the policies' kinds and settings, the shapes), shared by every model of one
architecture, every cell and every prey; no parameter is ever a constant of a program.

A ``Planner`` plans before each segment: the next k segments with Algorithm 1
(``matsm.planning.latent``) on its model (``matsm.models.kinds``) and its objective (the
task's cost of agent 0, ``cost(features_0 [T, F], features_1 [T, F]) -> [T]``: zero-sum,
agent 1 minimising its negation, or shared, both minimising it), executes the first
segment's actions for H steps, and plans again. With ``warm_start`` its first restart starts from the previous solution
shifted by one segment (the last drawn from the prior). On a TSM the variables are the
segment latents and the actions executed are the decoder's, clipped to the action space;
on the single-step baseline (the paper's comparison) they are the k H actions themselves
(through tanh), optimised with the same optimiser and budget; on a model of both agents
each pair of the planner's and the opponent's latents is decoded together (``plan_joint``).
The episodes that policies play are ``matsm.planning.episode``'s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, Protocol

import jax
import jax.numpy as jnp
from flax import struct

from matsm.envs.exploration import static
from matsm.planning.latent import PlannerConfig, plan, plan_joint
from matsm.planning.policies import needs_state


class Model(Protocol):
    """What a ``Planner`` plans on: a model kind (``matsm.models.kinds``) or a ceiling
    (``matsm.planning.oracle``). ``rollout(params, past, *z, ...)`` -> the predicted steps;
    optional: ``needs_state`` (plans from the env's state), ``takes_residual`` (an action
    residual moves its states)."""

    @property
    def horizon(self) -> int: ...

    @property
    def action_dim(self) -> int: ...

    @property
    def both_agents(self) -> bool: ...

    def plan_shape(self, segments: int, replan: int) -> tuple[int, int]:
        """The shape of one agent's plan variables.

        Args:
            segments: the k segments planned.
            replan: the steps H of a segment.

        Returns:
            (rows, columns): a latent per segment [k, l], or raw actions [k H, U].
        """
        ...

    @property
    def rollout(self) -> Callable[..., Any]: ...  # each kind's own signature


@dataclass(frozen=True)
class Objective:
    """A planner's objective ``(own [T, C], others: the other agents' [T, C], a tuple) -> its summed cost``, from
    the task cost per step of ``team`` (``cost`` takes every agent's features, in agent
    order: predator-prey's cost(predator, prey)): that cost for the team's agents, and for
    the others its negation (zero-sum) or the same cost (``shared``). A value, so that
    compiled functions take it as a static argument."""

    cost: Callable
    agent: int
    shared: bool = False
    team: tuple[int, ...] = (0,)  # the agents whose cost it is

    def __call__(self, own, others: tuple):
        """The agent's summed cost of a predicted future.

        Args:
            own: the planning agent's trajectory [T, C].
            others: the other agents' trajectories [T, C] each, in agent order.

        Returns:
            The task cost summed over the steps, negated for an opponent under the zero-sum objective.
        """
        c = jnp.sum(self.cost(*others[:self.agent], own, *others[self.agent:]))
        return c if self.agent in self.team or self.shared else -c


def zero_sum(cost: Callable, agent: int, team: tuple[int, ...] = (0,)) -> Objective:
    """The task cost of ``team``'s agents, its negation for the others.

    Args:
        cost: the task's cost per step of ``team``, from every agent's trajectory in agent order.
        agent: the planning agent's index.
        team: the agents whose cost it is.

    Returns:
        The objective of ``agent``.
    """
    return Objective(cost, agent, team=team)


def shared(cost: Callable, agent: int, team: tuple[int, ...] = (0,)) -> Objective:
    """The cooperative objective: the task cost, for every agent.

    Args:
        cost: the task's cost per step, from every agent's trajectory in agent order.
        agent: the planning agent's index.
        team: the agents whose cost it is.

    Returns:
        The objective of ``agent``.
    """
    return Objective(cost, agent, shared=True, team=team)



OBJECTIVES = {"zero_sum": zero_sum, "shared": shared}


@struct.dataclass
class Planner:
    """MPC on a trained model: before every segment of ``horizon`` steps (default: the
    model's; the single-step model needs one), k segments planned with Algorithm 1. A pytree:
    ``params`` its leaves, the rest static."""

    model: Model = struct.field(pytree_node=False)  # a kind of matsm.models.kinds, or a ceiling
    params: dict = struct.field()
    cost: Callable = static()  # the task's cost of ``team`` per step, from every agent's features
    cfg: PlannerConfig = static(default_factory=PlannerConfig)
    horizon: int | None = static(default=None)
    warm_start: bool = static(default=False)
    objective: str = static(default="zero_sum")  # of OBJECTIVES: "shared" where every agent minimises the cost
    team: tuple[int, ...] = static(default=(0,))  # the agents whose cost it is (the registry entry's first team)
    cost_params: Any = struct.field(default=None)  # a learned cost's (``cost(cost_params, *features)``), or None
    action_mask: tuple = static(default=())  # per agent, 0 on its action padding (EnvSpec.action_mask); () none

    def __post_init__(self):
        if self.objective not in OBJECTIVES:
            raise ValueError(f"unknown objective {self.objective!r}; choose one of {', '.join(OBJECTIVES)}")
        if self.cfg.action_residual and not getattr(self.model, "takes_residual", False):
            raise ValueError(f"action_residual needs a model whose states follow its decoded actions (a TSM with "
                             f"tsm.dynamics 'segment' or 'steps', or oracle_prior); {type(self.model).__name__}'s "
                             "do not")

    @property
    def steps(self) -> int:
        return self.horizon or self.model.horizon

    @property
    def needs_state(self) -> bool:
        """Whether it plans from the env's true state (``matsm.planning.oracle.EnvPhysics``)."""
        return needs_state(self.model)

    def shape(self) -> tuple[int, int]:
        """A plan's variables: the model's, then with ``action_residual`` each segment's H U residual values.

        Returns:
            One agent's variables' shape: the model's ``plan_shape`` (rows, n), with the residual (rows, n + H U).
        """
        k, n = self.model.plan_shape(self.cfg.segments, self.steps)
        return (k, n + self.steps * self.model.action_dim) if self.cfg.action_residual else (k, n)

    def split(self, z) -> tuple[Any, Any]:
        """One agent's plan variables -> the model's and the per-step action residual.

        The residual's variables are standard normal a priori, as the latents, times ``action_residual``.

        Args:
            z: one agent's plan variables, of ``shape()``.

        Returns:
            (the model's variables, the residual [k H, U] or None without ``action_residual``).
        """
        if not self.cfg.action_residual:
            return z, None
        u, n = self.model.action_dim, self.steps * self.model.action_dim
        return z[:, :-n], self.cfg.action_residual * z[:, -n:].reshape(-1, u)

    def rollout(self, past, *z, state=None, agent: int = 0):
        """The model's rollout of every agent's variables, or of ``agent``'s.

        Args:
            past: every agent's past [H, A, C] for a model of all agents; else ``agent``'s [H, C].
            *z: the plan variables, of ``shape()``: every agent's in agent order (a model of all
                agents), or ``agent``'s alone.
            state: the env's, for a model that plans from it (``needs_state``).
            agent: the agent rolled out by a model of independent agents.

        Returns:
            The predicted steps: [k H, A, C] for a model of all agents, else [k H, C].
        """
        agents = range(len(z)) if self.model.both_agents else (agent,)
        parts = [self.masked(*self.split(z_a), b) for z_a, b in zip(z, agents)]
        kw = {"state": state} if self.needs_state else {}
        if self.cfg.action_residual:
            kw["residual"] = jnp.stack([du for _, du in parts], 1) if self.model.both_agents else parts[0][1]
        if not self.model.both_agents:
            return self.model.rollout(self.params, past, parts[0][0], agent, **kw)
        return self.model.rollout(self.params, past, *(lat for lat, _ in parts), **kw)

    def masked(self, z, residual, agent: int):
        """An agent's plan variables with its action padding zero: raw actions (``raw_actions``
        models) and the residual.

        Args:
            z: the model's variables of the agent.
            residual: its action residual [k H, U], or None.
            agent: the agent's index (its row of ``action_mask``).

        Returns:
            (z, residual), masked where the model's variables are actions.
        """
        if not self.action_mask:
            return z, residual
        m = jnp.asarray(self.action_mask[agent])
        return (z * m if getattr(self.model, "raw_actions", False) else z), (None if residual is None else residual * m)

    def init(self, key):
        """The first solution that a warm start shifts: a prior sample.

        Args:
            key: the draw.

        Returns:
            Plan variables of ``shape()``.
        """
        return jax.random.normal(key, self.shape())

    def shifted(self, z, key):
        """The previous solution one segment on: its segments 2..k, then a prior sample.

        Args:
            z: the previous solution, of ``shape()``.
            key: the draw of the new last segment.

        Returns:
            The shifted solution, of ``shape()``.
        """
        n = z.shape[0] // self.cfg.segments
        return jnp.concatenate([z[n:], jax.random.normal(key, z[:n].shape)])

    def plan(self, key, z_prev, agent: int, past, state=None):
        """The plan of ``agent`` from ``past``, against the m joint samples of the other A - 1 agents' latents.

        Args:
            key: the plan's randomness (the warm start's new segment, then Algorithm 1's draws).
            z_prev: the previous solution, of ``shape()``; shifted into the first restart with ``warm_start``.
            agent: the planning agent's index.
            past: every agent's last H real steps [H, A, C].
            state: the env's at the decision, for a model that plans from it (``needs_state``).

        Returns:
            The ``latent.Plan``, its ``y`` a tuple: the others' trajectories in agent order.
        """
        k_warm, k_plan = jax.random.split(key)
        init = self.shifted(z_prev, k_warm) if self.warm_start else None
        cost = self.cost if self.cost_params is None else partial(self.cost, self.cost_params)
        objective = OBJECTIVES[self.objective](cost, agent, self.team)
        n = past.shape[1]
        rest = [b for b in range(n) if b != agent]
        if self.model.both_agents:
            def pair(mine, zs):  # decoded together: (mine [T, C], the others' ([T, C] each))
                traj = self.rollout(past, *zs[:agent], mine, *zs[agent:], state=state)
                return traj[:, agent], tuple(traj[:, b] for b in rest)
            return plan_joint(self.cfg, pair, objective, self.shape(), k_plan, init, n - 1)

        def alone(a, z):  # agent a's rollout from its own past
            return self.rollout(past[:, a], z, agent=a)
        return plan(self.cfg, partial(alone, agent), lambda zs: tuple(alone(b, z) for b, z in zip(rest, zs)),
                    objective, self.shape(), k_plan, init, n - 1)

    def act(self, key, z_prev, agent: int, past, now):
        """The first planned segment's actions, and what the episode keeps of the decision.

        Args:
            key: the decision's randomness.
            z_prev: the previous solution, of ``shape()`` (the policy's state).
            agent: the acting agent's index.
            past: every agent's last H real steps [H, A, C].
            now: the env's state where the planner ``needs_state``, else None.

        Returns:
            (actions [H, U], clipped to the action space; the solution, the next decision's ``z_prev``;
            (the plan's trajectory [k H, C], the others' trajectories it was chosen against: a tuple)).
        """
        result = self.plan(key, z_prev, agent, past, now)
        u = jnp.clip(result.x[:self.steps, -self.model.action_dim:], -1.0, 1.0)
        return (u * jnp.asarray(self.action_mask[agent]) if self.action_mask else u), result.z_x, (result.x, result.y)
