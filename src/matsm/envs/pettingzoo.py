"""PettingZoo faces: the two-robot scene as a ``ParallelEnv``, and any ``ParallelEnv`` with
Box spaces as a host env.

``TwoRobotParallel(config)`` is one MuJoCo scene of a two-robot task (``TwoRobot`` with one
scene) behind PettingZoo's parallel API: ``reset(seed, options) -> (observations, infos)``
and ``step(actions) -> (observations, rewards, terminations, truncations, infos)``, dicts per
agent. An episode terminates when the object falls off the platform and is truncated
after ``max_steps``; the seed of ``reset`` picks the starts (the scene's own seeding: episode
e of seed s starts where ``TwoRobot`` with seed s starts its e-th). It passes PettingZoo's
``parallel_api_test`` (tests/test_registry.py).

``JaxParallel(name)`` is any JAX env of the registry (``matsm.envs.registry.make``'s name and
config overrides) behind the same API: ``reset(seed)`` draws the start from
``PRNGKey(seed)`` (the next key of its own chain without a seed), each step is the env's
jitted ``step_env`` on the actions (in [-1, 1]^U, as the pipeline's), an episode terminates
where the env says it is done before ``max_steps`` and is truncated at ``max_steps``.

``ParallelHost(env, spec)`` plays any PettingZoo parallel env whose spaces are Boxes (mpe2's
particle envs, say) as a ``matsm.envs.base.HostEnv``, so ``matsm.planning.episode.host_episode``
runs planners in it: actions in [-1, 1]^U mapped into the env's boxes (``jaxmarl.to_box``),
observations stacked in agent order (agents of fewer observation values or action components
padded with zeros to the largest, as the JaxMARL wrapper pads), the episode done once any
agent terminates or is
truncated, or after ``max_steps``. ``spec`` says which observation features the models see
(default: all of them, no positions).
"""

from __future__ import annotations

import numpy as np

from matsm.envs.base import HostEnv
from matsm.envs.jaxmarl import to_box
from matsm.envs.spec import EnvSpec

try:
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError:  # the faces need pettingzoo (the test extra has it, through mpe2)
    ParallelEnv, spaces = object, None  # type: ignore[assignment,misc]


class TwoRobotParallel(ParallelEnv):
    metadata = {"name": "matsm_two_robot_v0", "render_modes": []}

    def __init__(self, config=None):
        from matsm.envs.two_robot import TwoRobot, TwoRobotConfig

        if spaces is None:
            raise ImportError("the PettingZoo face needs pettingzoo: pip install pettingzoo")
        self.config = config or TwoRobotConfig()
        self.scene, self.fresh = TwoRobot(self.config, scenes=1, nthread=1), True
        self.possible_agents = list(self.scene.agents)
        self.agents = []
        d, u = self.scene.spec.obs_dim, self.scene.spec.action_dim
        self._obs = {a: spaces.Box(-np.inf, np.inf, (d,), np.float32) for a in self.possible_agents}
        self._act = {a: spaces.Box(-1.0, 1.0, (u,), np.float32) for a in self.possible_agents}

    def observation_space(self, agent):
        """An agent's observation space: ``obs_dim`` (21) unbounded float32 values.

        Args:
            agent: its name.

        Returns:
            A gymnasium ``Box``.
        """
        return self._obs[agent]

    def action_space(self, agent):
        """An agent's action space: its torques in [-1, 1]^2.

        Args:
            agent: its name.

        Returns:
            A gymnasium ``Box``.
        """
        return self._act[agent]

    def observations(self, obs) -> dict:
        """The scene's observations as PettingZoo's dict.

        Args:
            obs: ``TwoRobot.obs``'s [1, 2, 21].

        Returns:
            The observations {agent: float32 [21]}.
        """
        return {a: obs[0, i].astype(np.float32) for i, a in enumerate(self.possible_agents)}

    def reset(self, seed=None, options=None):
        """Start an episode: with a seed, a new scene's first; without, the scene's next.

        Args:
            seed: the scene's seed (``TwoRobot``'s); None: go on with the current scene.
            options: unused (PettingZoo's API).

        Returns:
            The observations {agent: float32 [21]} and an empty info per agent.
        """
        from matsm.envs.two_robot import TwoRobot

        if seed is not None:
            self.scene, self.fresh = TwoRobot(self.config, scenes=1, seed=seed, nthread=1), True
        obs = self.scene.obs() if self.fresh else self.scene.reset()  # a new scene has started its first episode
        self.agents, self.fresh = list(self.possible_agents), False
        return self.observations(obs), {a: {} for a in self.agents}

    def step(self, actions):
        """One step of both arms; ``agents`` empties when the episode ends.

        Args:
            actions: {agent: torques [2]}, clipped to [-1, 1].

        Returns:
            The observations, rewards, terminations (the object fell), truncations (``max_steps``
            reached without a fall) and infos, dicts per agent.
        """
        u = np.stack([np.asarray(actions[a], np.float64) for a in self.possible_agents])[None]
        obs, rewards, _ = self.scene.step(u)
        fell, late = bool(self.scene.fell[0]), bool(self.scene.t[0] >= self.config.max_steps)
        agents = self.agents
        out: tuple = (self.observations(obs), {a: float(rewards[0, i]) for i, a in enumerate(self.possible_agents)},
               {a: fell for a in agents}, {a: late and not fell for a in agents}, {a: {} for a in agents})
        if fell or late:
            self.agents = []
        return out


