"""MADDPG (Lowe et al. 2017) for continuous actions, the paper's model-free baseline.

Every agent has a deterministic actor mu_i(o_i), bounded by tanh to its action box, and a
centralised critic Q_i(o_1..o_n, a_1..a_n); both have target copies. One update of agent i,
on a batch it samples for itself (as the original does):

    y     = r_i + gamma (1 - terminal) Q'_i(o', mu'_1(o'_1), .., mu'_n(o'_n))
    critic: minimise mean (Q_i(o, a) - y)^2
    actor:  minimise -mean Q_i(o, a with a_i = mu_i(o_i)) + reg * mean(pre-tanh outputs^2)

with the critic's step first and the actor's against the updated critic, each gradient
clipped in norm variable by variable (the original's ``minimize_and_clip``). The paper
runs ``updates`` such updates every ``round`` env steps, then one soft target update
(theta' <- (1 - tau) theta' + tau theta). Agents are stacked on a leading axis and
updated together under ``vmap``, so they must share observation and action sizes.

The replay buffer is a pytree ring buffer (``Buffer``) that lives on the device, is
sampled uniformly with replacement, and is checkpointed with the learner. It stores each
transition's next observation beside its observation, as the original does: at an
episode's end the next observation is the true final one (a timeout bootstraps from it),
while the scene's next row starts from the reset, so a buffer that kept each observation
once would need a second store for those ends. flashbax's buffers do not solve this either
(its item buffer stores both, as here; its trajectory buffer pairs each step with the next
row), so matsm does not use it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import partial
from typing import Any, cast

import jax
import jax.numpy as jnp
import optax
from flax import struct

from matsm.io import fits
from matsm.models.single_step import MLP


@dataclass(frozen=True)
class MADDPGConfig:
    """The paper's settings (appendix, "Implementation Details for MADDPG") where it gives
    them, the original implementation's (openai/maddpg) otherwise; the choices neither
    makes are marked "ours"."""

    hidden: tuple[int, ...] = (64, 64)  # paper: 3-layer MLPs of 64 units (two hidden layers and the output)
    learning_rate: float = 1e-3  # paper: "Adam with the standard hyperparameters" (the original used 1e-2)
    batch_size: int = 512  # paper (the original: 1024)
    round: int = 100  # paper: env steps (transitions, all scenes together) between update phases
    updates: int = 40  # paper: updates per phase, then one target update (the original: 1, target every update)
    gamma: float = 0.95  # original
    tau: float = 0.01  # original: target <- 0.99 target + 0.01 online
    grad_clip: float = 0.5  # original: each variable's gradient clipped to this norm
    actor_reg: float = 1e-3  # original: times the mean square of the actor's pre-squashing outputs
    buffer: int = 1_000_000  # original
    learning_starts: int = 25_600  # original: batch x episode length = 1024 x 25 transitions (the paper's
    # 512 x 2000 would fill the whole buffer before the first update)
    noise: float = 0.1  # ours: Gaussian exploration noise, std in half-widths of the action box, then clipped

    def __post_init__(self):
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden widths must be positive, got {self.hidden}")
        if min(self.batch_size, self.round, self.updates, self.buffer) < 1 or self.learning_starts < 0:
            raise ValueError("batch_size, round, updates and buffer must be positive, learning_starts >= 0")
        if not self.round <= self.buffer or not self.learning_starts <= self.buffer:
            raise ValueError(f"the buffer ({self.buffer}) must hold a round ({self.round}) and learning_starts "
                             f"({self.learning_starts}) transitions, or learning would never start")
        if not (0 < self.learning_rate < float("inf") and 0 <= self.gamma <= 1 and 0 < self.tau <= 1
                and self.grad_clip > 0 and self.actor_reg >= 0 and self.noise >= 0):
            raise ValueError("need a finite learning_rate > 0, gamma in [0, 1], tau in (0, 1], grad_clip > 0, "
                             "actor_reg >= 0 and noise >= 0")


# -- the replay buffer ---------------------------------------------------------------------


@struct.dataclass
class Buffer:
    """Transitions in a ring: ``data`` {obs [N, A, D], actions [N, A, U], rewards [N, A],
    next_obs [N, A, D], terminal [N]}, ``size`` filled entries, ``pos`` the next to write."""

    data: dict
    size: jax.Array
    pos: jax.Array

    @classmethod
    def empty(cls, capacity: int, agents: int, obs_dim: int, action_dim: int) -> Buffer:
        """An empty buffer, refused (``matsm.io.TooLarge``, one line) where it would not fit in memory.

        Args:
            capacity: the transitions it holds, N.
            agents: the number of agents A.
            obs_dim: an agent's observation size D.
            action_dim: an agent's action size U.

        Returns:
            The buffer, ``size`` and ``pos`` 0.

        Raises:
            TooLarge: when it would take more memory than the machine has.
        """
        fits(capacity * (agents * (2 * obs_dim + action_dim + 1) * 4 + 1), f"a replay buffer of {capacity:,}")
        z = jnp.zeros
        data = {"obs": z((capacity, agents, obs_dim)), "actions": z((capacity, agents, action_dim)),
                "rewards": z((capacity, agents)), "next_obs": z((capacity, agents, obs_dim)),
                "terminal": z((capacity,), bool)}
        return cls(data, jnp.array(0, jnp.int32), jnp.array(0, jnp.int32))

    @property
    def capacity(self) -> int:
        return self.data["terminal"].shape[0]

    def add(self, items: dict) -> Buffer:
        """Append n transitions, overwriting the oldest once full.

        Args:
            items: one leaf per key of ``data``, each [n, ...].

        Returns:
            The buffer with them.
        """
        n = items["terminal"].shape[0]
        idx = (self.pos + jnp.arange(n)) % self.capacity
        data = {k: v.at[idx].set(items[k].astype(v.dtype)) for k, v in self.data.items()}
        return Buffer(data, jnp.minimum(self.size + n, self.capacity), (self.pos + n) % self.capacity)

    def sample(self, key, shape: tuple[int, ...]) -> dict:
        """Transitions drawn uniformly with replacement from the filled entries.

        Args:
            key: the draw.
            shape: the batch's leading shape, e.g. (A, B): a batch per agent.

        Returns:
            The transitions, one leaf per key of ``data``, each [*shape, ...].
        """
        idx = jax.random.randint(key, shape, 0, jnp.maximum(self.size, 1))
        return {k: v[idx] for k, v in self.data.items()}


# -- networks and the learner ------------------------------------------------------------------


@struct.dataclass
class Learner:
    """Every agent's networks, target networks and optimizer states, stacked on axis 0."""

    actor: Any  # parameter pytrees
    critic: Any
    actor_target: Any
    critic_target: Any
    actor_opt: Any  # optimizer states
    critic_opt: Any


