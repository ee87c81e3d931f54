"""Any JaxMARL environment by name (``jaxmarl:MPE_simple_spread_v3``), with a spec.

``JaxMARL(config)`` wraps ``jaxmarl.make(config.name, max_steps=...)`` (MPE: with its action type): the same
``reset``, ``step_env`` and ``get_obs``, equal for equal configs (so compiled functions
share it), and an ``EnvSpec`` read from its spaces. Its actions lie in [-1, 1]^U, as every
env's here (the planners clip to it, the single-step model squashes into it), mapped into
the env's own box (MPE's continuous [0, 1]^5) as it steps. Agents that observe fewer values
than others (simple tag's prey: 14 against its predators' 16) have their observations
padded with zeros at the end to the largest, so that every agent's row has one size; so are
agents' actions of fewer components (simple speaker listener's speaker: 3 against the
listener's 5): each agent's step reads its first ones, and the spec's ``action_sizes`` says
which, so that the padding is zero in the data and in every action executed.

Where an agent's own velocity and position sit in its observation is not guessed: it is
read from ``MPE_LAYOUTS``, a table of JaxMARL's MPE scenarios by env id, written from each
scenario's ``get_obs`` (JaxMARL 0.2.0) and checked against the class JaxMARL makes. Where
every agent's observation starts with its velocity and then its own position (simple
spread, simple tag, simple world comm, the FACMAC envs), the spec's positions and offsets
are features 2 and 3, and its model features those four (or the config's
``model_features`` leading ones: simple spread's 10 add the landmarks' relative positions,
which its task cost reads). Anywhere else (a scenario whose agents do not all observe their
own position there: simple, simple push, simple adversary, simple reference, simple crypto,
simple speaker listener; an env not in the table, or made as another class than the
table's; any env but MPE's) the spec has no positions and no offsets, every feature stays
absolute, its model features are all the (padded) observation's (or the config's), and a
warning says so once per env name, with the reason. Of an MPE env each agent's furthest
step is its terminal speed (accel sqrt(2) dt / damping / mass, capped by its max speed)
times dt, or, for an agent that cannot move (not moveable, no accel, a speed cap of 0:
simple crypto's, the speaker's), ``STILL_SPEED`` times dt, so that it stays positive; of
any other env 1. JaxMARL is imported when one is made (it takes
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
import warnings
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from matsm.envs.base import Box, MultiAgentEnv
from matsm.envs.spec import EnvSpec

PREFIX = "jaxmarl:"


@dataclass(frozen=True)
class MPELayout:
    """Where a JaxMARL MPE scenario's agents observe their own velocity and position.

    scenario: JaxMARL's class for it (the env made is checked to be one).
    velocity, position: the features that are every agent's own velocity and own absolute
    position; () where not every agent's observation has them there (or anywhere).
    observes: what each agent role's observation starts with (JaxMARL 0.2.0's ``get_obs``).
    """

    scenario: str
    velocity: tuple[int, ...]
    position: tuple[int, ...]
    observes: str


_FACMAC = MPELayout("SimpleFacmacMPE", (0, 1), (2, 3),
                    "adversaries and good agents: velocity, position, landmarks' and others' offsets, ...")

MPE_LAYOUTS: dict[str, MPELayout] = {
    "MPE_simple_v3": MPELayout("SimpleMPE", (0, 1), (), "its agent: velocity, landmarks' offsets; no position"),
    "MPE_simple_tag_v3": MPELayout("SimpleTagMPE", (0, 1), (2, 3),
                                   "adversaries: velocity, position, landmarks' and others' offsets, the good agents' "
                                   "velocities; good agents: velocity, position, landmarks' and others' offsets"),
    "MPE_simple_world_comm_v3": MPELayout("SimpleWorldCommMPE", (0, 1), (2, 3),
                                          "leader, adversaries and good agents: velocity, position, landmarks' and "
                                          "others' offsets, ..."),
    "MPE_simple_spread_v3": MPELayout("SimpleSpreadMPE", (0, 1), (2, 3),
                                      "every agent: velocity, position, landmarks' and others' offsets, messages"),
    "MPE_simple_crypto_v3": MPELayout("SimpleCryptoMPE", (), (),
                                      "eve: the message; alice: goal colour and key; bob: key and message; "
                                      "no agent moves"),
    "MPE_simple_speaker_listener_v4": MPELayout("SimpleSpeakerListenerMPE", (), (),
                                                "speaker: the goal colour only, and it cannot move; listener: "
                                                "velocity, landmarks' offsets, message"),
    "MPE_simple_push_v3": MPELayout("SimplePushMPE", (0, 1), (),
                                    "adversary: velocity, landmarks' offsets, ...; good agent: velocity, the goal's "
                                    "offset, ...; no position"),
    "MPE_simple_adversary_v3": MPELayout("SimpleAdversaryMPE", (), (),
                                         "adversary: landmarks' offsets, ...; good agents: the goal's offset, ...; "
                                         "no velocity, no position"),
    "MPE_simple_reference_v3": MPELayout("SimpleReferenceMPE", (0, 1), (),
                                         "every agent: velocity, landmarks' offsets, colour, message; no position"),
    "MPE_simple_facmac_v1": _FACMAC,
    "MPE_simple_facmac_3a_v1": _FACMAC,
    "MPE_simple_facmac_6a_v1": _FACMAC,
    "MPE_simple_facmac_9a_v1": _FACMAC,
}
STILL_SPEED = 1.0  # the speed whose step (times dt) an agent that cannot move gets as its max_step
_TOLD: set[str] = set()  # the env names whose absolute features a warning has named already


@dataclass(frozen=True)
class JaxMARLConfig:
    name: str  # JaxMARL's, e.g. MPE_simple_spread_v3
    max_steps: int = 25  # JaxMARL's MPE default
    action_type: str = "Continuous"  # MPE's; other envs ignore it
    model_features: int = 0  # the leading observation features the models see (0: MPE's 4, any other env's all)


def quiet_import(name: str):
    """Import a module with its prints at import silenced (JaxMARL's go to file descriptor 1,
    past ``contextlib.redirect_stdout``, on every command that names a JaxMARL env).

    Args:
        name: the module's dotted name.

    Returns:
        The module (``sys.modules``' own where it is imported already).
    """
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
        kwargs: dict[str, object] = {"max_steps": config.max_steps}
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
                                 "vector in a box; matsm plans continuous actions (docs/add_your_environment.md)")
        sizes = {a: self.env.observation_space(a).shape[0] for a in self.agents}
        self.obs_dim = max(sizes.values())
        self.pad = {a: self.obs_dim - d for a, d in sizes.items()}
        self.observation_spaces = {a: Box(-jnp.inf, jnp.inf, (self.obs_dim,)) for a in self.agents}
        if config.name.startswith("MPE_"):
            differentiable(self.env)
        self.boxes = {a: self.env.action_space(a) for a in self.agents}  # the env's own
        self.sizes = {a: b.shape[0] for a, b in self.boxes.items()}
        u = max(self.sizes.values())  # every agent's actions padded to the largest (EnvSpec.action_sizes)
        self.action_spaces = {a: Box(-1.0, 1.0, (u,)) for a in self.agents}
        self.max_steps = config.max_steps
        self.spec = self.read_spec()  # now, outside any trace: it reads the env's arrays

    def __eq__(self, other):
        return type(other) is type(self) and other.config == self.config

    def __hash__(self):
        return hash((type(self), self.config))

    def reset(self, key):
        """JaxMARL's reset, its observations padded to ``obs_dim``.

        Args:
            key: a JAX PRNG key.

        Returns:
            The observations {agent: [obs_dim]} and JaxMARL's state.
        """
        obs, state = self.env.reset(key)
        return self.padded(obs), state

    def step_env(self, key, state, actions):
        """JaxMARL's ``step_env`` on the actions mapped into its boxes (``to_box``), the observations padded.

        Args:
            key: a JAX PRNG key.
            state: JaxMARL's state.
            actions: {agent: [U]} in [-1, 1]^U, of which each agent's step reads its first
                ``action_sizes`` components.

        Returns:
            The observations {agent: [obs_dim]}, then JaxMARL's next state, rewards, dones and infos.
        """
        obs, state, rewards, dones, infos = self.env.step_env(
            key, state, {a: to_box(u[:self.sizes[a]], self.boxes[a].low, self.boxes[a].high)
                         for a, u in actions.items()})
        return self.padded(obs), state, rewards, dones, infos

    def get_obs(self, state):
        """JaxMARL's observations of a state, padded to ``obs_dim``.

        Args:
            state: JaxMARL's state.

        Returns:
            The observations {agent: [obs_dim]}.
        """
        return self.padded(self.env.get_obs(state))

    def padded(self, obs: dict) -> dict:
        """Observations padded with zeros at the end to ``obs_dim``.

        Args:
            obs: {agent: [its own observation size]}.

        Returns:
            The observations {agent: [obs_dim]}.
        """
        return {a: o if not self.pad[a] else jnp.pad(o, (0, self.pad[a])) for a, o in obs.items()}

    @property
    def name(self) -> str:
        """The registry's name it was made by, else ``jaxmarl:NAME``."""
        return self.__dict__.get("registered") or f"{PREFIX}{self.config.name}"

    def layout(self) -> MPELayout | None:
        """This env's row of ``MPE_LAYOUTS`` where every agent observes its velocity and then
        its own position there; else None, with a warning (once per env name) saying why.

        Returns:
            The ``MPELayout``, or None.
        """
        row = MPE_LAYOUTS.get(self.config.name)
        made = type(self.env).__name__
        if row is not None and row.scenario == made and row.position:
            return row
        if row is None:
            why = "its observation layout is not in matsm.envs.jaxmarl.MPE_LAYOUTS"
        elif row.scenario != made:
            why = f"JaxMARL made a {made}, not the {row.scenario} whose layout MPE_LAYOUTS holds"
        else:
            why = f"not every agent observes its own position ({row.observes})"
        if self.name not in _TOLD:
            _TOLD.add(self.name)
            warnings.warn(f"{self.name}: {why}; its spec has no positions and no offsets, every feature absolute",
                          stacklevel=4)
        return None

    def read_spec(self) -> EnvSpec:
        """The env's ``EnvSpec``, from its spaces, its MPE physics (``mpe_max_step``) and ``layout``.

        Returns:
            The spec: positions and offsets the layout's, model features the config's (0: 4 with a
            layout, else every feature).
        """
        d, f, n = self.obs_dim, self.config.model_features, len(self.agents)
        u = max(self.sizes.values())
        sizes = {"action_sizes": tuple(self.sizes[a] for a in self.agents)} if len(set(self.sizes.values())) > 1 else {}
        step = mpe_max_step(self.env, n) if hasattr(self.env, "damping") else (1.0,) * n
        row = self.layout()
        if row is not None:  # [velocity, position, ...]: the models see those four by default
            return EnvSpec(agents=tuple(self.agents), obs_dim=d, action_dim=u, model_features=f or 4,
                           offset_features=row.position, position=row.position, max_step=step, **sizes)
        return EnvSpec(agents=tuple(self.agents), obs_dim=d, action_dim=u, model_features=f or d, offset_features=(),
                       position=(), max_step=step, **sizes)


def mpe_max_step(mpe, n: int) -> tuple[float, ...]:
    """Each of an MPE env's n agents' furthest step: its terminal speed under the largest
    force (accel sqrt(2), its two components' differences at their extremes) against
    damping, accel sqrt(2) dt / (damping mass), capped by its max speed where it has one
    (>= 0, as JaxMARL caps), times dt. An agent that cannot move (not moveable, accel 0 or a
    cap of 0) gets ``STILL_SPEED`` times dt instead, so that every max_step is positive.

    Args:
        mpe: a JaxMARL MPE env (its ``accel``, ``mass``, ``max_speed``, ``moveable``, ``dt``, ``damping``).
        n: how many agents (its first n entities).

    Returns:
        The agents' max steps, n positive floats.
    """
    accel, mass, cap, moveable = (np.asarray(x)[:n] for x in (mpe.accel, mpe.mass, mpe.max_speed, mpe.moveable))
    speed = accel * math.sqrt(2) * mpe.dt / (mpe.damping * mass) * moveable
    speed = np.where(cap >= 0, np.minimum(speed, cap), speed)
    speed = np.where(speed > 0, speed, STILL_SPEED)
    return tuple(float(s * mpe.dt) for s in speed)


def differentiable(mpe) -> None:
    """Give a JaxMARL MPE env (0.2.0) a physics step whose gradient is finite where its
    values are: the two methods that take a norm at zero, rewritten with the norm's
    argument replaced where its value is not used (an entity's offset from itself, a speed
    under the cap), so that no 0 / 0 reaches the backward pass. Every value is unchanged.

    Args:
        mpe: the env; its ``_integrate_state`` and ``_get_collision_force`` are replaced in place.
    """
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
    where the box is [-1, 1]^U.

    Args:
        actions: the actions [..., U], in [-1, 1].
        low: the box's lower bounds, a number or [U] (numpy: not traced).
        high: the box's upper bounds, a number or [U] (numpy: not traced).

    Returns:
        The actions [..., U], in [low, high].
    """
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
        """The task cost per step.

        Args:
            *features: each agent's model features [T, F], in the env's agent order.

        Returns:
            The costs [T].
        """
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
        """The predators' task cost per step.

        Args:
            *features: each agent's model features [T, F], in the env's agent order, predators first.

        Returns:
            The costs [T].
        """
        f = jnp.stack(features, 1)  # [T, A, F]
        chase, prey = f[:, :self.predators, 2:4], f[:, self.predators:, 2:4]
        gap = jnp.linalg.norm(chase[:, :, None] - prey[:, None], axis=-1)  # [T, predators, prey]
        return jnp.sum(jnp.min(gap, 1), -1)
