"""MADDPG's envs and the steppers that play its rounds: ``JaxStepper`` for JAX envs with the
JaxMARL interface (ours, or any of JaxMARL's through the registry's wrapper, ``jaxmarl:NAME``),
one compiled function per round, and ``HostStepper`` for the two-robot tasks, a Python loop
over ``TwoRobot``'s batched MuJoCo steps around a jitted actor. Each round gives its
transitions, one array per ``TRANSITION``."""

from __future__ import annotations

from functools import cache, partial
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from matsm.baselines.maddpg import MADDPG, MADDPGConfig
from matsm.envs.base import MultiAgentEnv
from matsm.folder import TrainError

if TYPE_CHECKING:
    from matsm.baselines.maddpg_run import MADDPGRunConfig

TRANSITION = ("obs", "actions", "rewards", "next_obs", "over", "terminal")


def make_env(cfg: MADDPGRunConfig, scenes: int | None = None, seed: int | None = None):
    """The env of a run.

    A JAX env (the registry's, JaxMARL's through its wrapper), or a two-robot ``TwoRobot``.

    Args:
        cfg: the run's config (its ``env`` and ``max_steps``).
        scenes: a ``TwoRobot``'s scenes (default: the run's).
        seed: the seed a ``TwoRobot``'s episodes start from (default: the run's).

    Returns:
        The env.
    """
    from matsm.envs import config_of, entry, make, names

    try:
        entry(cfg.env)
    except (KeyError, ValueError, ImportError) as err:
        raise TrainError(f"{cfg.env}: {err.args[0]}" if cfg.env.startswith("jaxmarl:") else
                         f"unknown env {cfg.env!r}: choose one of {', '.join(names())} or jaxmarl:NAME") from None
    if entry(cfg.env).host:
        from matsm.envs.two_robot import TwoRobot

        return TwoRobot(config_of(cfg.env, max_steps=cfg.max_steps), scenes=scenes or cfg.scenes,
                        seed=cfg.seed if seed is None else seed)
    return make(cfg.env, max_steps=cfg.max_steps)


def algorithm(cfg: MADDPGRunConfig, env, maddpg: MADDPGConfig | None = None) -> MADDPG:
    """The MADDPG of ``env``'s agents, which must share their observation and action spaces.

    Args:
        cfg: the run's config (its env's name and ``maddpg``).
        env: the run's env (a host env's actions in [-1, 1]).
        maddpg: settings in place of ``cfg.maddpg``, or None.

    Returns:
        The algorithm.
    """
    spaces = [env.action_space(a) for a in env.agents] if isinstance(env, MultiAgentEnv) else None
    obs_dims = {env.observation_space(a).shape[0] for a in env.agents} if spaces else {env.spec.obs_dim}
    boxes = {tuple(tuple(float(x) for x in np.broadcast_to(b, s.shape)) for b in (s.low, s.high))
             for s in spaces} if spaces else set()
    if len(boxes) > 1 or len(obs_dims) > 1:
        raise TrainError(f"{cfg.env}: MADDPG here needs every agent to have the same observation and action spaces")
    if spaces:
        low, high = boxes.pop()
    else:
        low, high = (-1.0,) * env.spec.action_dim, (1.0,) * env.spec.action_dim
    return MADDPG(maddpg or cfg.maddpg, len(env.agents), obs_dims.pop(), low, high)


