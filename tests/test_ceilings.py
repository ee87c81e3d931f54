"""The ceilings of any JAX env (``matsm.planning.oracle.EnvPhysics``) against the env itself,
JaxMARL's MPE step made differentiable against JaxMARL's own, and the gap's decomposition
against the committed Table 1's own statistics."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from matsm.experiments import gap, stats
from matsm.planning import PlannerConfig
from matsm.planning.mpc import Planner
from matsm.planning.oracle import EnvPhysics

TAG = "jaxmarl:MPE_simple_tag_v3"


def tag():
    pytest.importorskip("jaxmarl")
    from matsm.envs import make

    return make(TAG)


def random_actions(key, steps, env):
    return jax.random.uniform(key, (steps, env.num_agents, env.spec.action_dim), minval=-0.95, maxval=0.95)


def test_raw_action_rollouts_are_the_envs_own_steps():
    """From the env's state, the oracle's features are the env's observations step by step,
    with the actions it was given (through tanh), contacts and obstacles included."""
    env = tag()
    _, state = env.reset(jax.random.PRNGKey(0))
    actions = random_actions(jax.random.PRNGKey(1), 10, env)
    f = env.spec.model_features
    out = EnvPhysics(env, steps=5).rollout({}, jnp.zeros((5, 4, f + 5)), *jnp.arctanh(actions).swapaxes(0, 1),
                                           state=state)
    for t in range(10):
        obs = env.get_obs(state)
        np.testing.assert_allclose(out[t, :, :f], np.stack([obs[a][:f] for a in env.agents]), atol=1e-5)
        _, state, *_ = env.step_env(jax.random.PRNGKey(0), state, dict(zip(env.agents, actions[t])))
    np.testing.assert_allclose(out[..., f:], actions, atol=1e-5)


def test_the_mpe_step_keeps_jaxmarls_values_and_gets_the_finite_difference_gradient():
    """The face's MPE step equals JaxMARL's own bit for bit over an episode, and its gradient
    is finite and matches central differences, where JaxMARL's is NaN (landmarks at rest)."""
    env = tag()
    import jaxmarl

    from matsm.envs.jaxmarl import to_box

    raw = jaxmarl.make("MPE_simple_tag_v3", max_steps=25, action_type="Continuous")
    _, state = env.reset(jax.random.PRNGKey(3))
    actions = random_actions(jax.random.PRNGKey(4), 25, env)

    def final(step, u):  # the agents' positions after actions u [T, A, U] in the env's box
        def body(s, u_t):
            boxed = {a: to_box(u_t[i], 0.0, 1.0) for i, a in enumerate(env.agents)}
            return step(jax.random.PRNGKey(0), s, boxed)[1], None
        return jax.lax.scan(body, state, u)[0]

    ours, theirs = final(env.env.step_env, actions), final(raw.step_env, actions)
    for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(theirs)):
        np.testing.assert_array_equal(a, b)

    def score(step):
        return lambda u: jnp.sum(final(step, u).p_pos[:4] * jnp.array([1.0, -0.5]))
    assert np.isnan(np.asarray(jax.grad(score(raw.step_env))(actions))).any()
    g = jax.grad(score(env.env.step_env))(actions)
    assert np.isfinite(np.asarray(g)).all()
    f = jax.jit(score(env.env.step_env))
    for t, a, i in ((0, 0, 1), (10, 3, 2), (20, 1, 4)):
        e = jnp.zeros_like(actions).at[t, a, i].set(1e-2)
        fd = (f(actions + e) - f(actions - e)) / 2e-2
        assert float(g[t, a, i]) == pytest.approx(float(fd), rel=0.05, abs=1e-3)