class JaxParallel(ParallelEnv):
    metadata = {"name": "matsm_jax_v0", "render_modes": []}

    def __init__(self, name: str, **overrides):
        import jax

        from matsm.envs.registry import entry, make

        if spaces is None:
            raise ImportError("the PettingZoo face needs pettingzoo: pip install pettingzoo")
        if entry(name).host:
            raise ValueError(f"{name} steps on the host; its PettingZoo face is its own (TwoRobotParallel)")
        self.env = make(name, **overrides)
        self.metadata = {**self.metadata, "name": name}
        self.possible_agents: list[str] = list(self.env.agents)
        self.agents: list[str] = []
        d, u = self.env.spec.obs_dim, self.env.spec.action_dim
        self._obs = {a: spaces.Box(-np.inf, np.inf, (d,), np.float32) for a in self.possible_agents}
        self._act = {a: spaces.Box(-1.0, 1.0, (u,), np.float32) for a in self.possible_agents}
        self._reset, self._step = jax.jit(self.env.reset), jax.jit(self.env.step_env)
        self.key, self.state, self.t = jax.random.PRNGKey(0), None, 0

    def observation_space(self, agent):
        """An agent's observation space: ``obs_dim`` unbounded float32 values.

        Args:
            agent: its name.

        Returns:
            A gymnasium ``Box``.
        """
        return self._obs[agent]

    def action_space(self, agent):
        """An agent's action space: [-1, 1]^U, as the pipeline's.

        Args:
            agent: its name.

        Returns:
            A gymnasium ``Box``.
        """
        return self._act[agent]

    def observations(self, obs) -> dict:
        """The env's observations as numpy float32.

        Args:
            obs: {agent: [obs_dim]}.

        Returns:
            The observations {agent: float32 [obs_dim]}.
        """
        return {a: np.asarray(obs[a], np.float32) for a in self.possible_agents}

    def reset(self, seed=None, options=None):
        """Start an episode from ``PRNGKey(seed)``, or without a seed from the next key of its own chain.

        Args:
            seed: the key's seed; None: go on with the current chain.
            options: unused (PettingZoo's API).

        Returns:
            The observations {agent: float32 [obs_dim]} and an empty info per agent.
        """
        import jax

        self.key = jax.random.PRNGKey(seed) if seed is not None else self.key
        self.key, k = jax.random.split(self.key)
        obs, self.state = self._reset(k)
        self.agents, self.t = list(self.possible_agents), 0
        return self.observations(obs), {a: {} for a in self.agents}

    def step(self, actions):
        """One jitted ``step_env`` of the actions, clipped to [-1, 1]; ``agents`` empties when the episode ends.

        Args:
            actions: {agent: [U]}.

        Returns:
            The observations, rewards, terminations (the env done before ``max_steps``),
            truncations (at ``max_steps``) and infos, dicts per agent.
        """
        import jax

        self.key, k = jax.random.split(self.key)
        acts = {a: np.clip(np.asarray(actions[a], np.float32), -1.0, 1.0) for a in self.possible_agents}
        obs, self.state, rewards, dones, _ = self._step(k, self.state, acts)
        self.t += 1
        late = self.t >= self.env.max_steps
        over = bool(dones["__all__"]) and not late
        agents = self.agents
        out: tuple = (self.observations(obs), {a: float(rewards[a]) for a in self.possible_agents},
               {a: over for a in agents}, {a: late for a in agents}, {a: {} for a in agents})
        if over or late:
            self.agents = []
        return out


