"""Any JaxMARL environment by name (``jaxmarl:MPE_simple_spread_v3``), with a spec.

``JaxMARL(config)`` wraps ``jaxmarl.make(config.name, max_steps=...)`` (MPE: with its action type): the same
``reset``, ``step_env`` and ``get_obs``, equal for equal configs (so compiled functions
share it), and an ``EnvSpec`` read from its spaces. Its actions lie in [-1, 1]^U, as every
env's here (the planners clip to it, the single-step model squashes into it), mapped into
the env's own box (MPE's continuous [0, 1]^5) as it steps. Agents that observe fewer values
than others (simple tag's prey: 14 against its predators' 16) have their observations
padded with zeros at the end to the largest, so that every agent's row has one size. Of an MPE env (JaxMARL's particle
envs, whose observations start with the agent's velocity and position) the model
features are those four (or the config's ``model_features`` leading ones: simple spread's
10 add the landmarks' relative positions, which its task cost reads), positions 2 and 3,
and each agent's furthest step its terminal speed (accel dt / damping / mass, capped by its
max speed) times dt; of any other, every observation feature (or the config's), with no
positions. JaxMARL is imported when one is made (it takes
seconds, and prints).

An MPE env's step is made differentiable everywhere (``differentiable``), with the same
values: JaxMARL's takes the norm of every velocity and of every pair's offset, an entity
with itself and a landmark at rest included, and its gradient is NaN for every input (the
true-physics planners, ``matsm.planning.oracle.EnvPhysics``, differentiate through it).
"""

from __future__ import annotations

import importlib
import math
import os
import sys
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from matsm.envs.base import Box, MultiAgentEnv
from matsm.envs.spec import EnvSpec

PREFIX = "jaxmarl:"


@dataclass(frozen=True)
class JaxMARLConfig:
    name: str  # JaxMARL's, e.g. MPE_simple_spread_v3
    max_steps: int = 25  # JaxMARL's MPE default
    action_type: str = "Continuous"  # MPE's; other envs ignore it
    model_features: int = 0  # the leading observation features the models see (0: MPE's 4, any other env's all)


def quiet_import(name: str):
    """Import a module with its prints at import silenced (JaxMARL's go to file descriptor 1,
    past ``contextlib.redirect_stdout``, on every command that names a JaxMARL env)."""
    if name in sys.modules:
        return sys.modules[name]
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            return importlib.import_module(name)
    finally:
        os.dup2(saved, 1)
        os.close(saved)


class JaxMARL(MultiAgentEnv):
    def __init__(self, config: JaxMARLConfig):
        try:
            jaxmarl = quiet_import("jaxmarl")
        except ImportError:
            raise ImportError(f"{PREFIX}{config.name} needs jaxmarl: pip install jaxmarl") from None
        self.config = config
        kwargs = {"max_steps": config.max_steps}
        if config.name.startswith("MPE_"):
            kwargs["action_type"] = config.action_type
        try:
            self.env = jaxmarl.make(config.name, **kwargs)
        except TypeError:  # an env without an episode length of its own to set (Hanabi, ...)
            self.env = jaxmarl.make(config.name)
        except (ValueError, KeyError) as err:
            raise ValueError(f"jaxmarl cannot make {config.name!r} ({err})") from None
        self.agents = list(self.env.agents)
        for a in self.agents:
            space = self.env.action_space(a)
            if not hasattr(space, "low") or len(getattr(space, "shape", ())) != 1:
                raise ValueError(f"{PREFIX}{config.name}: agent {a}'s actions are {type(space).__name__}, not a "
                                 "vector in a box; matsm plans continuous actions")
        sizes = {a: self.env.observation_space(a).shape[0] for a in self.agents}
        self.obs_dim = max(sizes.values())
        self.pad = {a: self.obs_dim - d for a, d in sizes.items()}
        self.observation_spaces = {a: Box(-jnp.inf, jnp.inf, (self.obs_dim,)) for a in self.agents}
        if config.name.startswith("MPE_"):
            differentiable(self.env)
        self.boxes = {a: self.env.action_space(a) for a in self.agents}  # the env's own
        self.action_spaces = {a: Box(-1.0, 1.0, b.shape) for a, b in self.boxes.items()}
        self.max_steps = config.max_steps
        self.spec = self.read_spec()  # now, outside any trace: it reads the env's arrays

    def __eq__(self, other):
        return type(other) is type(self) and other.config == self.config

    def __hash__(self):
        return hash((type(self), self.config))

    def reset(self, key):
        obs, state = self.env.reset(key)
        return self.padded(obs), state

    def step_env(self, key, state, actions):
        obs, state, rewards, dones, infos = self.env.step_env(
            key, state, {a: to_box(u, self.boxes[a].low, self.boxes[a].high) for a, u in actions.items()})
        return self.padded(obs), state, rewards, dones, infos

    def get_obs(self, state):
        return self.padded(self.env.get_obs(state))

    def padded(self, obs: dict) -> dict:
        return {a: o if not self.pad[a] else jnp.pad(o, (0, self.pad[a])) for a, o in obs.items()}

    @property
    def name(self) -> str:
        return f"{PREFIX}{self.config.name}"

    def read_spec(self) -> EnvSpec:
        act = {self.action_spaces[a].shape for a in self.agents}
        if len(act) > 1:
            raise ValueError(f"{self.name}: agents with different action sizes are not supported yet ({sorted(act)})")
        d, (u,), f = self.obs_dim, act.pop(), self.config.model_features
        n = len(self.agents)
        if hasattr(self.env, "damping"):  # an MPE env: [velocity, position, ...]
            e = self.env
            accel, mass, cap = (np.asarray(x)[:n] for x in (e.accel, e.mass, e.max_speed))
            speed = accel * math.sqrt(2) * e.dt / (e.damping * mass)
            speed = np.where(cap > 0, np.minimum(speed, cap), speed)
            return EnvSpec(agents=tuple(self.agents), obs_dim=d, action_dim=u, model_features=f or 4,
                           offset_features=(2, 3), position=(2, 3), max_step=tuple(float(s * e.dt) for s in speed))
        return EnvSpec(agents=tuple(self.agents), obs_dim=d, action_dim=u, model_features=f or d, offset_features=(),
                       position=(), max_step=(1.0,) * n)


