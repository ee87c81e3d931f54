"""Any JaxMARL environment by name (``jaxmarl:MPE_simple_spread_v3``), with a spec.

``JaxMARL(config)`` wraps ``jaxmarl.make(config.name, max_steps=...)`` (MPE: with its action type): the same
``reset``, ``step_env`` and ``get_obs``, equal for equal configs (so compiled functions
share it), and an ``EnvSpec`` read from its spaces. Of an MPE env (JaxMARL's particle
envs, whose observations start with the agent's velocity and position) the model
features are those four, positions 2 and 3, and each agent's furthest step its terminal
speed (accel dt / damping / mass, capped by its max speed) times dt; of any other, every
observation feature, with no positions. JaxMARL is imported when one is made (it takes
seconds, and prints).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from matsm.envs.base import MultiAgentEnv
from matsm.envs.spec import EnvSpec

PREFIX = "jaxmarl:"


@dataclass(frozen=True)
class JaxMARLConfig:
    name: str  # JaxMARL's, e.g. MPE_simple_spread_v3
    max_steps: int = 25  # JaxMARL's MPE default
    action_type: str = "Continuous"  # MPE's; other envs ignore it


class JaxMARL(MultiAgentEnv):
    def __init__(self, config: JaxMARLConfig):
        try:
            import jaxmarl
        except ImportError:
            raise ImportError(f"{PREFIX}{config.name} needs jaxmarl: pip install jaxmarl") from None
        self.config = config
        kwargs = {"max_steps": config.max_steps}
        if config.name.startswith("MPE_"):
            kwargs["action_type"] = config.action_type
        try:
            self.env = jaxmarl.make(config.name, **kwargs)
        except (ValueError, KeyError) as err:
            raise ValueError(f"jaxmarl cannot make {config.name!r} ({err})") from None
        self.agents = list(self.env.agents)
        self.observation_spaces = {a: self.env.observation_space(a) for a in self.agents}
        self.action_spaces = {a: self.env.action_space(a) for a in self.agents}
        self.max_steps = config.max_steps
        self.spec = self.read_spec()  # now, outside any trace: it reads the env's arrays

    def __eq__(self, other):
        return type(other) is type(self) and other.config == self.config

    def __hash__(self):
        return hash((type(self), self.config))

    def reset(self, key):
        return self.env.reset(key)

    def step_env(self, key, state, actions):
        return self.env.step_env(key, state, actions)

    def get_obs(self, state):
        return self.env.get_obs(state)

    @property
    def name(self) -> str:
        return f"{PREFIX}{self.config.name}"

    def read_spec(self) -> EnvSpec:
        obs = {self.observation_spaces[a].shape for a in self.agents}
        act = {self.action_spaces[a].shape for a in self.agents}
        if len(obs) > 1 or len(act) > 1:
            raise ValueError(f"{self.name}: agents with different observation or action sizes are not supported yet "
                             f"(observations {sorted(obs)}, actions {sorted(act)})")
        (d,), (u,) = obs.pop(), act.pop()
        n = len(self.agents)
        if hasattr(self.env, "damping"):  # an MPE env: [velocity, position, ...]
            e = self.env
            accel, mass, cap = (np.asarray(x)[:n] for x in (e.accel, e.mass, e.max_speed))
            speed = accel * math.sqrt(2) * e.dt / (e.damping * mass)
            speed = np.where(cap > 0, np.minimum(speed, cap), speed)
            return EnvSpec(agents=tuple(self.agents), obs_dim=d, action_dim=u, model_features=4,
                           offset_features=(2, 3), position=(2, 3), max_step=tuple(float(s * e.dt) for s in speed))
        return EnvSpec(agents=tuple(self.agents), obs_dim=d, action_dim=u, model_features=d, offset_features=(),
                       position=(), max_step=(1.0,) * n)
