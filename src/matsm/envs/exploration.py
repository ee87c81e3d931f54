"""The envs' exploration policies, vectorized in JAX: the paper's semi-random one (appendix)
for the particle domains, and held random torques for the two-robot task. An env's registry
entry names its own (``matsm.envs.registry.Entry.explore``); collection, warm-up and the
scripted players use it.

``ExplorationPolicy``:

Each agent pushes with a unit force in a random direction for ``push_steps`` steps,
coasts on its inertia for ``coast_steps`` steps, then picks a new direction and repeats.
Agents start at random points of that cycle so they do not turn in lockstep. The paper
says only that the agent "continues to move with inertia"; with ``random_coast`` each
cycle coasts for a number of steps drawn uniformly from 0..coast_steps. A fixed cycle of
5 + 5 equals the TSM's segment of H = 10, so every window's future repeats its past's
push/coast phase and a model learns to copy it ("phase lock"); random coasts break
that, and let a push follow a push. With
``toward_other > 0`` the new direction is the normalized sum of a uniformly random unit
vector and ``toward_other`` times the unit vector to the other agent (box bumper: it
makes the agents meet and collide more often). With ``cardinal`` the direction is then
rounded to the nearest of the four axis directions (the paper's box-bumper agents push
"in one of the four cardinal directions"); the environment itself takes any 2-D force.

Any number of agents, and actions of any size U: directions are uniform on the unit sphere
of the action space (``init``'s ``action_dim``), or with ``directions = "corners"`` (ours) a
uniformly random corner of the action box, every component +-1: full throttle in every
component, where a unit direction of U = 5 (JaxMARL's MPE) pushes at about half the force a
planner can exert; and the actions lie in [-1, 1]^U
(``matsm.envs.jaxmarl.to_box`` maps them into another box: coasting is its middle). ``toward_other`` needs
two agents, ``cardinal`` 2-D actions (box bumper's).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
from flax import struct

static = partial(struct.field, pytree_node=False)  # a policy's setting: part of its compiled program's structure


@dataclass(frozen=True)
class ExplorationPolicy:
    push_steps: int = 5
    coast_steps: int = 5
    toward_other: float = 0.0
    force: float = 1.0  # action magnitude while pushing, in [0, 1]
    cardinal: bool = False
    random_coast: bool = False  # coast 0..coast_steps steps per cycle, uniformly (ours; the paper: fixed)
    directions: str = "sphere"  # of a push: "sphere", unit (the paper's), or "corners" of the box (ours)

    def __post_init__(self):
        if self.push_steps < 1 or self.coast_steps < 0:
            raise ValueError("push_steps must be >= 1 and coast_steps >= 0")
        if not 0.0 <= self.force <= 1.0:
            raise ValueError(f"force must lie in [0, 1], got {self.force}")
        if self.directions not in ("sphere", "corners"):
            raise ValueError(f"unknown directions {self.directions!r}: use sphere or corners")
        if self.directions == "corners" and (self.toward_other or self.cardinal):
            raise ValueError("toward_other and cardinal turn unit directions; corners are not unit")

    def draw(self, key, n: int, dim: int) -> jax.Array:
        """n new push directions [n, dim].

        Args:
            key: a JAX PRNG key.
            n: how many (one per agent).
            dim: the action size U.

        Returns:
            Unit vectors [n, dim] (``"sphere"``), or corners of [-1, 1]^dim, every component +-1
            (``"corners"``).
        """
        if self.directions == "corners":
            return jnp.where(jax.random.bernoulli(key, 0.5, (n, dim)), 1.0, -1.0)
        return random_unit(key, n, dim)

    def init(self, key, n_agents: int, action_dim: int = 2) -> PolicyState:
        """The policy state of a new episode: a first direction per agent, and each agent at a random
        point of its push-coast cycle, so that agents do not turn in lockstep.

        Args:
            key: a JAX PRNG key.
            n_agents: how many agents.
            action_dim: the action size U.

        Returns:
            The ``PolicyState``, rows [n_agents].
        """
        k_dir, k_phase = jax.random.split(key)
        coast = self.coast_length(jax.random.fold_in(key, 1), n_agents)
        return PolicyState(direction=self.snap(self.draw(k_dir, n_agents, action_dim)),
                           phase=jax.random.randint(k_phase, (n_agents,), 0, self.push_steps + coast),
                           coast=coast)

    def coast_length(self, key, n: int) -> jax.Array:
        """Steps of coasting of a new cycle, per agent: [n].

        Args:
            key: a JAX PRNG key (read only with ``random_coast``).
            n: how many agents.

        Returns:
            Int32 counts [n]: ``coast_steps``, or with ``random_coast`` uniform in 0..coast_steps.
        """
        if not self.random_coast:
            return jnp.full((n,), self.coast_steps, jnp.int32)
        return jax.random.randint(key, (n,), 0, self.coast_steps + 1)

    def snap(self, direction):
        """With ``cardinal``, unit directions [n, 2] rounded to the nearest axis direction.

        Args:
            direction: directions [n, U] (U = 2 with ``cardinal``).

        Returns:
            The directions [n, U]: rounded with ``cardinal``, else unchanged.

        Raises:
            ValueError: when ``cardinal`` is set and the directions are not 2-D.
        """
        if not self.cardinal:
            return direction
        if direction.shape[-1] != 2:
            raise ValueError(f"cardinal directions are 2-D; these actions have {direction.shape[-1]} components")
        along_x = jnp.abs(direction[:, :1]) >= jnp.abs(direction[:, 1:])
        return jnp.sign(direction) * jnp.concatenate([along_x, ~along_x], -1)

    def act(self, key, ps: PolicyState, pos) -> tuple[jax.Array, PolicyState]:
        """One step of every agent: it pushes along its direction, or coasts, and draws a new
        direction where its cycle starts again.

        Args:
            key: a JAX PRNG key.
            ps: the policy state (``init``'s, or the last ``act``'s).
            pos: every agent's position [n_agents, 2] (only ``toward_other`` reads it).

        Returns:
            The actions [n_agents, U] (``force`` times the direction while pushing, 0 while
            coasting) and the next policy state.

        Raises:
            ValueError: when ``toward_other`` is set and there are not two agents whose actions
                have as many components as their positions.
        """
        n, u = ps.direction.shape
        fresh = self.draw(key, n, u)
        if self.toward_other:
            if (n, u) != (2, pos.shape[-1]):
                raise ValueError(f"toward_other pulls one of two agents to the other along its positions; "
                                 f"got {n} agents with {u}-D actions")
            to_other = pos[::-1] - pos  # two agents: each one's partner is the other
            to_other = to_other / jnp.maximum(jnp.linalg.norm(to_other, axis=-1, keepdims=True), 1e-6)
            fresh = fresh + self.toward_other * to_other
            fresh = fresh / jnp.maximum(jnp.linalg.norm(fresh, axis=-1, keepdims=True), 1e-6)
        direction = jnp.where((ps.phase == 0)[:, None], self.snap(fresh), ps.direction)
        pushing = (ps.phase < self.push_steps)[:, None]
        action = jnp.where(pushing, self.force * direction, 0.0)
        ends = ps.phase + 1 >= self.push_steps + ps.coast
        coast = jnp.where(ends, self.coast_length(jax.random.fold_in(key, 1), n), ps.coast)
        return action, PolicyState(direction=direction, phase=jnp.where(ends, 0, ps.phase + 1), coast=coast)


def random_unit(key, n: int, dim: int = 2) -> jax.Array:
    """n unit vectors uniform on the sphere of ``dim`` dimensions: [n, dim] (in 2-D by an angle).

    Args:
        key: a JAX PRNG key.
        n: how many.
        dim: their dimension.

    Returns:
        The unit vectors [n, dim].
    """
    if dim == 2:
        angle = jax.random.uniform(key, (n,), maxval=2 * jnp.pi)
        return jnp.stack([jnp.cos(angle), jnp.sin(angle)], -1)
    v = jax.random.normal(key, (n, dim))
    return v / jnp.maximum(jnp.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


@struct.dataclass
class PolicyState:
    direction: jax.Array  # [n_agents, 2] unit vectors
    phase: jax.Array  # [n_agents] step within the push-coast cycle
    coast: jax.Array  # [n_agents] coasting steps of the current cycle


@struct.dataclass
class HeldTorques:
    """The two-robot exploration: torques uniform in [-scale, scale]^2 per agent, each draw held
    ``hold`` steps (0.1 s at the defaults), so that the arms sweep rather than jitter in place.
    ``scale = 0`` holds the arms still. As a policy (``matsm.planning.policies.Policy``) it
    decides once per hold; ``torques`` draws a whole batch of episodes' at once (collection)."""

    hold: int = static(default=5)
    scale: float = static(default=1.0)

    @property
    def steps(self) -> int:
        return self.hold

    def init(self, key):
        """The policy state: none (the ``matsm.planning.policies.Policy`` interface).

        Args:
            key: unused.
        """
        return None

    def act(self, key, state, agent: int, past, now):
        """One decision: a torque pair uniform in [-scale, scale]^2, held ``hold`` steps.

        Args:
            key: a JAX PRNG key.
            state: the policy state (None), passed through.
            agent: the acting agent's index (unused).
            past: the last H real steps of every agent [H, A, C] (unused).
            now: every agent's observation [A, D] (unused).

        Returns:
            The torques [hold, 2], the state unchanged, and no info (None).
        """
        u = jax.random.uniform(key, (1, 2), minval=-self.scale, maxval=self.scale)
        return jnp.repeat(u, self.hold, 0), state, None

    def torques(self, key, steps: int, scenes: int) -> jax.Array:
        """[steps, scenes, 2 agents, 2] torques of ``scenes`` episodes of ``steps`` steps.

        Args:
            key: a JAX PRNG key.
            steps: steps per episode, >= 0.
            scenes: how many episodes, >= 1.

        Returns:
            The torques [steps, scenes, 2, 2], each draw held ``hold`` steps.

        Raises:
            ValueError: when ``steps`` < 0, ``scenes`` < 1 or ``hold`` < 1.
        """
        if steps < 0 or scenes < 1 or self.hold < 1:
            raise ValueError(f"need steps >= 0, scenes >= 1 and hold >= 1, got {steps}, {scenes} and {self.hold}")
        draws = jax.random.uniform(key, (-(-steps // self.hold), scenes, 2, 2), minval=-self.scale,
                                   maxval=self.scale)
        return jnp.repeat(draws, self.hold, axis=0)[:steps]
