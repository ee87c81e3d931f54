"""The episodes that policies play (``matsm.planning.policies.Policy``: planners, MADDPG's actor,
the scripted and exploration policies), the compiled functions taking the policies as arguments.

Two runners play an episode: ``episode`` for JAX envs, one compiled function (an outer
``lax.scan`` over segments around an inner one over steps; ``rollouts`` plays a batch of
them), and ``host_episode`` for envs stepped outside JAX, a Python loop around the jitted
decisions. Both lay keys out the same way, so the same key gives the same episode.

The past that a model needs before the first decision: with ``warmup`` every agent first
follows the data's exploration policy for H steps from the start, and the episode proper
begins after them, with that real past (the same for every policy given the same key; an
agent that explores afterwards too goes on with its warm-up state). Without it, the first
past is the initial state repeated with zero actions, which no exploration window looks
like (a model then tends to decode near-zero actions, and the executed segment becomes
the next past).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Float

from matsm.envs.base import HostEnv, JaxEnv
from matsm.envs.exploration import ExplorationPolicy
from matsm.io import fits
from matsm.planning.policies import Explore, needs_state


@struct.dataclass
class Episode:
    """One episode (a batch of them from ``rollouts`` and ``play``: a leading axis R on every
    array): T steps of A agents, model features F, steps of C channels (features, then the
    U action components), decisions every H steps."""

    features: Float[Array, "T+1 A F"]  # every agent's model features, the start included
    past: Float[Array, "H A C"]  # the first decision's past (the warm-up, or agents at rest)
    actions: Float[Array, "T A U"]  # executed actions
    rewards: Float[Array, "T A"] | None  # the env's rewards for them (a JAX env's only if asked: ``rewards``)
    predicted: tuple  # per agent: [segments, k * H, C] its chosen plan at each decision (None if scripted)
    against: tuple  # per agent: the others' trajectories it was chosen against, a tuple of [segments, k * H, C]

    @property
    def pos(self):
        """[..., T + 1, A, 2]: the particle domains' features start with position, then velocity."""
        return self.features[..., :2]

    @property
    def vel(self):
        return self.features[..., 2:4]


def segment_length(policies) -> int:
    """The H that every multi-step policy decides at (1 if none does).

    Args:
        policies: every agent's policy, in agent order.

    Returns:
        The multi-step policies' segment length H, or 1 where every policy acts step by step.

    Raises:
        ValueError: when two multi-step policies decide at different H.
    """
    hs = {p.steps for p in policies if p.steps > 1}
    if len(hs) > 1:
        raise ValueError(f"the policies' segment lengths differ: {sorted(hs)}")
    return hs.pop() if hs else 1


def check(policies, horizon: int | None, max_steps: int, warmup: bool, explore) -> int:
    """H (the planners', or ``horizon`` when every policy is scripted) after checks.

    Args:
        policies: every agent's policy, in agent order.
        horizon: H where every policy is scripted (None: 10); where a planner decides, None or its H.
        max_steps: the episode's steps, a whole number of segments.
        warmup: whether the episode starts with H steps of the exploration policy.
        explore: the data's exploration policy (needed with ``warmup``), or None.

    Returns:
        The episode's segment length H.

    Raises:
        ValueError: when ``warmup`` lacks ``explore``, ``horizon`` is not the planners' H, or
            ``max_steps`` is not a multiple of H.
    """
    if warmup and explore is None:
        raise ValueError("a warm-up follows the data's exploration policy: pass explore")
    h = segment_length(policies)
    h = (horizon or 10) if h == 1 else h
    if horizon not in (None, h):
        raise ValueError(f"the planners decide every {h} steps, not {horizon}")
    if max_steps % h:
        raise ValueError(f"episodes of {max_steps} steps are not whole segments of {h}")
    return h


def keys(key, n: int):
    """An episode's keys, laid out the same way by both runners.

    Args:
        key: the episode's key.
        n: the number of agents A.

    Returns:
        (the scripted policies' init, each agent's init [n], the segments' root, the warm-up).
    """
    k_policy, k_z, k_run = jax.random.split(key, 3)
    return k_policy, jax.random.split(k_z, n), k_run, jax.random.fold_in(key, 1)


def initial_states(policies, k_policy, k_agents):
    """Every agent's policy state at the episode's start.

    Scripted (per-step) policies start from the shared key, so that agents exploring together
    draw as one joint policy; planners from their own.

    Args:
        policies: every agent's policy, in agent order.
        k_policy: the scripted policies' shared key.
        k_agents: each agent's own key [A].

    Returns:
        The states, a list in agent order.
    """
    return [p.init(k_policy if p.steps == 1 else k) for p, k in zip(policies, k_agents)]


