"""Box bumper (the paper's appendix, Figure 5): reach the goal past a blocker.

Agents "x" and "y", both large. Each observes ``[own position (2), own velocity (2),
other's position (2), other's velocity (2)]``, positions absolute (they are not offset
in segments: nothing else in the observation says where the wall is). Agent x's reward
is minus its distance to the goal; y's is the negation. ``info["reached"]`` says whether
x is within ``goal_radius`` of the goal.
"""

from __future__ import annotations

import jax.numpy as jnp

from matsm.envs.base import value_method
from matsm.envs.config import BoxBumperConfig
from matsm.envs.particle import ParticleEnv


class BoxBumper(ParticleEnv):
    obs_dim = 8
    model_features = 8
    offset_features = ()
    start_draws = 16  # large agents: they overlap in up to 25% of draws (above_wall); all 16 fail < 1e-9

    def __init__(self, config: BoxBumperConfig = BoxBumperConfig()):
        if config.start not in ("random", "above_wall"):
            raise ValueError(f"unknown start {config.start!r}: use random or above_wall")
        self.config = config
        super().__init__(["x", "y"], (config.agent, config.agent), (config.wall,),
                         config.arena, config.physics, config.max_steps)

    def initial_positions(self, key):
        """Start positions: uniform over free space, or with ``start = "above_wall"`` above the wall.

        Args:
            key: a JAX PRNG key.

        Returns:
            The agents' positions [2, 2], x's then y's.
        """
        low, high = self.free_space()
        if self.config.start == "above_wall":
            wall_top = self.config.wall.center[1] + self.config.wall.half[1]
            low[:, 1] = wall_top + self.config.agent.size
        return self.sample_free(key, low, high)

    def get_obs(self, state):
        """Each agent's observation: its own position and velocity, then the other's.

        Args:
            state: a ``ParticleState``.

        Returns:
            The observations {agent: [8]}.
        """
        pos, vel = state.p_pos, state.p_vel
        own = jnp.concatenate([pos, vel, pos[::-1], vel[::-1]], axis=-1)
        return {a: own[i] for i, a in enumerate(self.agents)}

    def goal_distance(self, x_pos):
        """Distance from positions to the goal.

        Args:
            x_pos: agent x's positions [..., 2].

        Returns:
            The distances [...].
        """
        return jnp.linalg.norm(x_pos - jnp.asarray(self.config.goal), axis=-1)

    @value_method
    def cost(self, x, y):
        """Agent x's cost per step from both agents' model features [..., F], its distance to
        the goal (y's is the negation): what planners optimise.

        Args:
            x: agent x's model features [..., F].
            y: agent y's model features [..., F] (unused: the cost reads x's position alone).

        Returns:
            The costs [...].
        """
        return self.goal_distance(x[..., :2])

    def reached(self, x_pos):
        """Whether agent x is within ``goal_radius`` of the goal.

        Args:
            x_pos: agent x's positions [..., 2].

        Returns:
            Booleans [...].
        """
        return self.goal_distance(x_pos) < self.config.goal_radius

    def rewards(self, state):
        """The rewards at a state: minus x's distance to the goal for x, the distance for y.

        Args:
            state: a ``ParticleState``.

        Returns:
            The rewards {agent: scalar}.
        """
        dist = self.goal_distance(state.p_pos[0])
        return {"x": -dist, "y": dist}

    def info(self, state):
        """The step's infos: ``"reached"``, whether x is within ``goal_radius`` of the goal.

        Args:
            state: a ``ParticleState``.

        Returns:
            {"reached": a boolean scalar}.
        """
        return {"reached": self.reached(state.p_pos[0])}
