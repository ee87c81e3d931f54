"""Model-predictive control with the latent planner, in the real particle environments.

Each agent follows a policy. A ``Planner`` plans before each segment: the next k segments
with Algorithm 1 (``matsm.planning.latent``) on its model and its own objective (the
predator's distance cost, or its negation for the prey), executes the first segment's
actions for H steps, and plans again, to the end of the episode. With ``warm_start`` its
first restart starts from the previous solution shifted by one segment (the last segment
drawn from the prior); the other restarts start from the prior as always.

On a TSM (``TSMPlanning``) the variables are the segment latents and the actions executed
are the decoder's predicted ones, clipped to the action space; on the single-step
baseline (``SingleStepPlanning``, the paper's comparison) the variables are the k * H
actions themselves (through tanh, so that they stay in [-1, 1]), optimised with the same
optimiser and budget, and the opponent's samples are random action sequences. On a
model of both agents (``JointPlanning``, ``ConditionalPlanning``) each pair of the
planner's and the opponent's latents is decoded together (``plan_joint``). Either way
the executed actions are the first H action channels of the chosen trajectory.

The past segment that a model needs is the last H real steps of each agent (features and
actions). Before the first decision there are none. With ``warmup`` both agents first
follow the data's exploration policy for H steps from the start, and the episode proper
begins after them, with that real past (the warm-up is the same for every policy given
the same key). Without it, the first past is the initial state repeated with zero
actions: agents at rest that have been at rest, which no exploration window looks like
(a model then tends to decode near-zero actions, and the executed segment becomes the
next past).

The scripted policies: ``"exploration"`` (the data-collection policy) and, in
predator-prey, ``"evader"`` (flee the predator while heading for the safe zone, if any).
Each planner's objective is the env's ``cost`` (agent 0's, zero-sum: agent 1 minimises
its negation). One episode is one compiled
function: an outer ``lax.scan`` over segments (planning) around an inner one over steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Union

import jax
import jax.numpy as jnp
from flax import struct

from matsm.baselines import single_step
from matsm.data.exploration import ExplorationPolicy, policy_for
from matsm.envs.particle import ParticleEnv
from matsm.envs.predator_prey import PredatorPrey
from matsm.models import tsm
from matsm.models.kinds import ConditionalTSM, JointTSM, SingleStepModel, TSMModel
from matsm.planning.latent import PlannerConfig, plan, plan_joint

SCRIPTED = ("exploration", "evader")


@dataclass(frozen=True)
class TSMPlanning:
    """Planning on a TSM: z [k, l] -> the decoded trajectory [k * H, C]."""

    model: TSMModel
    params: dict
    offset: tuple[int, ...]
    joint = False

    @property
    def horizon(self) -> int:
        return self.model.horizon

    def shape(self, segments: int) -> tuple[int, int]:
        return (segments, self.model.cfg.latent)

    def rollout(self, past, z):
        """past [H, C] -> [k * H, C]."""
        return tsm.rollout(self.model.module, self.params, past, z, self.offset)


@dataclass(frozen=True)
class SingleStepPlanning:
    """Planning on the single-step MLP: z [k * H, 2] -> actions tanh(z) rolled out from the
    last state of the past. ``horizon`` is the MPC's replanning interval."""

    model: SingleStepModel
    params: dict
    horizon: int
    joint = False

    def shape(self, segments: int) -> tuple[int, int]:
        return (segments * self.horizon, 2)

    def rollout(self, past, z):
        """past [H, C] -> [k * H, C]: as a TSM's, step h is the state before action h, and
        action h. Like the TSM it sees only the past, so the current state is predicted too:
        the past's last step, then its action, then the planned ones."""
        f = self.model.channels - 2
        u = jnp.tanh(z)
        x = single_step.rollout(self.model.module, self.params, past[-1, :f], jnp.concatenate([past[-1:, f:], u]),
                                self.model.offset)
        return jnp.concatenate([x[:-1], u], -1)


class BothAgents:
    """Planning on a model of both agents: rollout(past [H, 2, C], z_x, z_y [k, l]) -> [k * H, 2, C]."""

    joint = True

    @property
    def horizon(self) -> int:
        return self.model.horizon

    def shape(self, segments: int) -> tuple[int, int]:
        return (segments, self.model.cfg.latent)

    def pair(self, past, agent: int, mine, other):
        """The planner ``agent``'s latents and its opponent's -> (its trajectory, the opponent's), [k * H, C] each."""
        traj = self.rollout(past, *((mine, other) if agent == 0 else (other, mine)))
        return traj[:, agent], traj[:, 1 - agent]


@dataclass(frozen=True)
class JointPlanning(BothAgents):
    """The joint model: segment i decodes [z_x_i, z_y_i, Z_n = 0 (its prior mean)] for both agents at once."""

    model: JointTSM
    params: dict
    offset: tuple[int, ...]

    def rollout(self, past, z_x, z_y):
        z = jnp.concatenate([z_x, z_y, jnp.zeros((z_x.shape[0], self.model.joint.noise))], -1)

        def body(past, z_i):
            frame = tsm.offset_frame(past[0], self.offset)  # each agent's own first position
            pred = self.model.decode(self.params, (past - frame)[None], z_i[None])[0] + frame
            return pred, pred

        _, segments = jax.lax.scan(body, past, z)
        return segments.reshape(-1, *past.shape[1:])


