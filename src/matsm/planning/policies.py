"""The policy interface, and the scripted policies.

Every policy that plays an episode (``matsm.planning.mpc``) is a ``Policy``: the latent
planner, MADDPG's actor (``matsm.baselines.maddpg.Actor``), the scripted ones here, and the
two-robot exploration (``matsm.envs.exploration.HeldTorques``).
A policy is a pytree (a ``flax.struct`` dataclass): its arrays are its leaves, its
settings static fields that compare by value, so that compiled functions take policies
as arguments and serve every policy of one structure.
"""

from __future__ import annotations

from typing import Any, Protocol

import jax
import jax.numpy as jnp
from flax import struct

from matsm.envs.exploration import ExplorationPolicy, static


class Policy(Protocol):
    """``steps``: how many actions one decision gives (a planner's segment H; a per-step
    policy's 1). ``init(key) -> state``. ``act(key, state, agent, past, now) -> (actions
    [steps, U], state, info)``: ``agent`` is the acting agent's index, ``past`` [H, A, C]
    the last H real steps of every agent (model features, then actions; multi-step
    policies decide from it), ``now`` [A, D] every agent's observation at this step
    (per-step policies act on it; for multi-step ones None, or the env's state where the
    policy ``needs_state``: a planner on the true physics); ``info`` is what the episode
    keeps of the decision (a planner's plan and what it was chosen against, or None)."""

    steps: int

    def init(self, key) -> Any:
        """The policy's state at an episode's start.

        Args:
            key: its randomness.

        Returns:
            The state that the first ``act`` takes.
        """
        ...

    def act(self, key, state, agent: int, past, now) -> tuple[jax.Array, Any, Any]:
        """One decision: the next ``steps`` actions.

        Args:
            key: the decision's randomness.
            state: the policy's state.
            agent: the acting agent's index.
            past: the last H real steps of every agent [H, A, C] (model features, then actions);
                multi-step policies decide from it.
            now: every agent's observation at this step [A, D] (per-step policies act on it); for
                multi-step ones None, or the env's state where the policy ``needs_state``.

        Returns:
            (actions [steps, U], the new state, info: what the episode keeps of the decision, or None).
        """
        ...


def needs_state(policy) -> bool:
    """Whether a policy (or a planner's model) decides from the env's true state: a planner on the true physics.

    Args:
        policy: a policy, or a planner's model.

    Returns:
        Its ``needs_state``, False where it has none.
    """
    return getattr(policy, "needs_state", False)


@struct.dataclass
class Explore:
    """The data's exploration policy for one agent. Its state is the joint policy state of
    all ``agents`` (of which this agent's row acts), so that agents exploring together with
    the same keys move exactly as one joint exploration policy does."""

    policy: ExplorationPolicy = static()
    agents: int = static(default=2)
    actions: int = static(default=2)  # U
    position: tuple[int, ...] = static(default=(0, 1))  # the observation's position features (``EnvSpec.position``)
    steps = 1

    @classmethod
    def of(cls, policy: ExplorationPolicy, spec) -> Explore:
        """For the agents of an ``EnvSpec``.

        Args:
            policy: the data's exploration policy.
            spec: the env's ``EnvSpec`` (its agents, action size U and position features).

        Returns:
            The exploration policy of one of those agents.
        """
        return cls(policy, spec.num_agents, spec.action_dim, spec.position)

    def init(self, key):
        """The joint exploration state of all ``agents``.

        Args:
            key: the exploration's randomness; agents given the same key explore as one.

        Returns:
            The joint policy state.
        """
        return self.policy.init(key, self.agents, self.actions)

    def positions(self, now):
        """Every agent's position [A, P] in its observation [A, D] (what ``toward_other`` reads).

        Args:
            now: every agent's observation [A, D].

        Returns:
            The position features [A, P].
        """
        lo = self.position[0] if self.position else 0
        if self.position != tuple(range(lo, lo + len(self.position))):
            return now[:, jnp.asarray(self.position)]
        return now[:, lo:lo + len(self.position)]

    def act(self, key, ps, agent: int, past, now):
        """This agent's row of one step of the joint exploration policy.

        Args:
            key: the step's key (the same for every exploring agent).
            ps: the joint policy state.
            agent: the acting agent's index.
            past: not used.
            now: every agent's observation [A, D].

        Returns:
            (this agent's action [1, U], the new joint state, None).
        """
        actions, ps = self.policy.act(key, ps, self.positions(now))
        return actions[agent][None], ps, None


@struct.dataclass
class Evader:
    """Predator-prey's scripted prey (agent 1), every step: away from the predator, plus
    towards the safe zone's centre if there is one. ``env``: its ``PredatorPrey``."""

    env: Any = static()
    steps = 1

    def init(self, key):
        """No state.

        Args:
            key: not used.
        """
        return None

    def act(self, key, state, agent: int, past, now):
        """The prey's unit action, away from the predator (and towards the safe zone's centre).

        Args:
            key: not used.
            state: passed through.
            agent: not used: the action is agent 1's.
            past: not used.
            now: every agent's observation [A, D], positions first.

        Returns:
            (the action [1, 2], ``state``, None).
        """
        pos = now[:, :2]

        def unit(v):
            return v / jnp.maximum(jnp.linalg.norm(v), 1e-6)
        d = unit(pos[1] - pos[0])
        if self.env.config.safe_zone is not None:
            d = d + unit(jnp.asarray(self.env.config.safe_zone.center) - pos[1])
        return unit(d)[None], state, None
