"""The physical-consistency gauges on hand-made cases: the true physics scores 0 and
achieves what it predicts; a decoder whose states ignore its actions scores badly."""

import jax.numpy as jnp
import numpy as np
import pytest

from matsm.data import collect
from matsm.envs import make
from matsm.experiments.gauges import depth_limit, gauges, plan_gauges, replay
from matsm.planning.mpc import zero_sum

T0, H = 10, 10


@pytest.fixture(scope="module")
def episodes():
    data = collect("predator_prey", 16, 40, 3, progress=False)
    grid = data.grid()
    return make("predator_prey"), jnp.asarray(grid.obs), jnp.asarray(grid.actions)


def stretch(obs, actions, e, positions=None):
    """Gauge arguments of episode e's steps T0 .. T0 + H - 1 (positions replaceable)."""
    pos = obs[e, T0:T0 + H, :, :2] if positions is None else positions
    return obs[e, T0, :, :2], obs[e, T0, :, 2:4], pos, actions[e, T0:T0 + H]


def test_true_physics_scores_zero(episodes):
    env, obs, actions = episodes
    limit = depth_limit(env, obs[..., :2])
    for e in range(obs.shape[0]):
        g = gauges(env, *stretch(obs, actions, e), limit)
        for name, v in g.items():
            np.testing.assert_allclose(v, 0.0, atol=1e-6, err_msg=name)


def test_replay_is_the_env_step(episodes):
    env, obs, actions = episodes
    np.testing.assert_allclose(replay(env, obs[0, 0, :, :2], obs[0, 0, :, 2:4], actions[0]), obs[0, 1:, :, :2],
                               atol=1e-6)


def test_states_that_ignore_the_actions_score_badly(episodes):
    """Positions of another episode's motion, moved to start where this one does: continuity
    0 by construction, but they do not follow this episode's actions."""
    env, obs, actions = episodes
    limit = depth_limit(env, obs[..., :2])
    bad = []
    for e in range(obs.shape[0]):
        other = (e + 1) % obs.shape[0]
        moved = obs[other, T0:T0 + H, :, :2] - obs[other, T0, :, :2] + obs[e, T0, :, :2]
        bad.append(gauges(env, *stretch(obs, actions, e, moved), limit))
    assert np.mean([g["consistency"] for g in bad]) > 0.1
    np.testing.assert_allclose([g["continuity"] for g in bad], 0.0, atol=1e-6)


def test_jumps_and_walls_are_caught(episodes):
    env, obs, actions = episodes
    limit = depth_limit(env, obs[..., :2])
    pos, vel, positions, acts = stretch(obs, actions, 0)
    fast = positions.at[:, 0].set(positions[0, 0] + jnp.arange(H)[:, None] * jnp.array([0.2, 0.0]))
    g = gauges(env, pos, vel, fast, acts, limit)
    assert float(g["overspeed"][0]) == 1.0 and float(g["overspeed"][1]) == 0.0
    through = positions.at[:, 0].set(jnp.linspace(-0.5, 0.5, H)[:, None] * jnp.array([1.0, 0.0]))
    g = gauges(env, pos, vel, through, acts, limit)
    # the wall spans x in [-0.2, 0.2]: the centres at |x| <= 0.2 - limit are too deep
    assert 0.2 <= float(g["inside"][0]) <= 0.5 and float(g["continuity"][0]) > 0.0


def test_a_true_plan_achieves_its_predicted_cost(episodes):
    env, obs, actions = episodes
    limit = depth_limit(env, obs[..., :2])
    steps = jnp.concatenate([obs[:, :-1, :, :6], actions], -1)  # [E, T, A, 8]
    own, other = steps[2, T0:T0 + 2 * H, 0], (steps[2, T0:T0 + 2 * H, 1],)  # [T, C], the prey's (a 1-tuple)
    cost = zero_sum(env.cost, 0)
    g = plan_gauges(env, cost, 0, limit, obs[2, T0, :, :2], obs[2, T0, :, 2:4], own, other)
    np.testing.assert_allclose(g["achieved_cost"], g["predicted_cost"], rtol=1e-5)
    assert not bool(g["through_wall"]) and float(g["consistency"]) < 1e-6
    # A plan that claims to stand on the prey, with the same actions, achieves far less.
    liar = own.at[:, :2].set(other[0][:, :2])
    g = plan_gauges(env, cost, 0, limit, obs[2, T0, :, :2], obs[2, T0, :, 2:4], liar, other)
    assert float(g["predicted_cost"]) == 0.0 and float(g["achieved_cost"]) > 1.0
    for agent in (0, 1):  # the prey's plans are scored with its own (negated) cost
        g = plan_gauges(env, zero_sum(env.cost, agent), agent, limit, obs[2, T0, :, :2], obs[2, T0, :, 2:4],
                        *((own, other) if agent == 0 else (other[0], (own,))))
        np.testing.assert_allclose(g["achieved_cost"], g["predicted_cost"], rtol=1e-5)