@dataclass(frozen=True)
class ConditionalPlanning(BothAgents):
    """The conditional model: x's segments from z_x alone, then y's from z_y and x's steps."""

    model: ConditionalTSM
    params: dict
    offset: tuple[int, ...]

    def rollout(self, past, z_x, z_y):
        module, h = self.model.module, self.model.horizon
        x = tsm.rollout(module, self.params["x"], past[:, 0], z_x, self.offset)
        seq = jnp.concatenate([past[:, 0], x])
        windows = jnp.stack([seq[i * h:(i + 2) * h] for i in range(z_x.shape[0])])  # [k, 2H, C]
        context = windows - tsm.offset_frame(windows[:, :1], self.offset)  # in x's frame, as in training
        y = tsm.rollout(module, self.params["y"], past[:, 1], z_y, self.offset, context)
        return jnp.stack([x, y], 1)


def planning_for(model, params, offset: tuple[int, ...], horizon: int = 10):
    """The planning view of a trained model (``horizon``: the single-step model's replanning interval)."""
    if isinstance(model, JointTSM):
        return JointPlanning(model, params, offset)
    if isinstance(model, ConditionalTSM):
        return ConditionalPlanning(model, params, offset)
    if isinstance(model, SingleStepModel):
        return SingleStepPlanning(model, params, horizon)
    return TSMPlanning(model, params, offset)


@dataclass(frozen=True)
class Planner:
    """An agent that plans on its model before every segment (MPC)."""

    planning: TSMPlanning | SingleStepPlanning | JointPlanning | ConditionalPlanning
    cfg: PlannerConfig = field(default_factory=PlannerConfig)
    warm_start: bool = False

    def shape(self) -> tuple[int, int]:
        return self.planning.shape(self.cfg.segments)

    def shifted(self, z, key):
        """The previous solution one segment on: its segments 2..k, then a prior sample."""
        n = z.shape[0] // self.cfg.segments
        return jnp.concatenate([z[n:], jax.random.normal(key, z[:n].shape)])


Policy = Union[Planner, Literal["exploration", "evader"]]


@struct.dataclass
class Episode:
    pos: jax.Array  # [T + 1, 2, 2] executed positions, the start included
    vel: jax.Array  # [T + 1, 2, 2] and velocities
    past: jax.Array  # [H, 2, C] the first decision's past (the warm-up, or agents at rest)
    actions: jax.Array  # [T, 2, 2] executed actions
    predicted: tuple  # per agent: [segments, k * H, C] its chosen plan at each decision (None if scripted)
    against: tuple  # per agent: [segments, k * H, C] the opponent trajectory it was chosen against


def evader(env: PredatorPrey, pos) -> jax.Array:
    """The prey's scripted action: away from the predator, plus towards the safe zone's centre."""
    def unit(v):
        return v / jnp.maximum(jnp.linalg.norm(v), 1e-6)
    d = unit(pos[1] - pos[0])
    if env.config.safe_zone is not None:
        d = d + unit(jnp.asarray(env.config.safe_zone.center) - pos[1])
    return unit(d)


def agent_cost(env: ParticleEnv, agent: int):
    """cost(own [T, C], other [T, C]): agent 0's summed cost (``env.cost`` of the positions,
    the first two features), or its negation for agent 1."""
    def cost(own, other):
        first, second = (own, other) if agent == 0 else (other, own)
        c = jnp.sum(env.cost(first[:, :2], second[:, :2]))
        return c if agent == 0 else -c
    return cost


def features(env: ParticleEnv, state) -> jax.Array:
    """Both agents' model features [2, F]."""
    obs = env.get_obs(state)
    return jnp.stack([obs[a][:env.model_features] for a in env.agents])


def initial_past(env: ParticleEnv, state, h: int) -> jax.Array:
    """The past segment [H, 2, C] of agents at rest: their state repeated, zero actions."""
    return jnp.concatenate([jnp.broadcast_to(features(env, state), (h, 2, env.model_features)),
                            jnp.zeros((h, 2, 2))], -1)


def warm_up(env: ParticleEnv, explore: ExplorationPolicy, key, state, ps, h: int):
    """H steps of the exploration policy for both agents: (state, policy state, the past [H, 2, C])."""
    def step(carry, k):
        state, ps = carry
        k_policy, k_env = jax.random.split(k)
        action, ps = explore.act(k_policy, ps, state.p_pos)
        before = features(env, state)
        _, state, _, _, _ = env.step_env(k_env, state, dict(zip(env.agents, action)))
        return (state, ps), jnp.concatenate([before, action], -1)

    (state, ps), past = jax.lax.scan(step, (state, ps), jax.random.split(key, h))
    return state.replace(step=jnp.zeros_like(state.step)), ps, past


