"""Predator-prey around a wall (the paper's Section 5.1, Figure 3), and its safe-zone variant.

Agents: "predator" (agent x of the paper) and "prey" (agent y). Each observes
``[own position (2), own velocity (2), vector to the middle of the wall (2),
other agent's position (2)]``; the first six are the paper's model features, the last
two are there because the reward needs them. Rewards: the predator gets minus its
distance to the prey, the prey the negation; in the safe-zone variant both are zero while
the prey is inside the safe zone.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from matsm.envs.base import value_method
from matsm.envs.config import PredatorPreyConfig
from matsm.envs.particle import ParticleEnv
from matsm.envs.physics import Rect


def inside(rect: Rect, pos):
    """Whether points [..., 2] lie in the box.

    Args:
        rect: the box.
        pos: the points [..., 2].

    Returns:
        Booleans [...] (a point on an edge is inside).
    """
    c, h = jnp.asarray(rect.center), jnp.asarray(rect.half)
    return jnp.all(jnp.abs(pos - c) <= h, axis=-1)


class PredatorPrey(ParticleEnv):
    obs_dim = 8
    model_features = 6
    offset_features = (0, 1)
    start_draws = 5  # the agents overlap in ~2% of draws; all 5 fail < 1e-8

    def __init__(self, config: PredatorPreyConfig = PredatorPreyConfig()):
        if config.start not in ("random", "same_side", "different_sides"):
            raise ValueError(f"unknown start {config.start!r}: use random, same_side or different_sides")
        self.config = config
        super().__init__(["predator", "prey"], (config.predator, config.prey), (config.wall,),
                         config.arena, config.physics, config.max_steps)

    def initial_positions(self, key):
        """Start positions: uniform over free space (``random``), or the config's named start plus
        uniform noise of +-``start_jitter`` per coordinate.

        Args:
            key: a JAX PRNG key.

        Returns:
            The agents' positions [2, 2], the predator's then the prey's.
        """
        cfg = self.config
        if cfg.start == "random":
            return self.sample_free(key, *self.free_space())
        nominal = jnp.asarray(getattr(cfg, cfg.start))
        return nominal + jax.random.uniform(key, nominal.shape, minval=-cfg.start_jitter, maxval=cfg.start_jitter)

    def get_obs(self, state):
        """Each agent's observation: own position, own velocity, vector to the middle of the wall,
        the other agent's position.

        Args:
            state: a ``ParticleState``.

        Returns:
            The observations {agent: [8]}.
        """
        pos, vel = state.p_pos, state.p_vel
        to_wall = jnp.asarray(self.config.wall.center) - pos
        own = jnp.concatenate([pos, vel, to_wall, pos[::-1]], axis=-1)  # [2, 8]
        return {a: own[i] for i, a in enumerate(self.agents)}

    def prey_safe(self, prey_pos):
        """Whether the prey is inside the safe zone (never where the config has none).

        Args:
            prey_pos: the prey's positions [..., 2].

        Returns:
            Booleans [...].
        """
        if self.config.safe_zone is None:
            return jnp.zeros(jnp.shape(prey_pos)[:-1], bool)
        return inside(self.config.safe_zone, prey_pos)

    def predator_cost(self, predator_pos, prey_pos):
        """The distance cost of the paper's Table 1: |predator - prey|, zero while the prey is safe.

        Args:
            predator_pos: the predator's positions [..., 2].
            prey_pos: the prey's positions [..., 2].

        Returns:
            The costs [...].
        """
        dist = jnp.linalg.norm(predator_pos - prey_pos, axis=-1)
        return jnp.where(self.prey_safe(prey_pos), 0.0, dist)

    @value_method
    def cost(self, predator, prey):
        """Agent 0's cost per step from both agents' model features [..., F] (the prey's is
        its negation): what planners optimise.

        Args:
            predator: the predator's model features [..., F].
            prey: the prey's model features [..., F].

        Returns:
            The costs [...].
        """
        return self.predator_cost(predator[..., :2], prey[..., :2])

    def rewards(self, state):
        """The rewards at a state: minus the predator's cost for the predator, the cost for the prey.

        Args:
            state: a ``ParticleState``.

        Returns:
            The rewards {agent: scalar}.
        """
        cost = self.predator_cost(state.p_pos[0], state.p_pos[1])
        return {"predator": -cost, "prey": cost}

