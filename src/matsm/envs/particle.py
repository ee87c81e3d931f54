"""Shared machinery of the particle scenarios: state, arena, stepping, start sampling."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from matsm.envs import physics
from matsm.envs.base import Box, MultiAgentEnv
from matsm.envs.physics import Circle, Physics, Rect, Scene
from matsm.envs.spec import EnvSpec


@struct.dataclass
class ParticleState:
    p_pos: jax.Array  # [n, 2]
    p_vel: jax.Array  # [n, 2]
    done: jax.Array
    step: jax.Array


def free_rects(obstacles: tuple[Rect, ...], size: np.ndarray, low: np.ndarray, high: np.ndarray):
    """The box [low, high] minus an obstacle grown by each radius, as four rectangles
    (left, right, below, above; some may be empty): (lo, hi), [n, 4, 2] each.

    Args:
        obstacles: the obstacles; only the first is cut out (none: the whole box is one rectangle).
        size: each circle's radius [n].
        low: each circle's box's lower corner [n, 2].
        high: each circle's box's upper corner [n, 2].

    Returns:
        The rectangles' lower and upper corners, numpy [n, 4, 2] each ([n, 1, 2] without
        obstacles); an empty one has hi = lo along an axis.
    """
    if not obstacles:
        return low[:, None], high[:, None]
    r = obstacles[0]
    o_lo = np.clip(np.asarray(r.center) - r.half - size[:, None], low, high)
    o_hi = np.clip(np.asarray(r.center) + r.half + size[:, None], low, high)
    xy = lambda x, y: np.c_[x[:, 0], y[:, 1]]  # noqa: E731  (x from one corner, y from another)
    lo = np.stack([low, xy(o_hi, low), xy(o_lo, low), xy(o_lo, o_hi)], 1)
    hi = np.stack([xy(o_lo, high), high, xy(o_hi, o_lo), xy(o_hi, high)], 1)
    return lo, np.maximum(hi, lo)


class ParticleEnv(MultiAgentEnv):
    """A scenario on the particle physics: subclasses set the scene and ``config`` (a frozen
    dataclass: all the env is) and define ``initial_positions``, ``get_obs`` and ``rewards``."""

    obs_dim: int
    physics: Physics
    scene: Scene
    max_steps: int
    # Which leading observation features the segment models use, and which of them are
    # positions to offset by the segment's first position (see matsm.data.segments).
    model_features: int
    offset_features: tuple[int, ...]
    # Draws per random reset so that agents do not start overlapping (see sample_free):
    # random numbers are most of a reset's cost, and the auto-reset of `step` pays it every step.
    start_draws: int = 8

    def __init__(self, agents: list[str], circles: tuple[Circle, ...], obstacles: tuple[Rect, ...],
                 arena: float, physics_: Physics, max_steps: int):
        self.agents = list(agents)
        self.obstacles = obstacles
        self.arena = arena
        self.physics = physics_
        self.max_steps = max_steps
        self.scene = Scene(circles=circles, rects=obstacles, arena=arena)
        self.observation_spaces = {a: Box(-jnp.inf, jnp.inf, (self.obs_dim,)) for a in self.agents}
        self.action_spaces = {a: Box(-1.0, 1.0, (2,)) for a in self.agents}

    @property
    def spec(self) -> EnvSpec:
        dt = self.physics.dt
        return EnvSpec(agents=tuple(self.agents), obs_dim=self.obs_dim, action_dim=2,
                       model_features=self.model_features, offset_features=tuple(self.offset_features),
                       position=(0, 1), max_step=tuple(float(c.max_speed * dt) for c in self.scene.circles))

    # A scenario is its config: equal configs give equal envs, which share compiled programs
    # (an env is a static argument of every jitted function that steps it).
    def __eq__(self, other):
        return type(other) is type(self) and other.config == self.config

    def __hash__(self):
        return hash((type(self), self.config))

    # -- the interface -------------------------------------------------------------
    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key):
        """A new episode: the agents at ``initial_positions``, at rest, at step 0.

        Args:
            key: a JAX PRNG key.

        Returns:
            The observations {agent: [obs_dim]} and the ``ParticleState``.
        """
        pos = self.initial_positions(key)
        state = ParticleState(p_pos=pos, p_vel=jnp.zeros_like(pos), done=jnp.array(False),
                              step=jnp.array(0, jnp.int32))
        return self.get_obs(state), state

    @partial(jax.jit, static_argnums=(0,))
    def step_env(self, key, state, actions):
        """One physics step of the actions (clipped to [-1, 1]); done once ``max_steps`` steps are taken.

        Args:
            key: unused (the physics is deterministic).
            state: a ``ParticleState``.
            actions: {agent: [2]}.

        Returns:
            The observations {agent: [obs_dim]}, next state, rewards {agent: scalar}, dones (per
            agent and ``"__all__"``) and ``info``'s infos.
        """
        pos, vel = self.step_physics(state.p_pos, state.p_vel, self.stack(actions))
        step = state.step + 1
        done = step >= self.max_steps
        state = ParticleState(p_pos=pos, p_vel=vel, done=done, step=step)
        dones = {a: done for a in self.agents} | {"__all__": done}
        return self.get_obs(state), state, self.rewards(state), dones, self.info(state)

    # -- helpers -------------------------------------------------------------------
    def stack(self, actions: dict) -> jax.Array:
        """The actions as one array, clipped to the action space [-1, 1].

        Args:
            actions: {agent: [2]}.

        Returns:
            The actions [n_agents, 2], in agent order.
        """
        return jnp.clip(jnp.stack([actions[a] for a in self.agents]), -1.0, 1.0)

    def step_physics(self, pos, vel, action):
        """One world step of the scene (``matsm.envs.physics.step``).

        Args:
            pos: every circle's position [n, 2].
            vel: every circle's velocity [n, 2].
            action: the agents' actions [n_agents, 2].

        Returns:
            The new positions and velocities, [n, 2] each.
        """
        return physics.step(self.scene, self.physics, pos, vel, action)

    def wall_depth(self, xy):
        """How deep points [..., 2] lie inside the walls (<= 0 outside them).

        Args:
            xy: the points [..., 2].

        Returns:
            The depth in the deepest wall [...].
        """
        d, _ = physics.rect_distance(self.scene.rects, xy.reshape(-1, 2))
        return -jnp.min(d, axis=1).reshape(xy.shape[:-1])

    def clearance(self, pos):
        """How far each circle is from touching a wall, a side or another circle: [n].

        Args:
            pos: the circles' positions [n, 2].

        Returns:
            The clearances [n] (<= 0 where touching).
        """
        size = self.scene.column("size")
        walls = physics.arena_distance(self.scene, pos)
        if self.scene.rects:
            walls = jnp.minimum(walls, jnp.min(physics.rect_distance(self.scene.rects, pos)[0], axis=1))
        gap = jnp.linalg.norm(pos[:, None] - pos[None], axis=-1) - size[:, None] - size[None]
        gap = jnp.where(jnp.eye(len(size), dtype=bool), jnp.inf, gap)
        return jnp.minimum(walls - size, jnp.min(gap, axis=1))

    def sample_free(self, key, low, high):
        """Positions [n, 2], jointly uniform over the configurations where each circle lies
        in its box [low, high] (numpy rows of [n, 2]) and outside the first obstacle grown
        by its radius along both axes (a box: the rounded-off corner slivers, 0.21 r^2
        each, are not used), and no two circles, nor another obstacle, touch.

        Each draw is exact with respect to the first obstacle: the free part of the box is
        cut into four rectangles, one is picked in proportion to its area by a uniform u,
        and the rest of u (uniform again) places the point along x. Of ``start_draws``
        draws the first that touches nothing else (the other agent, other obstacles) is
        kept, or the last if none does (chance below 1e-8 in our domains). The rectangles
        are numpy constants: only the draws and the checks run per reset.

        Args:
            key: a JAX PRNG key.
            low: each circle's box's lower corner, numpy [n, 2].
            high: each circle's box's upper corner, numpy [n, 2].

        Returns:
            The positions [n, 2].
        """
        r_lo, r_hi = free_rects(self.obstacles[:1], self.scene.column("size"),
                                np.asarray(low, float), np.asarray(high, float))  # [n, R, 2]
        area = np.prod(r_hi - r_lo, -1)  # [n, R]
        cum = np.cumsum(area, -1)
        u = jax.random.uniform(key, (self.start_draws, len(self.scene.circles), 2))
        mass = u[..., 0] * cum[:, -1]  # [K, n]: a point of the total free area
        pick = jax.nn.one_hot(jnp.sum(mass[..., None] > cum[:, :-1], -1), cum.shape[-1])  # [K, n, R]
        lo, hi = (jnp.sum(pick[..., None] * r[None], -2) for r in (r_lo, r_hi))  # [K, n, 2]
        along = (mass - jnp.sum(pick * (cum - area), -1)) / jnp.sum(pick * np.maximum(area, 1e-12), -1)
        cand = lo + jnp.stack([jnp.clip(along, 0.0, 1.0), u[..., 1]], -1) * (hi - lo)
        touching = self.overlaps if len(self.obstacles) <= 1 else lambda p: ~jnp.all(self.clearance(p) > 0)
        valid = ~jax.vmap(touching)(cand)
        return cand[jnp.where(jnp.any(valid), jnp.argmax(valid), self.start_draws - 1)]

    def overlaps(self, pos):
        """Whether any two circles touch.

        Args:
            pos: the circles' positions [n, 2].

        Returns:
            A boolean scalar (of the pairs that collide: ``Scene.pairs``).
        """
        i, j, _ = self.scene.pairs
        size = self.scene.column("size")
        return jnp.any(jnp.sum(jnp.square(pos[i] - pos[j]), -1) <= (size[i] + size[j]) ** 2)

    def free_space(self):
        """Bounds of the arena, shrunk by each agent's radius: (low, high), [n, 2] each.

        Returns:
            The lower and upper bounds, numpy [n, 2] each.
        """
        size = self.scene.column("size")[:, None]
        return -self.arena + size * np.ones((1, 2)), self.arena - size * np.ones((1, 2))

    def initial_positions(self, key) -> jax.Array:
        """The agents' start positions, drawn; each scenario defines it.

        Args:
            key: a JAX PRNG key.

        Returns:
            The positions [n_agents, 2].
        """
        raise NotImplementedError

    def rewards(self, state) -> dict:
        """Each agent's reward at a state; each scenario defines it.

        Args:
            state: a ``ParticleState``.

        Returns:
            The rewards {agent: scalar}.
        """
        raise NotImplementedError

    def info(self, state) -> dict:
        """The step's infos: none here; a scenario may add some.

        Args:
            state: a ``ParticleState``.

        Returns:
            The infos, a dict (empty here).
        """
        return {}