def tiny_tsm(env, h=5):
    """A TSM of the env with the dynamics decoder and random weights, a real past [H, A, C] of
    random actions from a reset, and the env's state after it."""
    from matsm.models.kinds import TSMModel
    from matsm.models.tsm import TSMConfig

    f, u = env.spec.model_features, env.spec.action_dim
    model = TSMModel(TSMConfig(horizon=h, latent=3, encoder_channels=(8, 8), decoder_channels=(8, 8),
                               decoder_dilations=(1, 3), dynamics="steps"), f + u, env.spec.offset_features, u)
    window = jax.random.normal(jax.random.PRNGKey(5), (1, h, f + u))
    params = model.init(jax.random.PRNGKey(6), window, window)
    _, state = env.reset(jax.random.PRNGKey(7))
    warm = random_actions(jax.random.PRNGKey(8), h, env)
    rows = []
    for t in range(h):
        obs = env.get_obs(state)
        rows.append(jnp.concatenate([jnp.stack([obs[a][:f] for a in env.agents]), warm[t]], -1))
        _, state, *_ = env.step_env(jax.random.PRNGKey(0), state, dict(zip(env.agents, warm[t])))
    return model, params, jnp.stack(rows), state


def test_an_action_residual_moves_the_executed_actions_and_the_states_follow_them():
    """With ``action_residual`` s the plan's actions are clip(decoded + s r) for its residual
    variables r, on the ceiling (whose states are the env's for them) and on the TSM (whose
    states are its dynamics network's for them); a model whose states ignore actions is refused."""
    from matsm.envs.jaxmarl import TagCost
    from matsm.models import tsm

    env = tag()
    f, u, h = env.spec.model_features, env.spec.action_dim, 5
    model, params, past, state = tiny_tsm(env)
    cfg = PlannerConfig(segments=2, action_residual=0.5)
    z = jax.random.normal(jax.random.PRNGKey(10), (4, 2, 3 + h * u))  # every agent's variables
    frame = past - tsm.offset_frame(past[0], model.offset)
    decoded = [model.module.apply(params, frame[None, :, a], z[a, :1, :3], method=tsm.TSM.decode_actions)[0]
               for a in range(4)]
    wanted = jnp.clip(jnp.stack(decoded, 1) + 0.5 * z[:, 0, 3:].reshape(4, h, u).swapaxes(0, 1), -1.0, 1.0)

    ceiling = Planner(EnvPhysics(env, model), params, TagCost(), cfg)
    x = ceiling.rollout(past, *z, state=state)
    np.testing.assert_allclose(x[:h, :, f:], wanted, atol=1e-6)
    replay = EnvPhysics(env, steps=h).rollout({}, past, *jnp.arctanh(jnp.clip(wanted, -0.999999, 0.999999))
                                               .swapaxes(0, 1), state=state)
    np.testing.assert_allclose(x[:h, :, :f], replay[:, :, :f], atol=1e-4)

    ours = Planner(model, params, TagCost(), cfg)
    y = ours.rollout(past[:, 2], z[2], agent=2)
    np.testing.assert_allclose(y[:h, f:], wanted[:, 2], atol=1e-6)
    states = model.module.apply(params, frame[None, :, 2], wanted[None, :, 2], method=lambda m, p, a: m.dynamics(p, a))
    np.testing.assert_allclose(y[:h, :f] - tsm.offset_frame(past[0, 2], model.offset)[:f], states[0], atol=1e-5)
    assert np.abs(np.asarray(y[:h, :f] - Planner(model, params, TagCost(), PlannerConfig(segments=2)).rollout(
        past[:, 2], z[2, :, :3], agent=2)[:h, :f])).max() > 1e-3, "the residual moved the states"
    with pytest.raises(ValueError, match="action_residual needs a model whose states follow"):
        Planner(EnvPhysics(env, steps=h), {}, TagCost(), cfg)


