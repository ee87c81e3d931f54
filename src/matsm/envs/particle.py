"""Shared machinery of the particle scenarios: state, arena, stepping, start sampling."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from flax import struct

from matsm.envs import physics
from matsm.envs.base import Box, MultiAgentEnv
from matsm.envs.physics import Circle, Physics, Rect, Scene

START_CANDIDATES = 32  # rejection-sampling draws per reset; all failing is ~impossible


@struct.dataclass
class ParticleState:
    p_pos: jax.Array  # [n, 2]
    p_vel: jax.Array  # [n, 2]
    done: jax.Array
    step: jax.Array


def arena_rects(arena: float, border: float = 0.5) -> tuple[Rect, ...]:
    """Four thick boxes just outside the square [-arena, arena]^2."""
    out, span = arena + border, arena + 2 * border
    return (
        Rect((-out, 0.0), (border, span)),
        Rect((out, 0.0), (border, span)),
        Rect((0.0, -out), (span, border)),
        Rect((0.0, out), (span, border)),
    )


class ParticleEnv(MultiAgentEnv):
    """A scenario on the particle physics: subclasses set the scene and define
    ``initial_positions``, ``get_obs`` and ``rewards``."""

    obs_dim: int
    physics: Physics
    scene: Scene
    max_steps: int
    # Which leading observation features the segment models use, and which of them are
    # positions to offset by the segment's first position (see matsm.data.segments).
    model_features: int
    offset_features: tuple[int, ...]

    def __init__(self, agents: list[str], circles: tuple[Circle, ...], obstacles: tuple[Rect, ...],
                 arena: float, physics_: Physics, max_steps: int):
        self.agents = list(agents)
        self.obstacles = obstacles
        self.arena = arena
        self.physics = physics_
        self.max_steps = max_steps
        self.scene = Scene(circles=circles, rects=obstacles + arena_rects(arena))
        self.observation_spaces = {a: Box(-jnp.inf, jnp.inf, (self.obs_dim,)) for a in self.agents}
        self.action_spaces = {a: Box(-1.0, 1.0, (2,)) for a in self.agents}

    # -- the interface -------------------------------------------------------------
    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key):
        pos = self.initial_positions(key)
        state = ParticleState(p_pos=pos, p_vel=jnp.zeros_like(pos), done=jnp.array(False),
                              step=jnp.array(0, jnp.int32))
        return self.get_obs(state), state

    @partial(jax.jit, static_argnums=(0,))
    def step_env(self, key, state, actions):
        pos, vel = self.step_physics(state.p_pos, state.p_vel, self.stack(actions))
        step = state.step + 1
        done = step >= self.max_steps
        state = ParticleState(p_pos=pos, p_vel=vel, done=done, step=step)
        dones = {a: done for a in self.agents} | {"__all__": done}
        return self.get_obs(state), state, self.rewards(state), dones, self.info(state)

    # -- helpers -------------------------------------------------------------------
    def stack(self, actions: dict) -> jax.Array:
        """{agent: [2]} -> [n_agents, 2], clipped to the action space [-1, 1]."""
        return jnp.clip(jnp.stack([actions[a] for a in self.agents]), -1.0, 1.0)

    def step_physics(self, pos, vel, action):
        return physics.step(self.scene, self.physics, pos, vel, action)

    def clearance(self, pos):
        """How far each circle is from touching an obstacle or another circle: [n]."""
        size = self.scene.column("size", pos.dtype)
        to_rect = jnp.min(physics.rect_distance(self.scene.rects, pos)[0], axis=1) - size
        gap = jnp.linalg.norm(pos[:, None] - pos[None], axis=-1) - size[:, None] - size[None]
        gap = jnp.where(jnp.eye(len(size), dtype=bool), jnp.inf, gap)
        return jnp.minimum(to_rect, jnp.min(gap, axis=1))

    def sample_free(self, key, low, high):
        """Uniform positions in the box [low, high] ([n, 2] each) that touch nothing.

        Draws START_CANDIDATES joint configurations and keeps the first valid one.
        """
        shape = (START_CANDIDATES,) + jnp.shape(low)
        cand = jax.random.uniform(key, shape, minval=low, maxval=high)
        valid = jax.vmap(lambda p: jnp.all(self.clearance(p) > 0))(cand)
        return cand[jnp.argmax(valid)]

    def free_space(self):
        """Bounds of the arena, shrunk by each agent's radius: (low, high), [n, 2] each."""
        size = self.scene.column("size")[:, None]
        return -self.arena + size * jnp.ones((1, 2)), self.arena - size * jnp.ones((1, 2))

    def initial_positions(self, key) -> jax.Array:
        raise NotImplementedError

    def rewards(self, state) -> dict:
        raise NotImplementedError

    def info(self, state) -> dict:
        return {}
