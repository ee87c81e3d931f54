"""An env of a user's own, outside the package, for the tests of issue 44: two agents meet on a
line. It registers itself at import (``matsm --plugin line_env``, or the ``matsm.envs`` entry
point), with no task cost: its planners minimise its own reward, learned from the data.

Each agent observes [its velocity, its position, the other's position relative to it]; both
are rewarded -|x_0 - x_1| per step (one team). Its action pushes it along the line: in
"line_wide" agent "b" has two thrusters (its push their mean) and "a" one, agents of
different action sizes.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from matsm.envs import ExplorationPolicy, register
from matsm.envs.base import Box, MultiAgentEnv
from matsm.envs.registry import REGISTRY, Entry
from matsm.envs.spec import EnvSpec

DT, DAMPING, ACCEL = 0.1, 0.25, 2.0


@dataclass(frozen=True)
class LineConfig:
    max_steps: int = 25
    wide: bool = False  # agent "b" takes 2 action components, "a" 1


@struct.dataclass
class LineState:
    pos: jax.Array  # [2]
    vel: jax.Array  # [2]
    step: jax.Array
    done: jax.Array


class Line(MultiAgentEnv):
    def __init__(self, config: LineConfig = LineConfig()):
        self.config, self.max_steps = config, config.max_steps
        self.agents = ["a", "b"]
        u = 2 if config.wide else 1
        self.observation_spaces = {a: Box(-jnp.inf, jnp.inf, (3,)) for a in self.agents}
        self.action_spaces = {a: Box(-1.0, 1.0, (u,)) for a in self.agents}  # padded to the largest
        top = ACCEL * DT / DAMPING  # terminal speed
        self.spec = EnvSpec(agents=("a", "b"), obs_dim=3, action_dim=u, model_features=3, offset_features=(1,),
                            position=(1,), max_step=(top * DT, top * DT), action_sizes=(1, 2) if config.wide else ())

    def __eq__(self, other):
        return type(other) is type(self) and other.config == self.config

    def __hash__(self):
        return hash((type(self), self.config))

    def reset(self, key):
        state = LineState(jax.random.uniform(key, (2,), minval=-1.0, maxval=1.0), jnp.zeros(2), jnp.zeros((), int),
                          jnp.zeros((), bool))
        return self.get_obs(state), state

    def step_env(self, key, state, actions):
        push = jnp.stack([actions["a"][0], jnp.mean(actions["b"][:2 if self.config.wide else 1])])
        pos = state.pos + state.vel * DT
        vel = state.vel * (1 - DAMPING) + ACCEL * jnp.clip(push, -1, 1) * DT
        step = state.step + 1
        state = LineState(pos, vel, step, step >= self.max_steps)
        r = -jnp.abs(pos[0] - pos[1])
        dones = {a: state.done for a in self.agents} | {"__all__": state.done}
        return self.get_obs(state), state, {a: r for a in self.agents}, dones, {}

    def get_obs(self, state):
        return {"a": jnp.stack([state.vel[0], state.pos[0], state.pos[1] - state.pos[0]]),
                "b": jnp.stack([state.vel[1], state.pos[1], state.pos[0] - state.pos[1]])}


for name, wide in (("line", False), ("line_wide", True)):
    if name not in REGISTRY:
        register(name, Entry(Line, lambda wide=wide: LineConfig(wide=wide), explore=ExplorationPolicy(),
                             teams=(("a", "b"),)))
