"""N agents and any action size: the planner's objectives for teams, its plans against the
others' joint samples, the models on U-D actions, and MPC on JaxMARL's simple spread."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from matsm.planning import PlannerConfig
from matsm.planning.mpc import Planner, shared, zero_sum


def test_objectives_insert_the_planner_among_the_others_and_sign_by_team():
    """cost(f0, f1, f2) sees every agent in agent order whoever plans; the first team's
    agents minimise it, the others its negation, and under shared every agent."""
    def cost(f0, f1, f2):
        return f0[:, 0] + 10 * f1[:, 0] + 100 * f2[:, 0]
    f = [jnp.full((2, 1), float(a + 1)) for a in range(3)]  # agent a's features: a + 1
    total = float(jnp.sum(cost(*f)))
    for agent in range(3):
        rest = tuple(f[b] for b in range(3) if b != agent)
        assert float(zero_sum(cost, agent, team=(0, 1))(f[agent], rest)) == (total if agent < 2 else -total)
        assert float(shared(cost, agent)(f[agent], rest)) == total


@dataclasses.dataclass(frozen=True)
class Walker:
    """A toy kind of independent dynamics: each segment's latent (2-D) moves the agent by it;
    a step is [position (2), action (2)], the action the latent."""

    horizon: int = 1
    action_dim: int = 2
    both_agents = False

    def plan_shape(self, segments, replan):
        return (segments, 2)

    def rollout(self, params, past, z, agent=0):
        pos = past[-1, :2] + jnp.cumsum(z, 0)
        return jnp.concatenate([pos, z], -1)


def test_each_of_three_agents_plans_against_the_others_joint_samples():
    """Agent 1 of three is scored by its distance to a goal, the others by nothing: its plan
    reaches the goal, the trajectories it was chosen against are the two others' (A - 1 of
    them, from their own pasts), and the loss matrix is N x m."""
    goal = jnp.array([1.0, -0.5])

    def cost(f0, f1, f2):
        return jnp.sum(jnp.square(f1[:, :2] - goal), -1)
    cfg = PlannerConfig(restarts=3, opponent_samples=4, segments=2, iterations=300, learning_rate=0.05)
    planner = Planner(Walker(), {}, cost, cfg, objective="shared")
    past = jnp.stack([jnp.zeros((1, 4)), jnp.ones((1, 4)), 2 * jnp.ones((1, 4))], 1)  # [H, A, C]: agent a at a
    p = jax.jit(planner.plan, static_argnums=2)(jax.random.PRNGKey(0), None, 1, past)
    np.testing.assert_allclose(p.x[-1, :2], goal, atol=1e-3)
    assert [y.shape for y in p.y] == [(2, 4), (2, 4)] and p.losses.shape == (3, 4)
    np.testing.assert_allclose(p.y[0][0, :2] - p.y[0][0, 2:], 0.0, atol=1e-6)  # agent 0 starts from 0
    np.testing.assert_allclose(p.y[1][0, :2] - p.y[1][0, 2:], 2.0, atol=1e-6)  # agent 2 from 2


def test_models_take_any_action_size():
    """The TSM (with the "steps" dynamics, and with delta outputs) and the single-step model
    on 5-D actions: a finite loss, decoded segments of F + 5 channels, the dynamics' actions
    clipped to [-1, 1], and with delta the past's last state as the zero output's."""
    from matsm.models.kinds import SingleStepModel, TSMModel
    from matsm.models.single_step import SingleStepConfig
    from matsm.models.tsm import TSM, TSMConfig

    h, f, u = 5, 10, 5
    batch = jax.random.normal(jax.random.PRNGKey(0), (4, h, f + u))
    z = 3 * jax.random.normal(jax.random.PRNGKey(3), (2, 3))
    for extra in ({"dynamics": "steps"}, {"delta": True}):
        cfg = TSMConfig(horizon=h, latent=3, encoder_channels=(8, 8), decoder_channels=(8, 8, 8), **extra)
        model = TSMModel(cfg, f + u, (2, 3), u)
        params = model.init(jax.random.PRNGKey(1), batch, batch)
        assert np.isfinite(float(model.loss(params, batch, batch, jax.random.PRNGKey(2))[0]))
        out = model.rollout(params, batch[0], z)
        assert out.shape == (2 * h, f + u) and model.plan_shape(2, h) == (2, 3)
        if "dynamics" in extra:
            assert float(jnp.abs(out[:, f:]).max()) <= 1.0
    zero = jax.tree.map(jnp.zeros_like, params)  # delta: every output zero, so the states stay the last past's
    pred = model.module.apply(zero, batch[:1], z[:1], method=TSM.decode)
    np.testing.assert_array_equal(pred[0, :, :f], jnp.broadcast_to(batch[0, -1, :f], (h, f)))
    np.testing.assert_array_equal(pred[0, :, f:], 0.0)
    ss = SingleStepModel(SingleStepConfig(hidden=(8, 8)), f + u, (2, 3), u)
    ss_params = ss.init(jax.random.PRNGKey(4), batch[:, :1], batch[:, :1])
    assert ss.plan_shape(2, h) == (2 * h, u)
    path = ss.rollout(ss_params, batch[0], jnp.zeros((2 * h, u)))
    assert path.shape == (2 * h, f + u) and np.all(np.asarray(path[:, f:]) == 0.0)


def test_the_conditional_model_chains_three_agents_and_the_joint_model_refuses_them():
    """On simple spread (3 agents, 5-D actions) the conditional model is the chain rule: agent
    i's TSM reads agents 0 .. i - 1's steps, so a rollout's agent a depends on the latents of
    agents 0 .. a and on no later one's (exact Jacobians); ``actions`` decodes what the
    rollout's first segment does; each agent plans on it against the other two's samples."""
    from matsm.data import Segments, collect
    from matsm.envs import spec_of
    from matsm.models.config import RunConfig
    from matsm.models.kinds import ConditionalTSM, build
    from matsm.models.tsm import TSMConfig

    pytest.importorskip("jaxmarl")
    env = "jaxmarl:MPE_simple_spread_v3"
    spec = spec_of(env)
    assert (spec.num_agents, spec.action_dim, spec.model_features) == (3, 5, 10)
    with pytest.raises(ValueError, match="the joint model is of 2 agents; this env has 3"):
        build(RunConfig(model="joint"), spec)
    assert build(RunConfig(model="tsm"), spec).action_dim == 5
    cfg = TSMConfig(horizon=4, latent=2, encoder_channels=(8, 8), decoder_channels=(8, 8, 8), unroll=False)
    model = build(RunConfig(model="conditional", tsm=cfg), spec)
    assert isinstance(model, ConditionalTSM) and model.action_dim == 5
    seg = Segments(collect(env, 3, 12, seed=0, progress=False), cfg.horizon, joint=True)
    past, future = seg.batch(jnp.arange(4))
    assert past.shape == (4, 4, 3, 15)
    params = model.init(jax.random.PRNGKey(0), past, future)
    loss, terms = model.loss(params, past, future, jax.random.PRNGKey(1))
    assert set(terms) == {f"{t}_{a}" for t in ("recon", "kl") for a in ("x", "y", "y2")} and np.isfinite(float(loss))
    first = lambda p: p["params"]["decoder"]["Gated_0"]["CausalConv_0"]["Dense_0"]["kernel"].shape[0]  # noqa: E731
    assert [first(params[a]) // (cfg.kernel * 15) for a in ("x", "y", "y2")] == [1, 2, 3]

    z = [jax.random.normal(jax.random.PRNGKey(2 + a), (2, 2)) for a in range(3)]
    jac = jax.jit(jax.jacobian(lambda *z: model.rollout(params, past[0], *z), argnums=(0, 1, 2)))(*z)
    for a in range(3):  # jac[b]: d rollout / d z_b, [T, A, C, k, l]
        for b in range(3):
            moved = float(jnp.abs(jac[b][:, a]).sum())
            assert (moved > 0) == (b <= a), (a, b, moved)
    one = dataclasses.replace(model, offset=())  # pasts in their own frames: rollout and actions alike
    traj = one.rollout(params, past[0], *(z_a[:1] for z_a in z))
    acts = one.actions(params, past[:1], jnp.concatenate([z_a[:1] for z_a in z], -1))
    for a in range(3):
        np.testing.assert_allclose(acts[a][0], traj[:, a, -5:], rtol=1e-5, atol=1e-6)

    planner = Planner(model, params, lambda f0, f1, f2: jnp.sum(jnp.square(f0[:, :2] - f2[:, :2]), -1),
                      PlannerConfig(restarts=2, opponent_samples=3, segments=2, iterations=2), objective="shared")
    p = jax.jit(planner.plan, static_argnums=2)(jax.random.PRNGKey(9), None, 2, past[0])
    assert p.x.shape == (8, 15) and [y.shape for y in p.y] == [(8, 15), (8, 15)] and p.losses.shape == (2, 3)


def test_simple_spread_plans_score_the_envs_own_rewards_and_beat_exploration(tmp_path):
    """`matsm evaluate` on simple spread, every agent planning on a single-step model trained
    for seconds: the planners cover the landmarks far better than the exploration policy on
    the same starts and keys, and the returns scored are JaxMARL's own rewards for the
    executed actions (replayed through the raw env, mapped into its box)."""
    pytest.importorskip("jaxmarl")
    from pathlib import Path

    from matsm.config import load_toml
    from matsm.envs.jaxmarl import to_box
    from matsm.experiments import evaluate, stats
    from matsm.planning.episode import play

    (tmp_path / "ss.toml").write_text(f'base = "{Path("configs/small_spread_single_step.toml").absolute()}"\n'
                                      f'out = "{tmp_path / "ss"}"\n[data]\nepisodes = 300\n'
                                      f'[train]\nepochs = 3\ncheckpoint_every = 3\n')
    cfg = dataclasses.replace(load_toml(evaluate.EvaluateConfig, "configs/evaluate_spread_small.toml"),
                              out=str(tmp_path / "eval"), ours=str(tmp_path / "ss.toml"), single_step="", maddpg="",
                              rollouts=6, warmup=False,
                              planner=PlannerConfig(restarts=3, opponent_samples=2, segments=2, iterations=8,
                                                    aggregate="best"))
    with pytest.raises(ValueError, match="ours is a single-step model: set horizon"):
        evaluate.run(cfg, progress=False)
    assert not (tmp_path / "ss").exists()  # refused before training
    cfg = dataclasses.replace(cfg, horizon=5)
    result = evaluate.run(cfg, progress=False)
    d = result["ours_minus"]["random"]
    assert d.diff > 5.0 and d.diff_ci[0] > 0, d  # measured: +13.7 [+11.6, +16.3]
    # the ceiling over raw actions, planned on the env's own step, beats exploring on the same starts
    ceiling = stats.paired(result["cells"]["oracle_actions"].values, result["cells"]["random"].values)
    assert ceiling.diff > 5.0 and ceiling.diff_ci[0] > 0, ceiling
    assert "oracle_prior" not in result["cells"]  # ours is single step: no latents to decode
    assert {p.name for p in evaluate.write(result, cfg.out)} == {"evaluate.json", "evaluate.md", "evaluate.csv"}

    with pytest.raises(ValueError, match="trains on predator_prey, ours on jaxmarl:MPE_simple_spread_v3"):
        evaluate.policies(dataclasses.replace(cfg, maddpg="configs/maddpg_predator_prey.toml"), progress=False)
    env, columns, _ = evaluate.policies(cfg, progress=False)
    k_start, k_run = jax.random.split(jax.random.PRNGKey(cfg.seed))
    states = jax.vmap(lambda k: env.reset(k)[1])(jax.random.split(k_start, cfg.rollouts))
    keys = jax.random.split(k_run, cfg.rollouts)
    ep = play(env, (columns["ours"],) * 3, keys, states, horizon=5, rewards=True)  # evaluate's program
    raw = env.env  # JaxMARL's own
    step = jax.jit(raw.step_env)
    for r in (0, 5):
        state, total = jax.tree.map(lambda x: x[r], states), 0.0
        for t in range(env.max_steps):
            act = {a: to_box(ep.actions[r, t, i], 0.0, 1.0) for i, a in enumerate(raw.agents)}
            _, state, rewards, _, _ = step(jax.random.PRNGKey(0), state, act)
            total += np.mean([float(rewards[a]) for a in raw.agents])
        assert total == pytest.approx(result["cells"]["ours"].values[r], rel=1e-4)


def test_maddpg_trains_on_simple_tag_through_the_wrapper_and_its_replay_is_a_dataset(tmp_path):
    """MADDPG steps JaxMARL's simple tag through the registry's wrapper: 4 agents of two teams,
    the prey's 14 observed values padded to the predators' 16, actions in [-1, 1] mapped into
    MPE's [0, 1]; its replay is a dataset of the registry's spec, and its actors play as a
    policy of the planners' episodes."""
    pytest.importorskip("jaxmarl")
    from matsm.baselines.maddpg import Actor, MADDPGConfig
    from matsm.baselines.maddpg_run import MADDPGRunConfig, load_policy, train
    from matsm.baselines.replay import replay_dataset
    from matsm.envs import make, spec_of
    from matsm.planning.episode import play

    cfg = MADDPGRunConfig(out=str(tmp_path / "tag"), env="jaxmarl:MPE_simple_tag_v3", max_steps=25, steps=1000,
                          scenes=4, checkpoint_every=500, log_every=500, named=(500,), names=("half",),
                          maddpg=MADDPGConfig(batch_size=32, updates=4, buffer=1000, learning_starts=200))
    run = train(cfg, progress=False)
    data = replay_dataset(run, "half")
    assert data.spec == spec_of("jaxmarl:MPE_simple_tag_v3", max_steps=25)
    assert (data.spec.num_agents, data.spec.obs_dim, data.spec.action_dim) == (4, 16, 5)
    assert int(data.lengths.sum()) == 500 and np.abs(data.actions).max() <= 1
    prey = data.grid().obs[..., 3, 14:]  # the prey's padding
    assert not prey.any()
    env = make("jaxmarl:MPE_simple_tag_v3")
    actor = Actor(*load_policy(run))
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    states = jax.vmap(lambda k: env.reset(k)[1])(keys)
    ep = play(env, (actor,) * 4, keys, states, horizon=5, rewards=True)
    assert ep.rewards.shape == (2, 25, 4)
    step = jax.jit(env.step_env)  # MPE's step is deterministic: any key replays it
    for i in range(2):
        state = jax.tree.map(lambda x: x[i], states)  # noqa: B023
        for t in range(25):
            _, state, r, _, _ = step(jax.random.PRNGKey(t), state, dict(zip(env.agents, ep.actions[i, t])))
            np.testing.assert_allclose([r[a] for a in env.agents], ep.rewards[i, t], rtol=1e-5, atol=1e-6)


def test_the_add_your_environment_page_registers_simple_spreads_entry():
    """The docs page's example runs, and its cost is the registry's simple spread cost."""
    import re
    from pathlib import Path

    from matsm.envs import registry
    from matsm.envs.jaxmarl import SpreadCost

    pytest.importorskip("jaxmarl")
    page = (Path(__file__).parents[1] / "docs" / "add_your_environment.md").read_text()
    code = re.findall(r"```python\n(.*?)```", page, re.S)[0]
    assert len(code.splitlines()) <= 40
    registry.REGISTRY.pop("my_spread", None)
    scope = {}
    exec(code, scope)
    try:
        mine, ours = registry.entry("my_spread"), registry.entry("jaxmarl:MPE_simple_spread_v3")
        assert mine.config() == ours.config() and mine.teams == ours.teams
        f = [jax.random.normal(jax.random.PRNGKey(a), (7, 10)) * 0.3 for a in range(3)]
        np.testing.assert_allclose(mine.cost(None)(*f), SpreadCost()(*f), rtol=1e-6)
    finally:
        registry.REGISTRY.pop("my_spread")
