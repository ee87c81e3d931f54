"""The true-physics planner model (``matsm.planning.oracle``) against the environment itself."""

import jax
import jax.numpy as jnp
import numpy as np
from test_table1 import tiny_models

from matsm.envs import make
from matsm.planning import PlannerConfig
from matsm.planning.episode import play
from matsm.planning.mpc import Planner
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
    from matsm.data import policy_of
    from matsm.planning.policies import Explore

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



def box_bumper_episode(env, pos, actions):
    """Both agents' model features [T + 1, 2, 8] from positions [2, 2], at rest, under actions [T, 2, 2]."""
    from matsm.envs.particle import ParticleState

    state = ParticleState(p_pos=pos, p_vel=jnp.zeros_like(pos), done=jnp.array(False), step=jnp.array(0))
    feats = [env.get_obs(state)]
    for u in actions:
        obs, state, *_ = env.step_env(jax.random.PRNGKey(0), state, {a: u[i] for i, a in enumerate(env.agents)})
        feats.append(obs)
    return jnp.stack([jnp.stack([f[a] for a in env.agents]) for f in feats])


def test_joint_rollouts_are_the_envs_steps_with_the_agents_contacts():
    """Box bumper's x and y driven into each other: the joint oracle's raw-action rollout is
    the env's own episode, contacts and all (each agent stepped alone would pass through the
    other)."""
    from matsm.planning.oracle import JointPhysics

    env = make("box_bumper")
    pos = jnp.array([[-0.5, 0.6], [0.5, 0.6]])
    actions = jnp.tile(jnp.array([[0.9, 0.0], [-0.9, 0.0]]), (30, 1, 1))  # head on
    feats = box_bumper_episode(env, pos, actions)
    past = jnp.concatenate([feats[:1], actions[:1]], -1)  # [1, 2, 10]
    out = JointPhysics(env, steps=5).rollout({}, past, jnp.arctanh(actions[1:, 0]), jnp.arctanh(actions[1:, 1]))
    np.testing.assert_allclose(out[..., :8], feats[1:-1], atol=1e-5)
    np.testing.assert_allclose(out[..., 8:], actions[1:], atol=1e-6)
    gap = jnp.linalg.norm(feats[-10:, 0, :2] - feats[-10:, 1, :2], axis=-1)
    assert float(gap.min()) > 1.5 * env.config.agent.size  # pressed together, held apart by the (soft) contact
    assert float(feats[-1, 0, 0]) < 0.0 < float(feats[-1, 1, 0])  # neither got past the other


def test_joint_prior_rollouts_follow_the_models_decoded_actions():
    """Over a model of both agents' latents: each segment's actions are the model's decoded
    (U, W) from that segment's past, and the env stepped with them gives the states."""
    from test_planning import both_agents_planner

    from matsm.planning.oracle import JointPhysics

    env = make("box_bumper")
    planner = both_agents_planner("joint", PlannerConfig(), env)
    model, params, h = planner.model, planner.params, planner.model.horizon
    pos = jnp.array([[-0.5, 0.6], [0.5, 0.6]])
    warm = jax.random.uniform(jax.random.PRNGKey(2), (h, 2, 2), minval=-0.5, maxval=0.5)
    feats = box_bumper_episode(env, pos, warm)
    past = jnp.concatenate([feats[:h], warm], -1)  # [H, 2, 10]
    z_x, z_y = jax.random.normal(jax.random.PRNGKey(3), (2, 2, 3))
    out = JointPhysics(env, model).rollout(params, past, z_x, z_y)
    assert out.shape == (2 * h, 2, 10)
    u, w = model.actions(params, past[None], jnp.concatenate([z_x[:1], z_y[:1]], -1))
    np.testing.assert_allclose(out[:h, :, 8:], jnp.clip(jnp.stack([u[0], w[0]], 1), -1, 1), atol=1e-6)
    replay = box_bumper_episode(env, pos, jnp.concatenate([warm, out[:, :, 8:]]))
    np.testing.assert_allclose(out[..., :8], replay[h:-1], atol=1e-5)
