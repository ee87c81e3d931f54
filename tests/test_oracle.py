"""The true-physics planner model (``matsm.planning.oracle``) against the environment itself."""

import jax
import jax.numpy as jnp
import numpy as np
from test_table1 import tiny_models

from matsm.envs import make
from matsm.planning import PlannerConfig
from matsm.planning.mpc import Planner, play
from matsm.planning.oracle import TruePhysics


def env_episode(env, key, actions):
    """Every step's model features [T + 1, 2, 6] of the env under actions [T, 2, 2]."""
    obs, state = env.reset(key)
    feats = [jnp.stack([obs[a][:6] for a in env.agents])]
    for u in actions:
        obs, state, *_ = env.step_env(key, state, {a: u[i] for i, a in enumerate(env.agents)})
        feats.append(jnp.stack([obs[a][:6] for a in env.agents]))
    return jnp.stack(feats)


def test_raw_action_rollouts_are_the_envs_steps_for_each_agents_own_kinematics():
    """Each agent (predator and the faster prey) rolled out from its first step and its
    actions reaches the env's states; with the wrong agent's circle it does not."""
    env = make("predator_prey_safe_zone", start="different_sides")  # apart: no contact between the agents
    actions = jax.random.uniform(jax.random.PRNGKey(1), (20, 2, 2), minval=-0.95, maxval=0.95)
    feats = env_episode(env, jax.random.PRNGKey(0), actions)
    oracle = TruePhysics(env, steps=5)
    for agent in (0, 1):
        past = jnp.concatenate([feats[:1, agent], actions[:1, agent]], -1)  # step 0 and its action
        out = oracle.rollout({}, past, jnp.arctanh(actions[1:, agent]), agent)
        np.testing.assert_allclose(out[:, :6], feats[1:-1, agent], atol=1e-5)
        np.testing.assert_allclose(out[:, 6:], actions[1:, agent], atol=1e-6)
        wrong = oracle.rollout({}, past, jnp.arctanh(actions[1:, agent]), 1 - agent)
        assert np.abs(np.asarray(wrong[:, 2:4] - feats[1:-1, agent, 2:4])).max() > 0.05


def test_prior_rollouts_move_the_tsms_decoded_actions_by_the_true_physics():
    """Over a TSM's latents: the actions are its decoder's, and stepping the env with them
    gives the rolled-out states."""
    tsm_model, params, *_ = tiny_models()
    env = make("predator_prey_safe_zone", start="different_sides")
    h = tsm_model.horizon
    warm = jax.random.uniform(jax.random.PRNGKey(2), (h, 2, 2), minval=-0.5, maxval=0.5)
    feats = env_episode(env, jax.random.PRNGKey(0), warm)
    past = jnp.concatenate([feats[:h, 0], warm[:, 0]], -1)
    out = TruePhysics(env, tsm_model).rollout(params, past, jax.random.normal(jax.random.PRNGKey(3), (2, 2)), 0)
    u = out[:, 6:]
    assert out.shape == (2 * h, 8) and np.all(np.abs(u) <= 1.0)
    replay = env_episode(env, jax.random.PRNGKey(0), jnp.concatenate([warm, jnp.stack([u, jnp.zeros_like(u)], 1)]))
    np.testing.assert_allclose(out[:, :6], replay[h:-1, 0], atol=1e-5)


def test_the_oracle_predator_catches_the_exploration_prey_better_than_random():
    """MPC on the true physics: a planner that knows the dynamics ends nearer the prey than
    the exploration policy does from the same starts and keys."""
    from matsm.data.exploration import policy_of
    from matsm.planning.mpc import Explore

    *_, data = tiny_models()
    env = make("predator_prey_safe_zone", max_steps=30)
    explore = Explore(policy_of(data.meta))
    cfg = PlannerConfig(restarts=4, opponent_samples=2, segments=3, iterations=20)
    oracle = Planner(TruePhysics(env, steps=10), {}, env.cost, cfg)
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    states = jax.vmap(lambda k: env.reset(k)[1])(keys)
    dist = {}
    for name, predator in (("oracle", oracle), ("random", explore)):
        ep = play(env, (predator, explore), keys, states, True, explore.policy)
        dist[name] = float(jnp.linalg.norm(ep.pos[:, -10:, 0] - ep.pos[:, -10:, 1], axis=-1).mean())
    assert dist["oracle"] < 0.6 * dist["random"], dist
