"""Environment behaviour: interface, observations, rewards, starts, episode ends."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from matsm.config import to_dict
from matsm.envs import make, make_from_dict, names

PARTICLE = [n for n in names(host=False) if not n.startswith("jaxmarl:")]  # ours; JaxMARL's are its own


@pytest.mark.parametrize("name", PARTICLE)
def test_jaxmarl_log_wrapper_runs_our_envs_with_auto_reset(name):
    """JaxMARL's own wrapper drives our env under jit and vmap; episodes end and restart."""
    baselines = pytest.importorskip("jaxmarl.wrappers.baselines")
    env = baselines.LogWrapper(make(name, max_steps=7))
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    obs, state = jax.vmap(env.reset)(keys)
    step = jax.jit(jax.vmap(env.step))
    for t in range(7):
        actions = {a: jax.vmap(env.action_space(a).sample)(jax.random.split(keys[t % 3], 3)) for a in env.agents}
        obs, state, reward, dones, info = step(keys, state, actions)
        assert set(obs) == set(env.agents) and obs[env.agents[0]].shape == (3, env.obs_dim)
    assert bool(dones["__all__"].all()), "the 7th step ends the episode"
    assert int(state.env_state.step.max()) == 0, "and the state is reset"
    np.testing.assert_array_equal(info["returned_episode_lengths"][:, 0], 7)


def test_predator_prey_observations_and_rewards():
    env = make("predator_prey")
    obs, state = env.reset(jax.random.PRNGKey(3))
    pos = np.asarray(state.p_pos)
    np.testing.assert_allclose(obs["predator"], np.r_[pos[0], 0, 0, -pos[0], pos[1]], atol=1e-6)
    np.testing.assert_allclose(obs["prey"], np.r_[pos[1], 0, 0, -pos[1], pos[0]], atol=1e-6)
    _, state, reward, _, _ = env.step_env(jax.random.PRNGKey(0), state, {a: jnp.zeros(2) for a in env.agents})
    d = np.linalg.norm(pos[0] - pos[1])
    np.testing.assert_allclose([reward["predator"], reward["prey"]], [-d, d], rtol=1e-5)


def test_safe_zone_zeroes_the_predator_cost_only_inside():
    env = make("predator_prey_safe_zone")
    predator = jnp.array([-0.5, 0.5])
    inside, outside = jnp.array([0.8, -0.8]), jnp.array([0.3, -0.8])
    assert float(env.predator_cost(predator, inside)) == 0.0
    np.testing.assert_allclose(env.predator_cost(predator, outside), jnp.linalg.norm(predator - outside), rtol=1e-6)
    assert float(make("predator_prey").predator_cost(predator, inside)) > 1.0


def test_box_bumper_rewards_and_goal():
    env = make("box_bumper")
    goal = np.array(env.config.goal)
    state = env.reset(jax.random.PRNGKey(0))[1].replace(p_pos=jnp.array([goal + [0.05, 0.0], [0.7, 0.6]]))
    _, state, reward, _, info = env.step_env(jax.random.PRNGKey(0), state, {a: jnp.zeros(2) for a in env.agents})
    assert bool(info["reached"])
    assert float(reward["x"]) == -float(reward["y"]) and -0.06 < float(reward["x"]) < 0


@pytest.mark.parametrize("name", PARTICLE)
def test_random_starts_are_free_and_spread(name):
    env = make(name)
    states = jax.vmap(lambda k: env.reset(k)[1])(jax.random.split(jax.random.PRNGKey(0), 2000))
    clearance = jax.vmap(env.clearance)(states.p_pos)
    assert float(clearance.min()) > 0, "no start touches a wall or the other agent"
    pos = np.asarray(states.p_pos)
    assert np.all(np.abs(pos) < env.arena)
    assert pos[..., 0].std() > 0.4 and pos[..., 1].std() > 0.4


def test_named_starts_put_agents_on_the_right_sides_of_the_wall():
    for start, same in (("same_side", True), ("different_sides", False)):
        env = make("predator_prey_safe_zone", start=start)
        pos = jax.vmap(lambda k: env.reset(k)[1].p_pos)(jax.random.split(jax.random.PRNGKey(1), 100))
        side = np.sign(np.asarray(pos[..., 0]) - env.config.wall.center[0])
        assert np.all((side[:, 0] == side[:, 1]) == same)
        nominal = np.asarray(getattr(env.config, start))
        assert np.abs(np.asarray(pos) - nominal).max() <= env.config.start_jitter + 1e-6
        assert float(jax.vmap(env.clearance)(pos).min()) > 0


def test_box_bumper_evaluation_starts_above_the_wall():
    env = make("box_bumper", start="above_wall")
    pos = jax.vmap(lambda k: env.reset(k)[1].p_pos)(jax.random.split(jax.random.PRNGKey(1), 200))
    wall = env.config.wall
    assert float(pos[..., 1].min()) > wall.center[1] + wall.half[1]


def test_config_round_trips_through_a_dict():
    env = make("predator_prey_safe_zone", start="different_sides")
    assert make_from_dict("predator_prey_safe_zone", to_dict(env.config)).config == env.config


def test_bad_configs_are_refused_clearly():
    from matsm.config import ConfigError
    with pytest.raises(KeyError, match="unknown environment"):
        make("predator")
    with pytest.raises(ValueError, match="unknown start"):
        make("predator_prey", start="left")
    with pytest.raises(ConfigError, match="unknown field"):
        make_from_dict("box_bumper", {"gaol": [0, 0]})
    with pytest.raises(ConfigError, match="wall.half"):
        make_from_dict("box_bumper", {"wall": {"center": [0, 0], "half": [1, 2, 3]}})


