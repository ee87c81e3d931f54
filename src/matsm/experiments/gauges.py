"""Gauges of physical consistency: do a model's decoded steps obey the physics, and does a
plan achieve what it predicts? The ELBO and reconstruction errors do not tell; control
needs these.

For a decoded stretch of T steps (positions and actions of every agent; an agent that was
not decoded carries its true or otherwise given steps), starting at a state whose true
positions and velocities are known:

* ``consistency``: replay the decoded actions through the true physics from that state,
  and take the mean distance between the replayed and the decoded positions (steps
  1..T-1; step 0 is the start itself);
* ``continuity``: the distance between the first decoded position and the true one (the
  decoded step 0 is the state the past's last action led to);
* ``overspeed``: the share of decoded steps that move further than the agent's top speed
  allows in one step (MPE clips the speed before it moves, so no real step does);
* ``inside``: the share of decoded positions whose centre lies deeper inside a wall than
  the true physics ever takes that agent (``limit``, per agent: the soft contact lets a
  fast agent's centre sink up to about 0.11 into predator-prey's wall, whose half-width
  is 0.2; ``depth_limit`` measures it on true trajectories).

For a plan, also its predicted cost (its own predicted path against the opponent's
predicted path it was chosen against) and the cost its actions achieve (the replayed path
against the same opponent path): the gap is what the planner gained by exploiting the
model. True physics scores 0 on the first four, and achieves what it predicts.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from matsm.envs.particle import ParticleEnv

GAUGES = ("consistency", "continuity", "overspeed", "inside")


def replay(env: ParticleEnv, pos, vel, actions):
    """The true physics from a state under actions (clipped to the action space, as the env does).

    Args:
        env: the particle env (its ``step_physics``).
        pos: the positions at the start [A, 2].
        vel: the velocities at the start [A, 2].
        actions: the actions [T, A, 2].

    Returns:
        The positions after each action [T, A, 2].
    """
    def body(carry, u):
        p, v = env.step_physics(carry[0], carry[1], jnp.clip(u, -1.0, 1.0))
        return (p, v), p

    return jax.lax.scan(body, (pos, vel), actions)[1]


def depth_limit(env: ParticleEnv, positions) -> jax.Array:
    """The deepest that true positions lie in a wall, per agent.

    Args:
        env: the particle env (its ``wall_depth``).
        positions: true positions [..., A, 2].

    Returns:
        The depth per agent [A].
    """
    depth = env.wall_depth(positions)
    return jnp.max(depth.reshape(-1, depth.shape[-1]), 0)


def gauges(env: ParticleEnv, pos, vel, positions, actions, limit) -> dict:
    """The gauges of one decoded stretch, per agent.

    Args:
        env: the particle env.
        pos: the true positions at the stretch's first step [A, 2].
        vel: the true velocities there [A, 2].
        positions: the decoded positions [T, A, 2].
        actions: the decoded actions [T, A, 2].
        limit: per agent, the deepest a true position lies in a wall [A] (``depth_limit``).

    Returns:
        {gauge of GAUGES: its value per agent [A]}.
    """
    replayed = replay(env, pos, vel, actions[:-1])
    top = jnp.asarray(env.scene.column("max_speed")[: pos.shape[0]] * env.physics.dt)
    moved = jnp.linalg.norm(jnp.diff(positions, axis=0), axis=-1)  # [T - 1, A]
    return {"consistency": jnp.mean(jnp.linalg.norm(replayed - positions[1:], axis=-1), 0),
            "continuity": jnp.linalg.norm(positions[0] - pos, axis=-1),
            "overspeed": jnp.mean(moved > top * (1 + 1e-3), 0),
            "inside": jnp.mean(env.wall_depth(positions) > limit, 0)}


def plan_gauges(env: ParticleEnv, cost, agent: int, limit, pos, vel, own, other) -> dict:
    """The gauges of a plan of ``agent`` made at a true state, and its predicted and achieved cost.

    Args:
        env: the particle env (two agents).
        cost: ``cost(own, other)``, the planner's summed cost (``mpc.Objective``).
        agent: the planning agent, 0 or 1.
        limit: per agent, the deepest a true position lies in a wall [2] (``depth_limit``).
        pos: the true positions when the plan was made [2, 2].
        vel: the true velocities then [2, 2].
        own: the plan's predicted trajectory [T, C], positions first, actions last.
        other: a 1-tuple of the opponent's predicted trajectory [T, C] that the plan was chosen against.

    Returns:
        ``agent``'s gauges, "through_wall" (whether any planned position lies deeper in a wall than ``limit``),
        "predicted_cost" and "achieved_cost" (its actions replayed in the true physics, against the same
        opponent path).
    """
    steps = jnp.stack([own, other[0]] if agent == 0 else [other[0], own], 1)  # [T, 2, C]
    g = {k: v[agent] for k, v in gauges(env, pos, vel, steps[..., :2], steps[..., -2:], limit).items()}
    achieved = replay(env, pos, vel, steps[:-1, :, -2:])[:, agent]
    mine = own.at[0, :2].set(pos[agent]).at[1:, :2].set(achieved)
    return g | {"through_wall": g["inside"] > 0, "predicted_cost": cost(own, other),
                "achieved_cost": cost(mine, other)}


@partial(jax.jit, static_argnames=("env", "cost", "agent"))
def episode_plan_gauges(env: ParticleEnv, cost, agent: int, limit, ep) -> dict:
    """Every plan of ``agent`` in a batch of MPC episodes, gauged.

    Args:
        env: the particle env (two agents).
        cost: ``cost(own, other)``, the planner's summed cost.
        agent: the planning agent, 0 or 1.
        limit: per agent, the deepest a true position lies in a wall [2] (``depth_limit``).
        ep: the episodes (``episode.Episode`` with leading axis R), with ``agent``'s predicted plans.

    Returns:
        ``plan_gauges``' entries for each plan, [R, decisions] each.
    """
    decisions = ep.predicted[agent].shape[1]
    h = ep.actions.shape[1] // decisions
    at = jnp.arange(decisions) * h
    one = jax.vmap(lambda p, v, own, other: plan_gauges(env, cost, agent, limit, p, v, own, other))
    return jax.vmap(one)(ep.pos[:, at], ep.vel[:, at], ep.predicted[agent], ep.against[agent])


def summarize(values: dict) -> dict:
    """Means over every entry (booleans as shares), as floats.

    Args:
        values: {name: an array of numbers or booleans}.

    Returns:
        {name: its mean}.
    """
    return {k: float(np.mean(np.asarray(v, float))) for k, v in values.items()}
