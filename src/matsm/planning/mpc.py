"""Model-predictive control with the latent planner, in the real predator-prey environment.

Before each segment, the controlled agent plans the next k segments with Algorithm 1
(``matsm.planning.latent``) on its model, executes the first segment's actions for H
steps, and plans again, to the end of the episode. On a TSM with independent dynamics
(``TSMPlanning``) the variables are the segment latents and the actions executed are the
decoder's predicted ones, clipped to the action space; on the single-step baseline
(``SingleStepPlanning``, the paper's comparison) the variables are the k * H actions
themselves (through tanh, so that they stay in [-1, 1]), optimised with the same
optimiser and budget, and the opponent's samples are random action sequences.

The past segment that the model needs is the last H real steps of each agent (features
and actions); at the start, an agent at rest has been at rest, so the first past is its
initial state repeated with zero actions.

The other agent is a named policy: ``planner`` (the same planner with the mirrored
objective, planning at the same moments), ``exploration`` (the data-collection policy)
or ``evader`` (scripted: flee the predator while heading for the safe zone, if any).
One episode is one compiled function: an outer ``lax.scan`` over segments (planning)
around an inner one over steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import jax
import jax.numpy as jnp
from flax import struct

from matsm.baselines import single_step
from matsm.data.exploration import POLICIES
from matsm.envs.predator_prey import PredatorPrey
from matsm.models import tsm
from matsm.models.kinds import SingleStepModel, TSMModel
from matsm.planning.latent import PlannerConfig, plan


@dataclass(frozen=True)
class MPCConfig:
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    controlled: Literal["predator", "prey"] = "predator"
    opponent: Literal["planner", "exploration", "evader"] = "evader"


@dataclass(frozen=True)
class TSMPlanning:
    """Planning on a TSM: z [k, l] -> the decoded trajectory; the first segment's actions."""

    model: TSMModel
    params: dict
    offset: tuple[int, ...]

    @property
    def horizon(self) -> int:
        return self.model.horizon

    def shape(self, segments: int) -> tuple[int, int]:
        return (segments, self.model.cfg.latent)

    def rollout(self, past, z):
        """past [H, C] -> [k * H, C]."""
        return tsm.rollout(self.model.module, self.params, past, z, self.offset)

    def actions(self, z, trajectory):
        return jnp.clip(trajectory[:self.horizon, self.model.channels - 2:], -1.0, 1.0)


@dataclass(frozen=True)
class SingleStepPlanning:
    """Planning on the single-step MLP: z [k * H, 2] -> actions tanh(z) rolled out from the
    last state of the past. ``horizon`` is the MPC's replanning interval."""

    model: SingleStepModel
    params: dict
    horizon: int

    def shape(self, segments: int) -> tuple[int, int]:
        return (segments * self.horizon, 2)

    def rollout(self, past, z):
        f = self.model.channels - 2
        u = jnp.tanh(z)
        x = single_step.rollout(self.model.module, self.params, past[-1, :f], u, self.model.offset)
        return jnp.concatenate([x, u], -1)  # [k * H, C]: the state after each action, and the action

    def actions(self, z, trajectory):
        return jnp.tanh(z[:self.horizon])


@struct.dataclass
class Episode:
    pos: jax.Array  # [T + 1, 2, 2] executed positions, the start included
    actions: jax.Array  # [T, 2, 2] executed actions
    planned: jax.Array  # [segments, H, 2] the controlled agent's planned first-segment actions
    predicted_x: jax.Array  # [segments, k * H, 2] the controlled agent's chosen plan at each decision
    predicted_y: jax.Array  # [segments, k * H, 2] the opponent trajectory it was chosen against


def evader(env: PredatorPrey, pos) -> jax.Array:
    """The prey's scripted action: away from the predator, plus towards the safe zone's centre."""
    def unit(v):
        return v / jnp.maximum(jnp.linalg.norm(v), 1e-6)
    d = unit(pos[1] - pos[0])
    if env.config.safe_zone is not None:
        d = d + unit(jnp.asarray(env.config.safe_zone.center) - pos[1])
    return unit(d)