def horizon_of(policies, default: int = 10) -> int:
    """The segment length H that every planner replans at (scripted policies have none)."""
    hs = {p.planning.horizon for p in policies if isinstance(p, Planner)}
    if len(hs) > 1:
        raise ValueError(f"the planners' segment lengths differ: {sorted(hs)}")
    return hs.pop() if hs else default


def episode(env: ParticleEnv, first: Policy, second: Policy, key, state, warmup: bool = False,
            explore: ExplorationPolicy | None = None) -> Episode:
    """One episode of the env's ``max_steps`` from ``state`` (after H steps of warm-up with
    ``warmup``), agent 0 (predator, x) following ``first`` and agent 1 (prey, y) ``second``.
    ``explore``: the data's exploration policy (default: the env's). Pure and jittable."""
    policies = (first, second)
    for p in policies:
        if not isinstance(p, Planner) and p not in SCRIPTED:
            raise ValueError(f"unknown policy {p!r}: a Planner or one of {', '.join(SCRIPTED)}")
        if p == "evader" and not isinstance(env, PredatorPrey):
            raise ValueError(f"the evader is a predator-prey policy; {env.name} has none")
    h, f = horizon_of(policies), env.model_features
    if env.max_steps % h:
        raise ValueError(f"episodes of {env.max_steps} steps are not whole segments of {h}")
    explore = explore or policy_for(env)

    def decide(agent, past, z_prev, key):
        """A planner's (actions [H, 2], plan, solution); None for a scripted agent."""
        p = policies[agent]
        if not isinstance(p, Planner):
            return None, None, z_prev

        def roll(who):
            return lambda z: p.planning.rollout(past[:, who], z)
        k_warm, k_plan = jax.random.split(key)
        init = p.shifted(z_prev, k_warm) if p.warm_start else None
        cost = agent_cost(env, agent)
        if p.planning.joint:
            result = plan_joint(p.cfg, lambda a, b: p.planning.pair(past, agent, a, b), cost, p.shape(), k_plan, init)
        else:
            result = plan(p.cfg, roll(agent), roll(1 - agent), cost, p.shape(), k_plan, init)
        return jnp.clip(result.x[:h, -2:], -1.0, 1.0), result, result.z_x

    def segment(carry, key):
        state, past, ps, z_prev = carry
        keys = jax.random.split(key, 3)
        decided = [decide(a, past, z_prev[a], keys[a]) for a in (0, 1)]

        def step(carry, xs):
            state, ps = carry
            t, k = xs
            k_policy, k_env = jax.random.split(k)
            scripted, ps = explore.act(k_policy, ps, state.p_pos)
            acts = []
            for a, (mine, _, _) in enumerate(decided):
                if mine is not None:
                    acts.append(mine[t])
                elif policies[a] == "exploration":
                    acts.append(scripted[a])
                else:
                    acts.append(evader(env, state.p_pos))
            action = jnp.stack(acts)
            before = features(env, state)
            _, state, _, _, _ = env.step_env(k_env, state, dict(zip(env.agents, action)))
            return (state, ps), (jnp.concatenate([before, action], -1), state.p_pos, state.p_vel)

        (state, ps), (steps, pos, vel) = jax.lax.scan(step, (state, ps),
                                                      (jnp.arange(h), jax.random.split(keys[2], h)))
        plans = tuple(None if r is None else (r.x, r.y) for _, r, _ in decided)
        return (state, steps, ps, tuple(z for _, _, z in decided)), (pos, vel, steps[:, :, f:], plans)

    k_policy, k_z, k_run = jax.random.split(key, 3)
    ps = explore.init(k_policy, 2)
    if warmup:
        state, ps, past = warm_up(env, explore, jax.random.fold_in(key, 1), state, ps, h)
    else:
        past = initial_past(env, state, h)
    z0 = tuple(jax.random.normal(k, p.shape()) if isinstance(p, Planner) else None
               for k, p in zip(jax.random.split(k_z), policies))
    carry = (state, past, ps, z0)
    _, (pos, vel, actions, plans) = jax.lax.scan(segment, carry, jax.random.split(k_run, env.max_steps // h))
    return Episode(pos=jnp.concatenate([state.p_pos[None], pos.reshape(-1, 2, 2)]),
                   vel=jnp.concatenate([state.p_vel[None], vel.reshape(-1, 2, 2)]), past=past,
                   actions=actions.reshape(-1, 2, 2),
                   predicted=tuple(None if p is None else p[0] for p in plans),
                   against=tuple(None if p is None else p[1] for p in plans))


def distance_outside_safe_zone(env: PredatorPrey, pos) -> jax.Array:
    """Table 1's metric: the predator's mean distance to the prey over the steps 1..T at
    which the prey is outside the safe zone (NaN if it never is). pos: [T + 1, 2, 2]."""
    pos = pos[1:]
    outside = ~env.prey_safe(pos[:, 1])
    dist = jnp.linalg.norm(pos[:, 0] - pos[:, 1], axis=-1)
    return jnp.sum(jnp.where(outside, dist, 0.0)) / jnp.where(jnp.any(outside), jnp.sum(outside), jnp.nan)