def differentiable(mpe) -> None:
    """Give a JaxMARL MPE env (0.2.0) a physics step whose gradient is finite where its
    values are: the two methods that take a norm at zero, rewritten with the norm's
    argument replaced where its value is not used (an entity's offset from itself, a speed
    under the cap), so that no 0 / 0 reaches the backward pass. Every value is unchanged."""
    def integrate(p_force, p_pos, p_vel, mass, moveable, max_speed):  # one entity's (JaxMARL's vmaps it)
        p_pos = p_pos + p_vel * mpe.dt
        p_vel = p_vel * (1 - mpe.damping)
        p_vel = p_vel + (p_force / mass) * mpe.dt * moveable
        square = jnp.square(p_vel[0]) + jnp.square(p_vel[1])
        over = (jax.lax.stop_gradient(jnp.sqrt(square)) > max_speed) & (max_speed >= 0)
        over_max = p_vel / jnp.sqrt(jnp.where(over, square, 1.0)) * max_speed
        return p_pos, jax.lax.select(over, over_max, p_vel)

    def collision_force(idx_a, idx_b, state):
        dist_min = mpe.rad[idx_a] + mpe.rad[idx_b]
        delta_pos = state.p_pos[idx_a] - state.p_pos[idx_b]
        dist = jnp.sqrt(jnp.where(idx_a == idx_b, 1.0, jnp.sum(jnp.square(delta_pos))))
        k = mpe.contact_margin
        penetration = jnp.logaddexp(0, -(dist - dist_min) / k) * k
        force = mpe.contact_force * delta_pos / dist * penetration
        force = jnp.array([force * mpe.moveable[idx_a], -force * mpe.moveable[idx_b]])
        c = (~mpe.collide[idx_a]) | (~mpe.collide[idx_b]) | (idx_a == idx_b)
        return jax.lax.select(c, jnp.zeros((2, 2)), force)

    mpe._integrate_state = jax.vmap(integrate)
    mpe._get_collision_force = collision_force


def to_box(actions, low, high):
    """Actions in [-1, 1]^U mapped into the box [low, high] (its middle for 0); unchanged
    where the box is [-1, 1]^U. low, high: numbers or [U] (numpy: not traced)."""
    low, high = np.broadcast_arrays(np.asarray(low, np.float32), np.asarray(high, np.float32))
    if np.all(low == -1) and np.all(high == 1):
        return actions
    return (low + high) / 2 + (high - low) / 2 * actions


@dataclass(frozen=True)
class SpreadCost:
    """Simple spread's task cost per step, shared by its agents, from their model features
    (velocity, position, then each landmark's position relative to the agent: JaxMARL's
    observation's first 4 + 2 L): the sum over landmarks of the nearest agent's distance
    (the negated global reward), plus per pair of agents closer than ``touch`` (the sum of
    their radii, where JaxMARL counts a collision) ``collision`` times how far they
    overlap, in units of ``touch`` (JaxMARL's -1 per collision, made differentiable)."""

    landmarks: int = 3
    touch: float = 0.3
    collision: float = 1.0

    def __call__(self, *features):
        f = jnp.stack(features, 1)  # [T, A, F]
        rel = f[..., 4:4 + 2 * self.landmarks].reshape(*f.shape[:2], self.landmarks, 2)
        cover = jnp.sum(jnp.min(jnp.linalg.norm(rel, axis=-1), 1), -1)  # [T]
        pos = f[..., 2:4]
        gap = jnp.linalg.norm(pos[:, :, None] - pos[:, None] + jnp.eye(f.shape[1])[..., None], axis=-1)
        overlap = jnp.sum(jnp.triu(jax.nn.relu(1 - gap / self.touch), 1), (1, 2))
        return cover + self.collision * overlap


@dataclass(frozen=True)
class TagCost:
    """Simple tag's task cost per step for its predators (the first ``predators`` agents),
    from every agent's model features (velocity, then position): the nearest predator's
    distance to each prey, summed (JaxMARL rewards a touch, +10 to every predator and -10 to
    the prey; the distance is its differentiable approach). The prey play its negation."""

    predators: int = 3

    def __call__(self, *features):
        f = jnp.stack(features, 1)  # [T, A, F]
        chase, prey = f[:, :self.predators, 2:4], f[:, self.predators:, 2:4]
        gap = jnp.linalg.norm(chase[:, :, None] - prey[:, None], axis=-1)  # [T, predators, prey]
        return jnp.sum(jnp.min(gap, 1), -1)