def reference_step(env, key, state, actions):
    """JaxMARL's auto-reset, verbatim in effect: always reset, then select."""
    key, key_reset = jax.random.split(key)
    obs_st, st, rewards, dones, infos = env.step_env(key, state, actions)
    obs_re, st_re = env.reset(key_reset)
    pick = lambda x, y: jax.lax.select(dones["__all__"], x, y)  # noqa: E731
    return jax.tree.map(pick, obs_re, obs_st), jax.tree.map(pick, st_re, st), rewards, dones


@pytest.mark.parametrize("batching", ["single", "vmap", "nested vmap"])
def test_auto_reset_equals_jaxmarl_semantics(batching):
    """Our lazy auto-reset gives exactly what resetting at every step and selecting gives,
    with episodes out of step with each other (some end while others go on)."""
    env = make("predator_prey", max_steps=5)
    keys = jax.random.split(jax.random.PRNGKey(0), 6)
    _, state = jax.vmap(env.reset)(keys)
    state = state.replace(step=jnp.arange(6, dtype=jnp.int32) % 5)  # desynchronized episodes
    ours, ref = jax.jit(jax.vmap(env.step)), jax.jit(jax.vmap(lambda k, s, a: reference_step(env, k, s, a)))
    if batching == "single":
        ours, ref = jax.jit(env.step), jax.jit(lambda k, s, a: reference_step(env, k, s, a))
        state, keys = jax.tree.map(lambda x: x[0], state), keys[0]
    if batching == "nested vmap":
        ours = jax.jit(jax.vmap(jax.vmap(env.step)))
        ref = jax.jit(jax.vmap(jax.vmap(lambda k, s, a: reference_step(env, k, s, a))))
        state, keys = jax.tree.map(lambda x: x.reshape(2, 3, *x.shape[1:]), (state, keys))
    s_ours = s_ref = state
    resets = 0
    for t in range(12):
        k = jax.vmap(lambda k: jax.random.fold_in(k, t))(keys.reshape(-1, 2)).reshape(keys.shape)
        actions = {a: jnp.sin(t + jnp.arange(2.0)) * jnp.ones(keys.shape[:-1] + (2,)) for a in env.agents}
        o1, s_ours, r1, d1 = ours(k, s_ours, actions)[:4]
        o2, s_ref, r2, d2 = ref(k, s_ref, actions)
        for a, b in zip(jax.tree.leaves((o1, s_ours, r1, d1)), jax.tree.leaves((o2, s_ref, r2, d2))):
            np.testing.assert_array_equal(a, b)
        resets += int(jnp.sum(d1["__all__"]))
    assert resets >= 2


def reference_starts(env, n, above_wall, seed=0):
    """The start distribution by its definition, with naive rejection: both agents uniform in
    the arena (minus their radius), each centre outside the wall grown by its radius along
    both axes, the agents not touching; a draw failing any of these is thrown away."""
    rng = np.random.default_rng(seed)
    size = np.array([c.size for c in env.scene.circles])
    wall = env.config.wall
    out = np.zeros((0, 2, 2))
    while len(out) < n:
        p = rng.uniform(-1, 1, (4 * n, 2, 2)) * (env.arena - size[:, None])
        ok = np.all(np.any(np.abs(p - wall.center) > np.array(wall.half) + size[:, None], -1), -1)
        ok &= np.linalg.norm(p[:, 0] - p[:, 1], axis=-1) > size.sum()
        if above_wall:
            ok &= np.all(p[..., 1] >= wall.center[1] + wall.half[1] + size, -1)
        out = np.concatenate([out, p[ok]])
    return out[:n]


@pytest.mark.parametrize(("name", "start"), [("predator_prey", "random"), ("box_bumper", "random"),
                                             ("box_bumper", "above_wall")])
def test_random_starts_follow_their_definition(name, start):
    """Cell frequencies on a 4 x 4 grid, each agent, against naive rejection sampling."""
    env = make(name, start=start)
    n = 100_000
    pos = np.asarray(jax.vmap(env.initial_positions)(jax.random.split(jax.random.PRNGKey(7), n)))
    ref = reference_starts(env, n, start == "above_wall")
    cells = lambda p: np.clip(((p + env.arena) / (2 * env.arena) * 4).astype(int), 0, 3) @ [4, 1]  # noqa: E731
    for agent in range(2):
        observed = np.bincount(cells(pos[:, agent]), minlength=16) / n
        expected = np.bincount(cells(ref[:, agent]), minlength=16) / n
        np.testing.assert_allclose(observed, expected, atol=0.005)


def test_gradients_flow_through_step_as_through_the_reference():
    env = make("predator_prey")
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 3))[1]
    key = jax.random.PRNGKey(1)

    def value(step, s, a):
        obs, st, reward = step(key, s, {"predator": a, "prey": -a})[:3]
        return reward["predator"] + jnp.sum(st.p_pos ** 2) + jnp.sum(obs["prey"])
    ours = jax.vmap(jax.grad(lambda s, a: value(env.step, s, a), argnums=1), in_axes=(0, None))
    ref = jax.vmap(jax.grad(lambda s, a: value(lambda *x: reference_step(env, *x), s, a), argnums=1),
                   in_axes=(0, None))
    a = jnp.array([0.3, -0.7])
    np.testing.assert_allclose(ours(states, a), ref(states, a), rtol=1e-6)
    assert float(jnp.abs(ours(states, a)).sum()) > 0
