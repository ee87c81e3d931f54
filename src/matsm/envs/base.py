"""The JaxMARL ``MultiAgentEnv`` interface, without importing JaxMARL, and the two contracts
that the rest of matsm types against: ``JaxEnv`` (an env stepped inside compiled functions)
and ``HostEnv`` (one stepped from the host).

Method names, signatures and auto-reset semantics are those of
``jaxmarl.environments.multi_agent_env.MultiAgentEnv`` (JaxMARL 0.2), so JaxMARL's
wrappers and training code accept our environments (tests/test_envs.py runs JaxMARL's
``LogWrapper`` over them). We do not inherit from it because importing jaxmarl costs
several seconds and prints to stdout on every start of the command-line tool.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial, update_wrapper
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import jax
import jax.numpy as jnp
from flax import struct

if TYPE_CHECKING:
    from matsm.envs.spec import EnvSpec


@struct.dataclass
class State:
    done: jax.Array
    step: jax.Array


class Box:
    """A continuous space with bounds, as ``jaxmarl.environments.spaces.Box``."""

    def __init__(self, low, high, shape: tuple[int, ...], dtype=jnp.float32):
        self.low, self.high, self.shape, self.dtype = low, high, shape, dtype

    def sample(self, rng):
        """A point drawn uniformly from the box.

        Args:
            rng: a JAX PRNG key.

        Returns:
            An array of the box's shape and dtype in [low, high].
        """
        return jax.random.uniform(rng, self.shape, minval=self.low, maxval=self.high).astype(self.dtype)

    def contains(self, x):
        """Whether a point lies in the box.

        Args:
            x: an array of the box's shape.

        Returns:
            A boolean scalar array: every component within [low, high].
        """
        return jnp.logical_and(jnp.all(x >= self.low), jnp.all(x <= self.high))


@runtime_checkable
class JaxEnv(Protocol):
    """What collection, the planners and the episode runners read of a JAX env: ours
    (``MultiAgentEnv``'s subclasses) and JaxMARL's through ``matsm.envs.jaxmarl.JaxMARL``."""

    agents: list[str]
    config: Any  # a frozen dataclass: equal configs, equal envs
    max_steps: int

    @property
    def spec(self) -> EnvSpec:
        """What the core knows of the env (an attribute or a property)."""
        ...

    @property
    def num_agents(self) -> int:
        """How many agents act."""
        ...

    def reset(self, key) -> tuple[dict, Any]:
        """A new episode's start.

        Args:
            key: a JAX PRNG key.

        Returns:
            The observations {agent: [obs_dim]} and the start state.
        """
        ...

    def step(self, key, state, actions, reset_state=None) -> tuple:
        """Step, and reset where the episode ended.

        Args:
            key: a JAX PRNG key.
            state: the env state.
            actions: {agent: [U]}.
            reset_state: the state to start again from where the episode ended; None: a fresh reset.

        Returns:
            (obs, state, rewards, dones, infos), as JaxMARL's.
        """
        ...

    def step_env(self, key, state, actions) -> tuple:
        """One transition without auto-reset.

        Args:
            key: a JAX PRNG key.
            state: the env state.
            actions: {agent: [U]}.

        Returns:
            (obs, state, rewards, dones, infos).
        """
        ...

    def get_obs(self, state) -> dict:
        """Every agent's observation of ``state``.

        Args:
            state: the env state.

        Returns:
            {agent: [obs_dim]}.
        """
        ...


class MultiAgentEnv:
    """Jittable multi-agent environment: pure ``reset`` and ``step`` over dicts per agent. Ours
    also have a ``config`` (a frozen dataclass: equal configs, equal envs), a ``spec``
    (``matsm.envs.spec.EnvSpec``), ``max_steps`` and the registry ``name`` they were made by."""

    agents: list[str]
    observation_spaces: dict[str, Box]
    action_spaces: dict[str, Box]
    config: Any
    spec: Any  # its EnvSpec (a property of the particle envs, an attribute of JaxMARL's)
    max_steps: int

    @property
    def num_agents(self) -> int:
        return len(self.agents)

    def reset(self, key):
        """A new episode's start.

        Args:
            key: a JAX PRNG key.

        Returns:
            The observations {agent: [obs_dim]} and the start state.
        """
        raise NotImplementedError

    @partial(jax.jit, static_argnums=(0,))
    def step(self, key, state, actions, reset_state=None):
        """Step, and reset where the episode ended: (obs, state, rewards, dones, infos).

        Args:
            key: a JAX PRNG key, split into the step's and the reset's.
            state: the env state.
            actions: {agent: [U]}.
            reset_state: the state to start again from where the episode ended (its observations
                with it); None: a fresh ``reset``, run lazily (``reset_where_done``).

        Returns:
            ``step_env``'s observations {agent: [obs_dim]}, state, rewards {agent: scalar}, dones
            (per agent and ``"__all__"``) and infos, with the reset's observations and state where
            the episode ended.
        """
        key, key_reset = jax.random.split(key)
        obs_st, states_st, rewards, dones, infos = self.step_env(key, state, actions)
        if reset_state is None:
            obs, states = self.reset_where_done(dones["__all__"], key_reset, obs_st, states_st)
        else:
            pick = lambda x, y: jax.lax.select(dones["__all__"], x, y)  # noqa: E731
            states = jax.tree.map(pick, reset_state, states_st)
            obs = jax.tree.map(pick, self.get_obs(reset_state), obs_st)
        return obs, states, rewards, dones, infos

    def reset_where_done(self, done, key, obs, state):
        """(obs, state), or ``reset(key)`` where done, as JaxMARL's auto-reset.

        JaxMARL computes the reset at every step and selects; under ``vmap`` this runs
        the reset only in steps where some episode of the batch ended, which for our
        fixed-length episodes started together is one step in ``max_steps``. The lazy part
        sees only ``done`` and ``key`` (no floats), so gradients flow through the step.

        Args:
            done: whether the episode ended, a boolean scalar (one per episode under ``vmap``).
            key: the reset's key.
            obs: the step's observations {agent: [obs_dim]}.
            state: the step's state.

        Returns:
            The observations and state: ``reset(key)``'s where done, else ``obs`` and ``state``.
        """
        shapes = jax.eval_shape(self.reset, key)

        def blank(*batch):
            return jax.tree.map(lambda s: jnp.zeros((*batch, *s.shape), s.dtype), shapes)

        @jax.custom_batching.custom_vmap
        def fresh(done, key):
            return jax.lax.cond(done, lambda: self.reset(key), blank)

        @fresh.def_vmap
        def fresh_batched(axis_size, in_batched, done, key):
            done, key = (x if b else jnp.broadcast_to(x, (axis_size, *x.shape))
                         for x, b in zip((done, key), in_batched))
            out = jax.lax.cond(jnp.any(done), lambda: jax.vmap(self.reset)(key), lambda: blank(axis_size))
            return out, jax.tree.map(lambda _: True, out)

        pick = lambda x, y: jax.lax.select(jnp.broadcast_to(done, jnp.shape(x)), x, y)  # noqa: E731
        return jax.tree.map(pick, fresh(done, key), (obs, state))

    def step_env(self, key, state, actions):
        """One transition without auto-reset.

        Args:
            key: a JAX PRNG key.
            state: the env state.
            actions: {agent: [U]}.

        Returns:
            The observations {agent: [obs_dim]}, next state, rewards {agent: scalar}, dones (per
            agent and ``"__all__"``) and infos.
        """
        raise NotImplementedError

    def get_obs(self, state):
        """Every agent's observation of a state.

        Args:
            state: the env state.

        Returns:
            The observations {agent: [obs_dim]}.
        """
        raise NotImplementedError

    def observation_space(self, agent: str) -> Box:
        """An agent's observation space.

        Args:
            agent: its name.

        Returns:
            Its ``Box``.
        """
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> Box:
        """An agent's action space.

        Args:
            agent: its name.

        Returns:
            Its ``Box``.
        """
        return self.action_spaces[agent]

    @property
    def name(self) -> str:
        """The registry's name it was made by (``matsm.envs.registry.make``), else its class's."""
        return self.__dict__.get("registered") or type(self).__name__

    @property
    def agent_classes(self) -> dict:
        return {a: [a] for a in self.agents}


class value_method:
    """A method whose bound form is a value: equal for equal objects (a bound method compares
    its object by identity), so that a compiled function that takes it as a static argument
    (a planner's cost) serves equal envs alike."""

    def __init__(self, fn: Callable):
        self.fn = fn
        update_wrapper(self, fn)

    def __get__(self, obj, owner=None):
        return self if obj is None else BoundMethod(self.fn, obj)

    def __call__(self, *args, **kwargs):
        """The method called unbound, its object passed first.

        Args:
            *args: the object, then the method's arguments.
            **kwargs: the method's keyword arguments.

        Returns:
            What the method returns.
        """
        return self.fn(*args, **kwargs)


@dataclass(frozen=True)
class BoundMethod:
    fn: Callable
    obj: object

    def __call__(self, *args, **kwargs):
        """The method called on ``obj``.

        Args:
            *args: the method's arguments after its object.
            **kwargs: the method's keyword arguments.

        Returns:
            What the method returns.
        """
        return self.fn(self.obj, *args, **kwargs)


@runtime_checkable
class HostEnv(Protocol):
    """An env stepped outside JAX, for ``matsm.planning.episode.host_episode``: ``num_agents``, ``max_steps``,
    ``spec``, ``observe() -> [A, D]`` (numpy, every agent's current observation, whose leading
    ``spec.model_features`` are its model features),
    ``step(actions [A, U], key)``, which moves it on one step and sets ``rewards`` [A] (the
    step's), ``restart_clock()``, which makes the current state the episode's first (after
    a warm-up), and ``done``, true once the episode has ended (``host_episode`` stops there)."""

    num_agents: int
    max_steps: int
    spec: EnvSpec
    done: bool = False
    rewards: Any = None  # [A], numpy: the last step's

    def observe(self) -> Any:
        """Every agent's current observation.

        Returns:
            The observations [A, D], numpy; the leading ``spec.model_features`` of a row are its
            model features.
        """
        raise NotImplementedError

    def step(self, actions, key) -> None:
        """Move on one step, and set ``rewards`` [A] (the step's) and ``done``.

        Args:
            actions: every agent's action [A, U], in [-1, 1].
            key: a JAX PRNG key, for an env whose step draws (ignored by deterministic ones).
        """
        raise NotImplementedError

    def restart_clock(self) -> None:
        """Make the current state the episode's first (after a warm-up)."""
        raise NotImplementedError