class ParallelHost(HostEnv):
    """A PettingZoo parallel env (reset already or not) as a host env; ``reset(seed)`` starts an episode."""

    def __init__(self, env, spec: EnvSpec | None = None, max_steps: int | None = None):
        self.env, self.names = env, list(env.possible_agents)
        boxes = [env.action_space(a) for a in self.names]
        shapes = [env.observation_space(a).shape for a in self.names] + [b.shape for b in boxes]
        if any(len(s) != 1 for s in shapes):
            raise ValueError("ParallelHost needs every agent's observation and action to be a 1-D Box")
        self.boxes = boxes
        self.dims = [env.observation_space(a).shape[0] for a in self.names]
        self.sizes = [b.shape[0] for b in boxes]
        d, u = max(self.dims), max(self.sizes)  # agents of fewer padded with zeros, as the JaxMARL wrapper pads
        sizes = {"action_sizes": tuple(self.sizes)} if len(set(self.sizes)) > 1 else {}
        self.spec = spec or EnvSpec(agents=tuple(self.names), obs_dim=d, action_dim=u, model_features=d,
                                    offset_features=(), position=(), max_step=(1.0,) * len(self.names), **sizes)
        self.num_agents = len(self.names)
        self.max_steps = max_steps or getattr(env.unwrapped, "max_cycles", None) or 25
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Start an episode.

        Args:
            seed: the env's ``reset`` seed; None: the env's own choice.
        """
        obs, _ = self.env.reset(seed=seed)
        self._obs, self.t, self.done, self.rewards = obs, 0, False, np.zeros(self.num_agents, np.float32)

    def observe(self) -> np.ndarray:
        """Every agent's current observation, padded with zeros to the largest.

        Returns:
            The observations [A, D], float32 numpy, in agent order.
        """
        d = max(self.dims)
        return np.stack([np.pad(np.asarray(self._obs[a], np.float32), (0, d - n))
                         for a, n in zip(self.names, self.dims)])

    def step(self, actions, key=None) -> None:
        """Move on one step: each agent's own action components mapped into its box (``to_box``);
        sets ``rewards`` [A] and ``done``.

        Args:
            actions: every agent's action [A, U] in [-1, 1], in agent order.
            key: unused.
        """
        acts = {a: np.asarray(to_box(np.asarray(actions[i][:n], np.float32), b.low, b.high), np.float32)
                for i, (a, b, n) in enumerate(zip(self.names, self.boxes, self.sizes))}
        self._obs, rewards, terminations, truncations, _ = self.env.step(acts)
        self.rewards = np.array([rewards[a] for a in self.names], np.float32)
        self.t += 1
        self.done = any(terminations.values()) or any(truncations.values()) or self.t >= self.max_steps

    def restart_clock(self) -> None:
        """Make the current state the episode's first: the step count back to 0."""
        self.t = 0
