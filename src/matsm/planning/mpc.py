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

    def plan_shape(self, segments: int, replan: int) -> tuple[int, int]: ...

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
        c = jnp.sum(self.cost(*others[:self.agent], own, *others[self.agent:]))
        return c if self.agent in self.team or self.shared else -c


def zero_sum(cost: Callable, agent: int, team: tuple[int, ...] = (0,)) -> Objective:
    """The task cost of ``team``'s agents, its negation for the others."""
    return Objective(cost, agent, team=team)


def shared(cost: Callable, agent: int, team: tuple[int, ...] = (0,)) -> Objective:
    """The cooperative objective: the task cost, for every agent."""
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
        """A plan's variables: the model's, then with ``action_residual`` each segment's H U residual values."""
        k, n = self.model.plan_shape(self.cfg.segments, self.steps)
        return (k, n + self.steps * self.model.action_dim) if self.cfg.action_residual else (k, n)

    def split(self, z) -> tuple[Any, Any]:
        """One agent's plan variables -> (the model's, the per-step action residual [k H, U] or None):
        the residual's variables, standard normal a priori as the latents, times ``action_residual``."""
        if not self.cfg.action_residual:
            return z, None
        u, n = self.model.action_dim, self.steps * self.model.action_dim
        return z[:, :-n], self.cfg.action_residual * z[:, -n:].reshape(-1, u)

    def rollout(self, past, *z, state=None, agent: int = 0):
        """The model's rollout of every agent's variables (a model of all agents, from past [H, A,
        C]) or of ``agent``'s (from its past [H, C]). ``state``: the env's, for a model that plans from it."""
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
        models) and the residual."""
        if not self.action_mask:
            return z, residual
        m = jnp.asarray(self.action_mask[agent])
        return (z * m if getattr(self.model, "raw_actions", False) else z), (None if residual is None else residual * m)

    def init(self, key):
        return jax.random.normal(key, self.shape())

    def shifted(self, z, key):
        """The previous solution one segment on: its segments 2..k, then a prior sample."""
        n = z.shape[0] // self.cfg.segments
        return jnp.concatenate([z[n:], jax.random.normal(key, z[:n].shape)])

    def plan(self, key, z_prev, agent: int, past, state=None):
        """The plan of ``agent`` from ``past`` [H, A, C] (``latent.Plan``), against the m joint
        samples of the other A - 1 agents' latents (a tuple: the others' in agent order).
        ``state``: the env's at the decision, for a model that plans from it (``needs_state``)."""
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
        """The first planned segment's actions [H, U] (clipped to the action space), the
        solution, and (the plan, the others' trajectories it was chosen against: a tuple).
        ``now``: the env's state where the planner ``needs_state``, else None."""
        result = self.plan(key, z_prev, agent, past, now)
        u = jnp.clip(result.x[:self.steps, -self.model.action_dim:], -1.0, 1.0)
        return (u * jnp.asarray(self.action_mask[agent]) if self.action_mask else u), result.z_x, (result.x, result.y)