def at_rest(now, h: int, actions: int = 2):
    """The past segment [H, A, C] of agents at rest: their features repeated, zero actions.

    Args:
        now: every agent's model features [A, F].
        h: the segment length H.
        actions: the action size U of the zeros.

    Returns:
        The past [H, A, F + U].
    """
    return jnp.concatenate([jnp.broadcast_to(now, (h, *now.shape)), jnp.zeros((h, now.shape[0], actions))], -1)


def decide(policies, states, past, key, env_state=None):
    """The decisions of the multi-step policies before a segment.

    Args:
        policies: every agent's policy, in agent order.
        states: every agent's policy state.
        past: the last H real steps of every agent [H, A, C] (model features, then actions).
        key: the segment's key.
        env_state: the env's state at the decision; goes only to the policies that need it
            (``needs_state``).

    Returns:
        (per agent (actions [H, U], info) or None for a per-step policy; the new states; the key
        of the segment's steps).
    """
    ks = jax.random.split(key, len(policies) + 1)
    out = [p.act(ks[a], states[a], a, past, env_state if needs_state(p) else None) if p.steps > 1 else None
           for a, p in enumerate(policies)]
    states = [s if d is None else d[1] for s, d in zip(states, out)]
    return [None if d is None else (d[0], d[2]) for d in out], states, ks[-1]


def step_actions(policies, decided, states, t, key, past, now):
    """Every agent's action at step t of a segment.

    Args:
        policies: every agent's policy, in agent order.
        decided: ``decide``'s per agent (actions [H, U], info), or None for a per-step policy.
        states: every agent's policy state.
        t: the step within the segment, 0 to H - 1.
        key: the step's key.
        past: the segment's past [H, A, C], for the per-step policies.
        now: every agent's observation at this step [A, D].

    Returns:
        (actions [A, U], the new states, the env's key).
    """
    k_policy, k_env = jax.random.split(key)
    acts, new = [], []
    for a, p in enumerate(policies):
        if decided[a] is None:
            u, s, _ = p.act(k_policy, states[a], a, past, now)
            acts.append(u[0])
            new.append(s)
        else:
            acts.append(decided[a][0][t])
            new.append(states[a])
    return jnp.stack(acts), new, k_env


def warm_action(guide: Explore, ps, key, now):
    """A warm-up step's actions: every agent follows the exploration policy.

    Args:
        guide: the exploration policy that all agents follow.
        ps: its joint policy state.
        key: the step's key.
        now: every agent's observation [A, D].

    Returns:
        (actions [A, U], the new joint state, the env's key).
    """
    k_policy, k_env = jax.random.split(key)
    action, ps = guide.policy.act(k_policy, ps, guide.positions(now))
    return action, ps, k_env


