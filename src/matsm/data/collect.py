"""Collect exploration episodes: one compiled function per chunk of episodes.

Episode ``i`` of seed ``s`` uses the key ``fold_in(PRNGKey(s), i)``, so a dataset does
not depend on how it was chunked, and its first episodes are those of any larger
dataset with the same seed.

Host envs (the two-robot tasks, ``collect_host``) run B scenes at once on the host, in
rounds: every scene starts an episode, all run until each has ended (the object fell) or
reached ``steps``; episode r B + j is scene j's in round r. Its data depend on the seed
and on B, which the source records.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

import matsm
from matsm.config import to_dict
from matsm.data.dataset import SCHEMA_VERSION, Dataset
from matsm.envs.base import JaxEnv
from matsm.envs.exploration import ExplorationPolicy, HeldTorques
from matsm.io import fits
from matsm.progress import progress_bar


def policy_of(meta: dict) -> ExplorationPolicy:
    """The exploration policy that collected a dataset, from its metadata.

    Args:
        meta: the dataset's metadata (its ``source``).

    Returns:
        The policy.

    Raises:
        ValueError: when the dataset's source is not an exploration policy (MADDPG's data, a file's).
    """
    from matsm.config import from_dict

    if meta["source"]["kind"] != "exploration":
        raise ValueError(f"this dataset comes from {meta['source']['kind']}, not from an exploration policy")
    fields = {k: v for k, v in meta["source"]["policy"].items() if k != "name"}
    return from_dict(ExplorationPolicy, fields, where="dataset policy")


def rollout(env: JaxEnv, policy: ExplorationPolicy, key, steps: int):
    """One episode: (obs [T + 1, A, D], actions [T, A, U], rewards [T, A], dones [T, A]).
    The policy's pull towards another agent (``toward_other``) reads the particle state's
    positions (ours and JaxMARL's MPE). Its actions lie in [-1, 1]^U, as every env's here
    (``matsm.envs.jaxmarl`` maps them into a JaxMARL env's box).

    Args:
        env: a JAX env (its ``reset`` and ``step_env``).
        policy: the exploration policy.
        key: the episode's PRNG key.
        steps: T, the episode's steps.

    Returns:
        (obs [T + 1, A, D], actions [T, A, U], rewards [T, A], dones [T, A]).
    """
    k_reset, k_policy, k_run = jax.random.split(key, 3)
    obs, state = env.reset(k_reset)
    ps = policy.init(k_policy, env.num_agents, env.spec.action_dim)
    mask = jnp.asarray(env.spec.action_mask or 1.0)  # [A, U]: zero on agents' padding (EnvSpec.action_sizes)

    def body(carry, k):
        state, ps = carry
        k_act, k_step = jax.random.split(k)
        pos = state.p_pos[:env.num_agents] if hasattr(state, "p_pos") else jnp.zeros((env.num_agents, 2))
        action, ps = policy.act(k_act, ps, pos)
        action = action * mask
        obs, state, reward, done, _ = env.step_env(k_step, state, dict(zip(env.agents, action)))
        return (state, ps), (stack(env, obs), action, stack(env, reward), stack(env, done))

    _, (obs_t, actions, rewards, dones) = jax.lax.scan(body, (state, ps), jax.random.split(k_run, steps))
    return jnp.concatenate([stack(env, obs)[None], obs_t]), actions, rewards, dones


def stack(env: JaxEnv, per_agent: dict) -> jax.Array:
    """A per-agent dict's values, stacked in the env's agent order.

    Args:
        env: the env (its ``agents``).
        per_agent: agent name -> array.

    Returns:
        The arrays stacked, [A, ...].
    """
    return jnp.stack([per_agent[a] for a in env.agents])


@partial(jax.jit, static_argnums=(0, 1, 3))
def rollouts(env: JaxEnv, policy, keys, steps):
    """``rollout`` for every key, vmapped and jitted.

    Args:
        env: a JAX env; static.
        policy: the exploration policy; static.
        keys: one episode's PRNG key each, [N].
        steps: T, each episode's steps; static.

    Returns:
        ``rollout``'s four arrays, each with a leading axis N.
    """
    return jax.vmap(lambda k: rollout(env, policy, k, steps))(keys)


def collect(env_name: str, episodes: int, steps: int, seed: int, policy: ExplorationPolicy | None = None,
            chunk: int = 8192, progress: bool = True, **env_overrides) -> Dataset:
    """Exploration data for ``env_name``, episodes of exactly ``steps`` steps.

    Args:
        env_name: a registered JAX env.
        episodes: E, the episodes.
        steps: T, each episode's steps (also the env's ``max_steps``).
        seed: episode i's key is ``fold_in(PRNGKey(seed), i)``.
        policy: the exploration policy (default: the env entry's ``explore``).
        chunk: the episodes per compiled call.
        progress: whether to show a progress bar.
        **env_overrides: the env config's fields to replace (``matsm.envs.make``).

    Returns:
        The validated dataset.

    Raises:
        ValueError: when episodes or steps is below 1.
    """
    if episodes < 1 or steps < 1:
        raise ValueError(f"episodes and steps must be positive, got {episodes} and {steps}")
    from matsm.envs import entry, make

    env = make(env_name, max_steps=steps, **env_overrides)
    spec = env.spec
    fits(episodes * (steps + 1) * spec.num_agents * (spec.obs_dim + spec.action_dim + 2) * 4,
         f"{episodes:,} episodes of {steps:,} steps")
    policy = policy or entry(env_name).explore
    root = jax.random.PRNGKey(seed)
    size = min(chunk, episodes)
    parts = []
    with progress_bar(f"collecting {env_name}", total=episodes, unit="episodes", enabled=progress) as bar:
        for start in range(0, episodes, size):
            idx = jnp.arange(start, start + size)  # the last chunk runs full size; its tail is dropped
            keys = jax.vmap(partial(jax.random.fold_in, root))(idx)
            n = min(size, episodes - start)
            parts.append(jax.tree.map(lambda x: np.asarray(x[:n]), rollouts(env, policy, keys, steps)))
            bar.advance(n)
    obs, actions, rewards, dones = (np.concatenate(p) for p in zip(*parts))
    meta = {
        "schema_version": SCHEMA_VERSION,
        "matsm_version": matsm.__version__,
        "env": env_name,
        "env_config": to_dict(env.config),
        "spec": to_dict(env.spec),
        "source": {"kind": "exploration", "policy": {"name": "exploration", **to_dict(policy)}, "seed": seed},
        "episodes": episodes,
        "steps": steps,
    }
    lengths = np.full(episodes, steps, np.int32)
    return Dataset.from_grid(obs, actions, rewards, dones, lengths, meta).validate()


def collect_host(env_name: str, episodes: int, steps: int, seed: int, scenes: int = 64,
                 policy: HeldTorques | None = None, progress: bool = True) -> Dataset:
    """Exploration data of a two-robot task: random torques held a few steps (``policy``, the
    entry's ``HeldTorques`` by default; round r's from ``fold_in(PRNGKey(seed), r)``); an
    episode ends when the object falls off, or after ``steps``.

    Args:
        env_name: a registered two-robot (host) env.
        episodes: E, the episodes.
        steps: the most steps an episode takes (also the env's ``max_steps``).
        seed: seeds the scenes and, with the round, the torques.
        scenes: B, the scenes run at once (at most ``episodes``); the data depend on it.
        policy: the held torques (default: the env entry's ``explore``).
        progress: whether to show a progress bar.

    Returns:
        The validated dataset.

    Raises:
        ValueError: when episodes, steps or scenes is below 1.
    """
    from matsm.envs import config_of, entry
    from matsm.envs.two_robot import TwoRobot

    if episodes < 1 or steps < 1 or scenes < 1:
        raise ValueError(f"episodes, steps and scenes must be positive, got {episodes}, {steps} and {scenes}")
    cfg = config_of(env_name, max_steps=steps)
    policy = policy or entry(env_name).explore
    spec = entry(env_name).spec_of(cfg)
    fits(episodes * (steps + 1) * spec.num_agents * (spec.obs_dim + spec.action_dim + 2) * 4,
         f"{episodes:,} episodes of {steps:,} steps")
    b = min(scenes, episodes)
    env = TwoRobot(cfg, scenes=b, seed=seed)
    a, d = env.spec.num_agents, env.spec.obs_dim
    rounds = -(-episodes // b)
    obs = np.zeros((rounds * b, steps + 1, a, d), np.float32)
    actions = np.zeros((rounds * b, steps, a, 2), np.float32)
    rewards = np.zeros((rounds * b, steps, a), np.float32)
    dones = np.zeros((rounds * b, steps, a), bool)
    lengths = np.full(rounds * b, steps, np.int32)
    with progress_bar(f"collecting {env_name}", total=episodes, unit="episodes", enabled=progress) as bar:
        for r in range(rounds):
            rows = slice(r * b, (r + 1) * b)
            obs[rows, 0] = env.reset()
            torques = np.asarray(policy.torques(jax.random.fold_in(jax.random.PRNGKey(seed), r), steps, b))
            live = np.ones(b, bool)
            for t in range(steps):
                o, rew, done = env.step(torques[t])
                ended = live & done
                obs[rows][live, t + 1] = o[live]  # a masked write into a view of the round's rows
                for key, value in ((actions, torques[t]), (rewards, rew)):
                    key[rows][live, t] = value[live]
                dones[rows][ended, t] = True
                lengths[rows][ended] = t + 1
                live &= ~done
                if not live.any():
                    break
            bar.advance(min(b, episodes - r * b))
    meta = {"schema_version": SCHEMA_VERSION, "matsm_version": matsm.__version__, "env": env_name,
            "env_config": to_dict(cfg), "spec": to_dict(env.spec),
            "source": {"kind": "exploration", "policy": {"name": "held_random_torques", **to_dict(policy)},
                       "seed": seed, "scenes": b},
            "episodes": episodes, "steps": steps}
    keep = slice(0, episodes)
    return Dataset.from_grid(obs[keep], actions[keep], rewards[keep], dones[keep], lengths[keep], meta).validate()