def agent_cost(env: PredatorPrey, agent: int):
    """cost(own [T, C], other [T, C]): the predator's summed distance cost, or its negation for the prey."""
    def cost(own, other):
        pred, prey = (own, other) if agent == 0 else (other, own)
        c = jnp.sum(env.predator_cost(pred[:, :2], prey[:, :2]))
        return c if agent == 0 else -c
    return cost


def episode(env: PredatorPrey, planning: TSMPlanning | SingleStepPlanning, cfg: MPCConfig, key, state) -> Episode:
    """One MPC episode from ``state`` to the env's ``max_steps``. Pure and jittable."""
    h, f = planning.horizon, env.model_features
    if env.max_steps % h:
        raise ValueError(f"episodes of {env.max_steps} steps are not whole segments of {h}")
    me = env.agents.index(cfg.controlled)
    policy = POLICIES["predator_prey"]

    def features(state):
        obs = env.get_obs(state)
        return jnp.stack([obs[a][:f] for a in env.agents])  # [2, F]

    def planned(agent, past, key):
        def roll(who):
            return lambda z: planning.rollout(past[:, who], z)
        p = plan(cfg.planner, roll(agent), roll(1 - agent), agent_cost(env, agent),
                 planning.shape(cfg.planner.segments), key)
        return planning.actions(p.z_x, p.x), p

    def segment(carry, key):
        state, past, ps = carry
        k_me, k_other, k_steps = jax.random.split(key, 3)
        mine, p = planned(me, past, k_me)
        theirs = planned(1 - me, past, k_other)[0] if cfg.opponent == "planner" else jnp.zeros((h, 2))

        def step(carry, xs):
            state, ps = carry
            t, k = xs
            k_policy, k_env = jax.random.split(k)
            if cfg.opponent == "exploration":
                explore, ps = policy.act(k_policy, ps, state.p_pos)
                other = explore[1 - me]
            elif cfg.opponent == "evader":
                other = evader(env, state.p_pos)
            else:
                other = theirs[t]
            action = jnp.zeros((2, 2)).at[me].set(mine[t]).at[1 - me].set(other)
            before = features(state)
            _, state, _, _, _ = env.step_env(k_env, state, dict(zip(env.agents, action)))
            return (state, ps), (jnp.concatenate([before, action], -1), state.p_pos)

        (state, ps), (steps, pos) = jax.lax.scan(step, (state, ps), (jnp.arange(h), jax.random.split(k_steps, h)))
        return (state, steps, ps), (pos, steps[:, :, f:], mine, p.x[:, :2], p.y[:, :2])

    rest = features(state)
    past = jnp.concatenate([jnp.broadcast_to(rest, (h, 2, f)), jnp.zeros((h, 2, 2))], -1)
    k_policy, k_run = jax.random.split(key)
    carry = (state, past, policy.init(k_policy, 2))
    _, (pos, actions, mine, px, py) = jax.lax.scan(segment, carry, jax.random.split(k_run, env.max_steps // h))
    return Episode(pos=jnp.concatenate([state.p_pos[None], pos.reshape(-1, 2, 2)]),
                   actions=actions.reshape(-1, 2, 2), planned=mine, predicted_x=px, predicted_y=py)


def distance_outside_safe_zone(env: PredatorPrey, pos) -> jax.Array:
    """Table 1's metric: the predator's mean distance to the prey over the steps 1..T at
    which the prey is outside the safe zone (NaN if it never is). pos: [T + 1, 2, 2]."""
    pos = pos[1:]
    outside = ~env.prey_safe(pos[:, 1])
    dist = jnp.linalg.norm(pos[:, 0] - pos[:, 1], axis=-1)
    return jnp.sum(jnp.where(outside, dist, 0.0)) / jnp.where(jnp.any(outside), jnp.sum(outside), jnp.nan)