def episode(env: JaxEnv, policies: tuple, key, state, warmup: bool = False, explore: ExplorationPolicy | None = None,
            horizon: int | None = None, rewards: bool = False) -> Episode:
    """One episode of a JAX env's ``max_steps`` from ``state``, agent a following ``policies[a]``.

    Pure and jittable.

    Args:
        env: a JAX env.
        policies: one policy per agent, in agent order.
        key: the episode's key (``keys`` splits it).
        state: the env's start state.
        warmup: play H steps of the exploration policy first; the episode proper starts after them.
        explore: the data's exploration policy (needed for the warm-up), or None.
        horizon: H where every policy is scripted.
        rewards: record the env's rewards (an output more, so a program of its own).

    Returns:
        The episode (its ``rewards`` None unless asked).
    """
    n, f = env.num_agents, env.spec.model_features
    h = check(policies, horizon, env.max_steps, warmup, explore)
    mask = jnp.asarray(env.spec.action_mask or 1.0)  # [A, U]: zero on agents' padding (EnvSpec.action_sizes)

    def observe(state):
        obs = env.get_obs(state)
        return jnp.stack([obs[a] for a in env.agents])

    def features(state):
        return observe(state)[:, :f]

    def step(state, action, k_env):
        _, state, r, _, _ = env.step_env(k_env, state, dict(zip(env.agents, action)))
        return state, jnp.stack([r[a] for a in env.agents]) if rewards else None

    k_policy, k_agents, k_run, k_warm = keys(key, n)
    states = initial_states(policies, k_policy, k_agents)
    if warmup:
        assert explore is not None  # check's
        guide = Explore.of(explore, env.spec)

        def warm(carry, k):
            state, ps = carry
            now = observe(state)
            action, ps, k_env = warm_action(guide, ps, k, now)
            action = action * mask
            return (step(state, action, k_env)[0], ps), jnp.concatenate([now[:, :f], action], -1)

        (state, ps), past = jax.lax.scan(warm, (state, guide.init(k_policy)), jax.random.split(k_warm, h))
        state = state.replace(step=jnp.zeros_like(state.step))
        states = [ps if p == guide else s for p, s in zip(policies, states)]
    else:
        past = at_rest(features(state), h, env.spec.action_dim)

    def segment(carry, key):
        state, past, states = carry
        decided, states, k_steps = decide(policies, states, past, key, state)

        def inner(carry, xs):
            state, states = carry
            t, k = xs
            now = observe(state)
            action, states, k_env = step_actions(policies, decided, states, t, k, past, now)
            action = action * mask
            state, r = step(state, action, k_env)
            return (state, states), (jnp.concatenate([now[:, :f], action], -1), features(state), r)

        (state, states), (steps, after, r) = jax.lax.scan(inner, (state, states),
                                                          (jnp.arange(h), jax.random.split(k_steps, h)))
        plans = tuple(None if d is None else d[1] for d in decided)
        return (state, steps, states), (after, steps[:, :, f:], r, plans)

    start = features(state)
    _, (after, actions, r, plans) = jax.lax.scan(segment, (state, past, states),
                                                 jax.random.split(k_run, env.max_steps // h))
    return Episode(features=jnp.concatenate([start[None], after.reshape(-1, n, f)]), past=past,
                   actions=actions.reshape(-1, n, actions.shape[-1]), rewards=None if r is None else r.reshape(-1, n),
                   predicted=tuple(None if p is None else p[0] for p in plans),
                   against=tuple(None if p is None else p[1] for p in plans))


@partial(jax.jit, static_argnames=("env", "warmup", "explore", "horizon", "rewards"))
def rollouts(env: JaxEnv, policies: tuple, keys, states, warmup: bool = False, explore: ExplorationPolicy | None = None,
             horizon: int | None = None, rewards: bool = False) -> Episode:
    """``episode`` for each of keys [R] and start states [R], as one vmapped program.

    Compiled once per structure (env, the policies' kinds and settings, R), whatever their parameters.

    Args:
        env: a JAX env.
        policies: one policy per agent, in agent order.
        keys: the episodes' keys [R].
        states: their start states, a pytree with leading axis R.
        warmup: play H steps of the exploration policy first.
        explore: the data's exploration policy (needed for the warm-up), or None.
        horizon: H where every policy is scripted.
        rewards: record the env's rewards.

    Returns:
        The R episodes, a leading axis R on every array.
    """
    return jax.vmap(lambda k, s: episode(env, policies, k, s, warmup, explore, horizon, rewards))(keys, states)


def fits_episodes(spec, max_steps: int, rollouts: int) -> None:
    """Refuse (``matsm.io.TooLarge``, one line) a batch of episodes whose features, actions and
    rewards alone would not fit in memory: the least that ``play`` keeps.

    Args:
        spec: the env's ``EnvSpec``.
        max_steps: steps per episode.
        rollouts: the number of episodes R.

    Raises:
        TooLarge: when they would take more memory than the machine has.
    """
    fits(rollouts * (max_steps + 1) * spec.num_agents * (spec.model_features + spec.action_dim + 1) * 4,
         f"{rollouts:,} episodes of {max_steps:,} steps")


def play(env: JaxEnv, policies: tuple, keys, states, warmup: bool = False, explore: ExplorationPolicy | None = None,
         horizon: int | None = None, chunk: int = 0, rewards: bool = False) -> Episode:
    """``rollouts`` of keys [R] and start states [R] in chunks of ``chunk``.

    The last chunk is padded with repeats of the final rollout so that every chunk runs one program.

    Args:
        env: a JAX env.
        policies: one policy per agent, in agent order.
        keys: the episodes' keys [R].
        states: their start states, a pytree with leading axis R.
        warmup: play H steps of the exploration policy first.
        explore: the data's exploration policy (needed for the warm-up), or None.
        horizon: H where every policy is scripted.
        chunk: episodes per program (0, or R or more: all at once).
        rewards: record the env's rewards.

    Returns:
        The R episodes, a leading axis R on every array.
    """
    r = keys.shape[0]
    fits_episodes(env.spec, env.max_steps, r)
    if not 0 < chunk < r:
        return rollouts(env, policies, keys, states, warmup, explore, horizon, rewards)
    parts = []
    for i in range(0, r, chunk):
        rows = np.minimum(np.arange(i, i + chunk), r - 1)
        k, s = jax.tree.map(lambda x: x[rows], (keys, states))
        parts.append(rollouts(env, policies, k, s, warmup, explore, horizon, rewards))
    return jax.tree.map(lambda *x: jnp.concatenate(x)[:r], *parts)


def starts(env: JaxEnv, key, n: int) -> tuple:
    """The paired starts that every column of a table plays from, with the same keys.

    Args:
        env: a JAX env (its ``reset``).
        key: the one key they all come from.
        n: how many.

    Returns:
        (start states, a pytree with leading axis n; episode keys [n]).
    """
    k_start, k_run = jax.random.split(key)
    return jax.vmap(lambda k: env.reset(k)[1])(jax.random.split(k_start, n)), jax.random.split(k_run, n)


# host_episode's compiled steps: the policies are arguments, so every episode, cell and model
# of one structure shares each program
_decide = jax.jit(decide)
_step_actions = jax.jit(step_actions)
_warm_action = jax.jit(warm_action)


def host_episode(env: HostEnv, policies: tuple, key, warmup: bool = False,
                 explore: ExplorationPolicy | None = None, horizon: int | None = None) -> Episode:
    """``episode`` for an env stepped on the host.

    The same keys and the same decision and action functions, jitted, the env stepped in Python
    between them. The episode starts at the env's current state and ends early where the env
    says ``done`` (then with fewer steps than ``max_steps``).

    Args:
        env: the host env, at the state to start from.
        policies: one policy per agent, in agent order.
        key: the episode's key.
        warmup: play H steps of the exploration policy first.
        explore: the data's exploration policy (needed for the warm-up), or None.
        horizon: H where every policy is scripted.

    Returns:
        The episode, its rewards always recorded.

    Raises:
        ValueError: when a policy plans from a JAX env's state (``needs_state``).
    """
    n, f = env.num_agents, env.spec.model_features
    h = check(policies, horizon, env.max_steps, warmup, explore)
    if any(needs_state(p) for p in policies):
        raise ValueError("a planner on the true physics plans from a JAX env's state; this env steps on the host")
    mask = np.asarray(env.spec.action_mask or 1.0, np.float32)  # as episode's
    k_policy, k_agents, k_run, k_warm = keys(key, n)
    states = initial_states(policies, k_policy, k_agents)
    if warmup:
        assert explore is not None  # check's
        guide = Explore.of(explore, env.spec)
        ps, rows = guide.init(k_policy), []
        for k in jax.random.split(k_warm, h):
            now = env.observe()
            action, ps, k_env = _warm_action(guide, ps, k, now)
            action = np.asarray(action) * mask
            rows.append(np.concatenate([now[:, :f], action], -1))
            env.step(action, k_env)
        past = jnp.asarray(np.stack(rows))
        env.restart_clock()
        states = [ps if p == guide else s for p, s in zip(policies, states)]
    else:
        past = at_rest(jnp.asarray(env.observe()[:, :f]), h, env.spec.action_dim)
    first_past, features, actions, rewards, plans = past, [env.observe()[:, :f]], [], [], []
    for seg_key in jax.random.split(k_run, env.max_steps // h):
        if env.done:
            break
        decided, states, k_steps = _decide(policies, states, past, seg_key)
        plans.append(tuple(None if d is None else d[1] for d in decided))
        rows = []
        for t, k in enumerate(jax.random.split(k_steps, h)):
            now = env.observe()
            action, states, k_env = _step_actions(policies, decided, states, t, k, past, now)
            action = np.asarray(action) * mask
            rows.append(np.concatenate([now[:, :f], action], -1))
            env.step(action, k_env)
            features.append(env.observe()[:, :f])
            actions.append(action)
            rewards.append(np.asarray(env.rewards, np.float32))
            if env.done:
                break
        past = jnp.asarray(np.stack(rows))
    stacked = [jax.tree.map(lambda *x: jnp.stack(x), *(p[a] for p in plans)) if plans and plans[0][a] is not None
               else None
               for a in range(n)]
    return Episode(features=jnp.asarray(np.stack(features)), past=first_past,
                   actions=jnp.asarray(np.stack(actions)), rewards=jnp.asarray(np.stack(rewards)),
                   predicted=tuple(None if s is None else s[0] for s in stacked),
                   against=tuple(None if s is None else s[1] for s in stacked))