def test_an_oracle_prior_plan_executes_the_actions_its_latents_decode():
    """Over a TSM's latents the actions the planner executes are the TSM's decoded actions for
    the chosen latent, from the agent's past in its own frame; and the planned states are the
    env's own for them."""
    from matsm.envs.jaxmarl import TagCost
    from matsm.models import tsm

    env = tag()
    f, u, h = env.spec.model_features, env.spec.action_dim, 5
    model, params, past, state = tiny_tsm(env)
    planner = Planner(EnvPhysics(env, model), params, TagCost(), PlannerConfig(restarts=3, opponent_samples=2,
                                                                                segments=2, iterations=3))
    actions, z, (x, _) = planner.act(jax.random.PRNGKey(9), None, 1, past, state)
    frame = past[:, 1] - tsm.offset_frame(past[0, 1], model.offset)
    decoded = model.module.apply(params, frame[None], z[:1], method=tsm.TSM.decode_actions)[0]
    np.testing.assert_allclose(actions, decoded, atol=1e-6)
    assert actions.shape == (h, u) and float(jnp.max(jnp.abs(actions))) > 0.01
    np.testing.assert_allclose(x[:h, f:], decoded, atol=1e-6)
    obs = env.get_obs(state)
    np.testing.assert_allclose(x[0, :f], obs[env.agents[1]][:f], atol=1e-6)  # step 0: the true state


def test_the_terms_add_up_and_match_table_1s_own_comparisons():
    """Pair by pair ours_vs_single_step = latent_space + our_model - single_step_model, and on the
    committed Table 1 (lower is better) our_model is its ours - oracle_prior, as table1 scored it."""
    rng = np.random.default_rng(0)
    values = {c: rng.normal(size=30).tolist() for c in ("ours", "single_step", "oracle_actions", "oracle_prior")}
    for higher in (True, False):
        t = gap.decompose(values, higher)
        assert t["ours_vs_single_step"].diff == pytest.approx(
            t["latent_space"].diff + t["our_model"].diff - t["single_step_model"].diff, abs=1e-12)
    lower = [v - 1.0 + 0.1 * e for v, e in zip(values["oracle_prior"], rng.normal(size=30))]
    worse = dict(values, ours=lower)  # about one lower everywhere
    assert gap.decompose(worse, True)["our_model"].diff == pytest.approx(1.0, abs=0.1)
    assert gap.decompose(worse, False)["our_model"].diff == pytest.approx(-1.0, abs=0.1)

    path = "docs/results/table1_medium_planner/table1.json"
    committed = json.loads(Path(path).read_text())["comparisons"]["planner"]
    domains = gap.page([path])["domains"]
    for d, row in zip(domains, ("same_side", "different_sides")):
        mine, theirs = d["terms"]["our_model"], committed[row]["oracle_prior"]
        assert isinstance(mine, stats.Paired) and mine.n == theirs["n"] == 100
        assert mine.diff == pytest.approx(theirs["diff"], rel=1e-9)
        assert mine.p_t == pytest.approx(theirs["p_t"], rel=1e-6)


def test_two_runs_compare_column_by_column_only_on_the_same_starts_and_keys():
    """versus pairs two evaluate runs episode by episode: a column's gain is the second run's
    values minus the first's, ours of the second against the first's single step; runs of
    another seed, or whose warm-ups explore differently, are refused (their episodes are not
    the same)."""
    rng = np.random.default_rng(1)

    def run(seed, **columns):
        cfg = {"seed": seed, "rollouts": 20, "warmup": True, "opponent": "same"}
        return {"env": "e", "config": cfg, "ours_minus": {}, "cells": {c: {"values": v} for c, v in columns.items()}}
    ours, ss = rng.normal(size=20), rng.normal(size=20)
    base = run(1, ours=ours.tolist(), single_step=ss.tolist())
    other = run(1, ours=(ours + 2 + 0.1 * rng.normal(size=20)).tolist())
    d = gap.versus(base, other, "x")["terms"]
    assert set(d) == {"ours", "ours_vs_single_step"}
    assert d["ours"].diff == pytest.approx(2.0, abs=0.1) and d["ours"].n == 20
    assert d["ours_vs_single_step"].diff == pytest.approx(float(np.mean(ours + 2 - ss)), abs=0.1)
    with pytest.raises(ValueError, match="not paired"):
        gap.versus(base, run(2, ours=ours.tolist()), "x")
    corners = {**run(1, ours=ours.tolist()), "explore": {"directions": "corners"}}  # a recipe of other data
    with pytest.raises(ValueError, match="warm-ups explore differently"):
        gap.versus({**base, "explore": {"directions": "sphere"}}, corners, "x")