def clip_each(max_norm: float) -> optax.GradientTransformation:
    """Each leaf scaled down to norm ``max_norm`` (TF's clip_by_norm, variable by variable).

    Args:
        max_norm: the largest norm a variable's gradient keeps.

    Returns:
        The stateless gradient transformation.
    """
    def scale(g):
        norm = jnp.sqrt(jnp.sum(jnp.square(g)))
        return g * jnp.minimum(1.0, max_norm / jnp.maximum(norm, 1e-12))
    return optax.stateless(lambda updates, params=None: jax.tree.map(scale, updates))


@dataclass(frozen=True)
class MADDPG:
    """The algorithm for ``agents`` agents with observations of ``obs_dim`` and actions in the
    box [low, high] ([action_dim] each)."""

    cfg: MADDPGConfig
    agents: int
    obs_dim: int
    low: tuple[float, ...]
    high: tuple[float, ...]

    @property
    def action_dim(self) -> int:
        return len(self.low)

    @property
    def actor_net(self) -> MLP:
        return MLP(self.cfg.hidden, self.action_dim)

    @property
    def critic_net(self) -> MLP:
        return MLP(self.cfg.hidden, 1)

    @property
    def optimizer(self) -> optax.GradientTransformation:
        return optax.chain(clip_each(self.cfg.grad_clip), optax.adam(self.cfg.learning_rate))

    def init(self, key) -> Learner:
        """A new learner: every agent's actor and critic drawn, the targets copies of them.

        Args:
            key: the networks' initialisation.

        Returns:
            The learner, every agent's networks and optimizer states stacked on axis 0.
        """
        k_actor, k_critic = jax.random.split(key)
        obs = jnp.zeros(self.obs_dim)
        joint = jnp.zeros(self.agents * (self.obs_dim + self.action_dim))
        actor = jax.vmap(lambda k: self.actor_net.init(k, obs))(jax.random.split(k_actor, self.agents))
        critic = jax.vmap(lambda k: self.critic_net.init(k, joint))(jax.random.split(k_critic, self.agents))
        opt = jax.vmap(self.optimizer.init)
        copy = partial(jax.tree.map, jnp.copy)  # targets in buffers of their own (the update donates them)
        return Learner(actor, critic, copy(actor), copy(critic), opt(actor), opt(critic))

    def squash(self, pre):
        """Pre-tanh actor outputs into the action box [low, high].

        Args:
            pre: the actor's outputs [..., U].

        Returns:
            The actions [..., U].
        """
        low, high = jnp.asarray(self.low), jnp.asarray(self.high)
        return low + (jnp.tanh(pre) + 1) * (high - low) / 2

    def policy(self, actor, obs):
        """Actions [..., A, U] of the actors (stacked params) on observations [..., A, D].

        Args:
            actor: every agent's actor parameters, stacked on axis 0.
            obs: every agent's observation [..., A, D].

        Returns:
            The actions [..., A, U], in the box.
        """
        return jax.vmap(lambda p, o: self.squash(self.actor_net.apply(p, o)), in_axes=(0, -2), out_axes=-2)(actor, obs)

    def explore(self, actor, obs, key):
        """The actors' actions plus Gaussian noise, clipped to the box.

        Args:
            actor: every agent's actor parameters, stacked on axis 0.
            obs: every agent's observation [..., A, D].
            key: the noise's draw (std ``noise`` in half-widths of the box).

        Returns:
            The actions [..., A, U].
        """
        low, high = jnp.asarray(self.low), jnp.asarray(self.high)
        a = self.policy(actor, obs) + self.cfg.noise * (high - low) / 2 * jax.random.normal(key, obs.shape[:-1] +
                                                                                            (self.action_dim,))
        return jnp.clip(a, low, high)

    def q(self, critic_i, obs, actions):
        """Q_i of a batch.

        Args:
            critic_i: agent i's critic parameters.
            obs: every agent's observation [B, A, D].
            actions: every agent's action [B, A, U].

        Returns:
            The values [B].
        """
        x = jnp.concatenate([obs.reshape(obs.shape[0], -1), actions.reshape(actions.shape[0], -1)], -1)
        return cast(jax.Array, self.critic_net.apply(critic_i, x))[:, 0]

    def target(self, learner: Learner, i, batch):
        """The critic target y of agent i on its batch.

        Args:
            learner: the networks (their targets give y).
            i: the agent's index.
            batch: agent i's transitions (``Buffer.sample``), each leaf [B, ...].

        Returns:
            The targets [B]: r_i + gamma (1 - terminal) Q'_i(o', mu'(o')).
        """
        next_actions = self.policy(learner.actor_target, batch["next_obs"])
        q_next = self.q(jax.tree.map(lambda x: x[i], learner.critic_target), batch["next_obs"], next_actions)
        return batch["rewards"][:, i] + self.cfg.gamma * (1.0 - batch["terminal"]) * q_next

    def update_agent(self, learner: Learner, i, actor_i, critic_i, actor_opt, critic_opt, batch):
        """One update of agent i: the critic's step, then the actor's against the updated critic.

        Args:
            learner: every agent's networks (their targets give the critic's target y).
            i: the agent's index.
            actor_i: its actor parameters.
            critic_i: its critic parameters.
            actor_opt: its actor's optimizer state.
            critic_opt: its critic's optimizer state.
            batch: its transitions, each leaf [B, ...].

        Returns:
            (actor_i, critic_i, actor_opt, critic_opt updated; (the critic's loss, the actor's)).
        """
        y = jax.lax.stop_gradient(self.target(learner, i, batch))

        def critic_loss(c):
            return jnp.mean(jnp.square(self.q(c, batch["obs"], batch["actions"]) - y))

        c_loss, grads = jax.value_and_grad(critic_loss)(critic_i)
        updates, critic_opt = self.optimizer.update(grads, critic_opt, critic_i)
        critic_i = optax.apply_updates(critic_i, updates)

        def actor_loss(p):
            pre = cast(jax.Array, self.actor_net.apply(p, batch["obs"][:, i]))
            actions = batch["actions"].at[:, i].set(self.squash(pre))
            return -jnp.mean(self.q(critic_i, batch["obs"], actions)) + self.cfg.actor_reg * jnp.mean(jnp.square(pre))

        a_loss, grads = jax.value_and_grad(actor_loss)(actor_i)
        updates, actor_opt = self.optimizer.update(grads, actor_opt, actor_i)
        return optax.apply_updates(actor_i, updates), critic_i, actor_opt, critic_opt, (c_loss, a_loss)

    def update(self, learner: Learner, buffer: Buffer, key) -> tuple[Learner, dict]:
        """One update of every agent, each on its own batch.

        Args:
            learner: every agent's networks and optimizer states.
            buffer: the replay buffer to sample from.
            key: the batches' draw.

        Returns:
            (the updated learner, {"critic_loss": [A], "actor_loss": [A]}).
        """
        batch = buffer.sample(key, (self.agents, self.cfg.batch_size))
        actor, critic, actor_opt, critic_opt, (c_loss, a_loss) = jax.vmap(
            partial(self.update_agent, learner))(jnp.arange(self.agents), learner.actor, learner.critic,
                                                  learner.actor_opt, learner.critic_opt, batch)
        learner = dataclasses.replace(learner, actor=actor, critic=critic, actor_opt=actor_opt, critic_opt=critic_opt)
        return learner, {"critic_loss": c_loss, "actor_loss": a_loss}

    def soft_update(self, learner: Learner) -> Learner:
        """The target networks moved ``tau`` of the way to the online ones.

        Args:
            learner: every agent's networks.

        Returns:
            The learner with the new targets.
        """
        mix = lambda target, online: (1 - self.cfg.tau) * target + self.cfg.tau * online  # noqa: E731
        return dataclasses.replace(learner, actor_target=jax.tree.map(mix, learner.actor_target, learner.actor),
                                   critic_target=jax.tree.map(mix, learner.critic_target, learner.critic))

    def learn(self, learner: Learner, buffer: Buffer, key) -> tuple[Learner, dict]:
        """One phase: ``updates`` updates, then a target update.

        Nothing happens (losses NaN) until the buffer holds ``learning_starts`` transitions.

        Args:
            learner: every agent's networks and optimizer states.
            buffer: the replay buffer.
            key: the phase's randomness.

        Returns:
            (the learner, {"critic_loss": [A], "actor_loss": [A]} averaged over the updates).
        """
        def phase():
            def body(lr, k):
                return self.update(lr, buffer, k)
            lr, losses = jax.lax.scan(body, learner, jax.random.split(key, self.cfg.updates))
            return self.soft_update(lr), jax.tree.map(lambda x: jnp.mean(x, 0), losses)

        def wait():
            nan = jnp.full(self.agents, jnp.nan)
            return learner, {"critic_loss": nan, "actor_loss": nan}

        return jax.lax.cond(buffer.size >= max(self.cfg.learning_starts, 1), phase, wait)


@struct.dataclass
class Actor:
    """A trained actor as a policy of ``matsm.planning.mpc`` (one action per step, no noise):
    agent a acts on its observation ``now[a]``. A pytree: the parameters its leaves."""

    alg: MADDPG = struct.field(pytree_node=False)
    actor: dict  # every agent's actor parameters, stacked
    steps = 1

    def init(self, key):
        """No state.

        Args:
            key: not used.
        """
        return None

    def act(self, key, state, agent: int, past, now):
        """Agent ``agent``'s deterministic action on its own observation ``now[agent]``.

        Args:
            key: not used (no noise).
            state: passed through.
            agent: the acting agent's index.
            past: not used.
            now: every agent's observation [A, D].

        Returns:
            (the action [1, U], ``state``, None).
        """
        params = jax.tree.map(lambda x: x[agent], self.actor)
        return self.alg.squash(self.alg.actor_net.apply(params, now[agent]))[None], state, None
