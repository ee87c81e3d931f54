"""A JAX env as a host env: any ``MultiAgentEnv`` stepped from the host, one jitted step at a time."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from matsm.envs.base import HostEnv, MultiAgentEnv


@dataclass
class JaxHost(HostEnv):
    """``env`` (a ``MultiAgentEnv`` with a ``spec``) from ``state``, as a ``HostEnv``: what
    ``matsm.planning.episode.host_episode`` plays, and where the code for host envs meets JAX envs.
    ``done`` is the env's own (``dones["__all__"]``); nothing resets it."""

    env: MultiAgentEnv
    state: Any

    def __post_init__(self):
        self.num_agents, self.max_steps, self.spec = self.env.num_agents, self.env.max_steps, self.env.spec
        agents = self.env.agents
        self._observe = jax.jit(lambda s: jnp.stack([self.env.get_obs(s)[a] for a in agents]))

        def step(k, s, u):
            _, s, rewards, dones, _ = self.env.step_env(k, s, dict(zip(agents, u)))
            return s, jnp.stack([rewards[a] for a in agents]), dones["__all__"]
        self._step = jax.jit(step)

    def observe(self) -> np.ndarray:
        """Every agent's current observation.

        Returns:
            The observations [A, D], numpy, in the env's agent order.
        """
        return np.asarray(self._observe(self.state))

    def step(self, actions, key) -> None:
        """One jitted ``step_env`` (no auto-reset); sets ``rewards`` [A] and ``done`` (``dones["__all__"]``).

        Args:
            actions: every agent's action [A, U], in the env's agent order.
            key: the step's JAX PRNG key.
        """
        self.state, rewards, done = self._step(key, self.state, jnp.asarray(actions))
        self.rewards, self.done = np.asarray(rewards), bool(done)

    def restart_clock(self) -> None:
        """Make the current state the episode's first: the state's step count back to 0, ``done`` false."""
        self.state, self.done = self.state.replace(step=jnp.zeros_like(self.state.step)), False
