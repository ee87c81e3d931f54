"""The PettingZoo faces: the two-robot scene as a ParallelEnv (PettingZoo's own API test, and
the scene's episodes), and a PettingZoo env with Box spaces (mpe2's simple spread) played
as a host env (the env's own episodes under the executed actions)."""

import jax
import numpy as np
import pytest

pytest.importorskip("pettingzoo")


def test_the_two_robot_scene_passes_pettingzoos_parallel_api_test():
    """PettingZoo's parallel_api_test passes; reset(seed) starts the scene's own episode of
    that seed, and steps are the scene's; an episode is truncated at max_steps."""
    from pettingzoo.test import parallel_api_test

    from matsm.envs.pettingzoo import TwoRobotParallel
    from matsm.envs.two_robot import TwoRobot, TwoRobotConfig

    parallel_api_test(TwoRobotParallel(), num_cycles=50)
    cfg = TwoRobotConfig(max_steps=6)
    env, scene = TwoRobotParallel(cfg), TwoRobot(cfg, scenes=1, seed=3)
    obs, _ = env.reset(seed=3)
    np.testing.assert_allclose(obs["left"], scene.obs()[0, 0], rtol=1e-6)
    rng = np.random.default_rng(0)
    for t in range(6):
        u = rng.uniform(-1, 1, (2, 2))
        obs, rewards, terminated, truncated, _ = env.step(dict(zip(env.possible_agents, u)))
        want, want_rewards, _ = scene.step(u[None])
        np.testing.assert_allclose(obs["right"], want[0, 1], rtol=1e-6)
        assert rewards["left"] == want_rewards[0, 0]
        assert truncated["left"] == (t == 5) and not terminated["left"]
    assert env.agents == []


def test_a_pettingzoo_env_with_box_spaces_is_played_as_a_host_env():
    """mpe2's simple spread (continuous actions in [0, 1]^5) through ParallelHost: an MPC
    episode of the exploration policy records the env's own observations and rewards for
    the executed actions mapped into its box, replayed on a fresh env of the same seed."""
    from mpe2 import simple_spread_v4

    from matsm.envs import ExplorationPolicy
    from matsm.envs.jaxmarl import to_box
    from matsm.envs.pettingzoo import ParallelHost
    from matsm.planning.episode import host_episode
    from matsm.planning.policies import Explore

    host = ParallelHost(simple_spread_v4.parallel_env(continuous_actions=True, max_cycles=25))
    host.reset(seed=4)
    assert (host.spec.num_agents, host.spec.obs_dim, host.spec.action_dim, host.max_steps) == (3, 18, 5, 25)
    explore = Explore.of(ExplorationPolicy(), host.spec)
    ep = host_episode(host, (explore,) * 3, jax.random.PRNGKey(0), horizon=5)
    assert ep.actions.shape == (25, 3, 5) and float(np.abs(ep.actions).max()) <= 1.0
    env = simple_spread_v4.parallel_env(continuous_actions=True, max_cycles=25)
    obs, _ = env.reset(seed=4)
    np.testing.assert_array_equal(ep.features[0], np.stack([obs[a] for a in env.possible_agents]))
    for t in range(25):
        acts = {a: np.asarray(to_box(np.asarray(ep.actions[t, i]), 0.0, 1.0), np.float32)
                for i, a in enumerate(env.possible_agents)}
        obs, rewards, *_ = env.step(acts)
        np.testing.assert_allclose(ep.features[t + 1], np.stack([obs[a] for a in env.possible_agents]), rtol=1e-6)
        np.testing.assert_allclose(ep.rewards[t], [rewards[a] for a in env.possible_agents], rtol=1e-6)


@pytest.mark.parametrize("name", ["predator_prey", "box_bumper", "jaxmarl:MPE_simple_tag_v3"])
def test_any_jax_env_of_the_registry_passes_pettingzoos_parallel_api_test(name):
    """JaxParallel: PettingZoo's parallel_api_test passes, reset(seed) is the env's reset from
    PRNGKey(seed) and steps are its step_env (observations and rewards equal), and an episode
    is truncated at max_steps."""
    import jax
    from pettingzoo.test import parallel_api_test

    from matsm.envs import make
    from matsm.envs.pettingzoo import JaxParallel

    parallel_api_test(JaxParallel(name), num_cycles=30)
    face, env = JaxParallel(name), make(name)
    obs, _ = face.reset(seed=4)
    key, k = jax.random.split(jax.random.PRNGKey(4))
    want, state = env.reset(k)
    rng = np.random.default_rng(0)
    for t in range(env.max_steps):
        for a in env.agents:
            np.testing.assert_allclose(obs[a], want[a], rtol=1e-6, atol=1e-7)
        u = {a: rng.uniform(-1, 1, env.spec.action_dim).astype(np.float32) for a in env.agents}
        obs, rewards, terminated, truncated, _ = face.step(u)
        key, k = jax.random.split(key)
        want, state, want_rewards, _, _ = env.step_env(k, state, u)
        assert rewards == pytest.approx({a: float(want_rewards[a]) for a in env.agents}, rel=1e-5, abs=1e-6)
        assert not any(terminated.values()) and all(truncated.values()) == (t == env.max_steps - 1)
    assert face.agents == []


def test_a_pettingzoo_env_of_agents_of_other_sizes_is_padded_as_a_host_env():
    """mpe2's simple speaker listener (the speaker observes 3 values and acts with 3 components,
    the listener 11 and 5): observations padded with zeros to 11, actions to 5, the speaker's
    padding zero in every action executed, and the episode is the env's own under them."""
    from mpe2 import simple_speaker_listener_v4

    from matsm.envs import ExplorationPolicy
    from matsm.envs.jaxmarl import to_box
    from matsm.envs.pettingzoo import ParallelHost
    from matsm.planning.episode import host_episode
    from matsm.planning.policies import Explore

    make = lambda: simple_speaker_listener_v4.parallel_env(continuous_actions=True, max_cycles=25)  # noqa: E731
    host = ParallelHost(make())
    host.reset(seed=3)
    assert (host.spec.obs_dim, host.spec.action_dim, host.spec.action_sizes) == (11, 5, (3, 5))
    ep = host_episode(host, (Explore.of(ExplorationPolicy(), host.spec),) * 2, jax.random.PRNGKey(0), horizon=5)
    assert np.all(np.asarray(ep.actions)[:, 0, 3:] == 0) and np.all(np.asarray(ep.features)[:, 0, 3:] == 0)
    env = make()
    obs, _ = env.reset(seed=3)
    for t in range(25):
        acts = {a: np.asarray(to_box(np.asarray(ep.actions[t, i, :n]), 0.0, 1.0), np.float32)
                for i, (a, n) in enumerate(zip(env.possible_agents, (3, 5)))}
        obs, rewards, *_ = env.step(acts)
        np.testing.assert_allclose(ep.features[t + 1, 1], obs["listener_0"], rtol=1e-6)
        np.testing.assert_allclose(ep.features[t + 1, 0, :3], obs["speaker_0"], rtol=1e-6)