class JaxStepper:
    """``scenes`` copies of a JAX env stepped by a compiled round; its state is a pytree."""

    def __init__(self, env, alg: MADDPG, scenes: int, steps: int):
        self.env, self.alg, self.scenes, self.steps = env, alg, scenes, steps

    def stack(self, d):
        """Per-agent values as one array, agents on the last axis of [scenes] leaves, else the second last.

        Args:
            d: agent name -> [scenes] or [scenes, D].

        Returns:
            [scenes, A] or [scenes, A, D].
        """
        return jnp.stack([d[a] for a in self.env.agents], -1 if jnp.ndim(d[self.env.agents[0]]) == 1 else -2)

    def start(self, key) -> dict:
        """The scenes' first states.

        Args:
            key: the resets' draws.

        Returns:
            The carry: {"env": the states, "obs" [scenes, A, D], "returns" [scenes, A] zero}.
        """
        obs, state = jax.vmap(self.env.reset)(jax.random.split(key, self.scenes))
        return {"env": state, "obs": self.stack(obs), "returns": jnp.zeros((self.scenes, self.alg.agents))}

    @partial(jax.jit, static_argnums=(0, 4))
    def play(self, actor, carry: dict, key, noise: bool = True):
        """One round: ``steps`` steps of every scene, each ended episode reset at once.

        Args:
            actor: every agent's actor parameters, stacked.
            carry: the scenes' carry (``start``'s, or the last round's).
            key: the round's randomness.
            noise: explore with the algorithm's noise; else the deterministic actors.

        Returns:
            (the carry after ``steps`` steps, {TRANSITION..., returns} [steps, scenes, ...]).
        """
        env, agents = self.env, self.env.agents

        def body(carry, k):
            k_act, k_step, k_reset = jax.random.split(k, 3)
            obs = carry["obs"]
            actions = self.alg.explore(actor, obs, k_act) if noise else self.alg.policy(actor, obs)
            act = {a: actions[:, i] for i, a in enumerate(agents)}
            next_obs, state, rewards, dones, _ = jax.vmap(env.step_env)(
                jax.random.split(k_step, self.scenes), carry["env"], act)
            next_obs, rewards, over = self.stack(next_obs), self.stack(rewards), dones["__all__"]
            reset_obs, reset_state = jax.vmap(env.reset)(jax.random.split(k_reset, self.scenes))
            pick = lambda x, y: jnp.where(over.reshape(over.shape + (1,) * (x.ndim - 1)), x, y)  # noqa: E731
            returns = carry["returns"] + rewards
            out = {"obs": obs, "actions": actions, "rewards": rewards, "next_obs": next_obs, "over": over,
                   "terminal": over & (state.step < env.max_steps), "returns": returns}
            carry = {"env": jax.tree.map(pick, reset_state, state), "obs": pick(self.stack(reset_obs), next_obs),
                     "returns": jnp.where(over[:, None], 0.0, returns)}
            return carry, out

        return jax.lax.scan(body, carry, jax.random.split(key, self.steps))


class HostStepper:
    """A two-robot ``TwoRobot`` of ``scenes`` scenes stepped on the host; the carry is its
    state (``TwoRobot.state``) with the running returns."""

    def __init__(self, env, alg: MADDPG, scenes: int, steps: int):
        self.env, self.alg, self.scenes, self.steps = env, alg, scenes, steps
        self.act = host_actor(alg)

    def start(self, key) -> dict:
        """The scenes as ``TwoRobot`` starts them (its seed decides; ``key`` is not used).

        Args:
            key: not used.

        Returns:
            The carry: {"env": ``TwoRobot.state()``, "returns" [scenes, A] zero}.
        """
        return {"env": self.env.state(), "returns": np.zeros((self.scenes, self.alg.agents))}

    def play(self, actor, carry, key, noise: bool = True):
        """One round: ``steps`` steps of every scene, each ended episode reset at once.

        Args:
            actor: every agent's actor parameters, stacked.
            carry: the scenes' carry (``start``'s, or the last round's).
            key: the round's randomness, folded with each step's index.
            noise: explore with the algorithm's noise; else the deterministic actors.

        Returns:
            (the carry after ``steps`` steps, {TRANSITION..., returns} [steps, scenes, ...], numpy).
        """
        env = self.env
        env.set_state(carry["env"])
        returns = np.array(carry["returns"])
        obs = env.obs()
        out: dict[str, list] = {k: [] for k in (*TRANSITION, "returns")}
        for s in range(self.steps):
            actions = np.asarray(self.act(actor, obs.astype(np.float32), key, s, noise))
            next_obs, rewards, over = env.step(actions)
            returns = returns + rewards
            for k, v in zip(out, (obs, actions, rewards, next_obs, over, env.fell.copy(), returns)):
                out[k].append(v)
            returns = np.where(over[:, None], 0.0, returns)
            obs = env.reset(over)
        trans = {k: np.stack(v).astype(np.float32 if k not in ("over", "terminal") else bool) for k, v in out.items()}
        return {"env": env.state(), "returns": returns}, trans


@cache  # one compilation per algorithm in a process (evaluating many policies)
def host_actor(alg: MADDPG):
    """The jitted actor of a host stepper.

    Args:
        alg: the algorithm.

    Returns:
        (actor, obs [B, A, D], key, step, noise) -> actions [B, A, U].
    """
    return jax.jit(lambda actor, obs, key, s, noise: alg.explore(actor, obs, jax.random.fold_in(key, s))
                   if noise else alg.policy(actor, obs), static_argnums=4)


def stepper(env, alg: MADDPG, scenes: int, steps: int):
    """The stepper of ``env`` by its interface (a JAX ``MultiAgentEnv``, or a batched host env).

    Args:
        env: the env.
        alg: the algorithm whose actors act.
        scenes: the scenes played at once.
        steps: the steps of every scene per ``play``.

    Returns:
        A ``JaxStepper`` or a ``HostStepper``.
    """
    return (JaxStepper if isinstance(env, MultiAgentEnv) else HostStepper)(env, alg, scenes, steps)
