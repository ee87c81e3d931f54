"""Algorithm 1 on problems whose answers are known."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from matsm.planning import PlannerConfig, aggregate, latent, plan, plan_joint

L = 2  # latent size of the toys: a latent is a 2-D velocity for one segment


def path(z):
    """A toy 'model': each segment's latent moves the agent by z; [k, 2] -> positions [k, 2]."""
    return jnp.cumsum(z, 0)


def chase_cost(x, y):
    """The controlled agent wants to end near the other's end point."""
    return jnp.sum(jnp.square(x[-1] - y[-1]))


def test_optimisation_reaches_the_goal_and_beats_no_optimisation():
    goal = jnp.array([2.0, -1.0])
    cfg = PlannerConfig(restarts=4, opponent_samples=1, segments=3, iterations=200, aggregate="mean")
    opponent = lambda z: jnp.broadcast_to(goal, (3, 2))  # noqa: E731  (y stands still at the goal)
    p = jax.jit(lambda k: plan(cfg, path, opponent, chase_cost, (3, L), k))(jax.random.PRNGKey(0))
    assert float(chase_cost(p.x, p.y)) < 1e-3
    lazy = plan(dataclasses.replace(cfg, iterations=0), path, opponent, chase_cost, (3, L), jax.random.PRNGKey(0))
    assert float(chase_cost(lazy.x, lazy.y)) > 0.1


def test_cem_reaches_the_goal_where_the_cost_has_no_gradient():
    """CEM samples instead of differentiating: on a cost that is flat almost everywhere (the
    distance to the goal rounded down to 0.1, gradient 0) it still reaches the goal, where
    Adam stays at its start; its worst-case selection is Algorithm 1's."""
    goal = jnp.array([4.0, -3.0])
    opponent = lambda z: jnp.broadcast_to(goal, (3, 2))  # noqa: E731

    def stepped(x, y):
        return jnp.floor(10 * jnp.sqrt(chase_cost(x, y))) / 10
    cfg = PlannerConfig(restarts=64, opponent_samples=1, segments=3, iterations=15, aggregate="mean",
                        optimizer="cem", elites=8)
    p = jax.jit(lambda k: plan(cfg, path, opponent, stepped, (3, L), k))(jax.random.PRNGKey(0))
    assert float(jnp.linalg.norm(p.x[-1] - goal)) < 0.1
    start = plan(dataclasses.replace(cfg, iterations=0), path, opponent, stepped, (3, L), jax.random.PRNGKey(0))
    adam = plan(dataclasses.replace(cfg, optimizer="adam"), path, opponent, stepped, (3, L), jax.random.PRNGKey(0))
    np.testing.assert_array_equal(adam.z_x, start.z_x)
    assert float(stepped(start.x, start.y)) > 0.3

    worst = PlannerConfig(restarts=16, opponent_samples=5, segments=2, iterations=4, optimizer="cem")
    q = plan(worst, path, path, chase_cost, (2, L), jax.random.PRNGKey(3))
    losses = np.asarray(q.losses)
    assert int(q.i) == int(np.argmin(losses.max(1))) and int(q.j) == int(np.argmax(losses[q.i]))
    with pytest.raises(ValueError, match="unknown optimizer 'sgd'"):
        PlannerConfig(optimizer="sgd")
    with pytest.raises(ValueError, match="elites must be between 0 and restarts"):
        PlannerConfig(restarts=4, elites=5)


@pytest.mark.parametrize("mode", ["worst", "best"])
def test_selection_is_max_min_or_min_min(mode):
    cfg = PlannerConfig(restarts=6, opponent_samples=5, segments=2, iterations=5, aggregate=mode)
    p = plan(cfg, path, path, chase_cost, (2, L), jax.random.PRNGKey(3))
    losses = np.asarray(p.losses)
    row = losses.max(1) if mode == "worst" else losses.min(1)
    assert int(p.i) == int(np.argmin(row))
    assert int(p.j) == (int(np.argmax(losses[p.i])) if mode == "worst" else int(np.argmin(losses[p.i])))
    np.testing.assert_allclose(chase_cost(p.x, p.y), losses[p.i, p.j], rtol=1e-5)


def test_worst_case_planning_hedges_against_every_opponent():
    """y may end at (+1, 0) or (-1, 0): against the worst case x's best end is the middle,
    while the cooperative planner goes to one of them."""
    ends = jnp.array([[1.0, 0.0], [-1.0, 0.0]])
    opponent = lambda z: jnp.broadcast_to(jnp.where(z[0, 0] > 0, ends[0], ends[1]), (2, 2))  # noqa: E731
    base = PlannerConfig(restarts=8, opponent_samples=16, segments=2, iterations=300, learning_rate=0.05)
    worst = plan(base, path, opponent, chase_cost, (2, L), jax.random.PRNGKey(1))
    np.testing.assert_allclose(worst.x[-1], [0.0, 0.0], atol=0.05)
    best = plan(dataclasses.replace(base, aggregate="best"), path, opponent, chase_cost, (2, L), jax.random.PRNGKey(1))
    assert float(jnp.min(jnp.linalg.norm(best.x[-1] - ends, axis=-1))) < 0.05


def test_prior_weight_pulls_the_plan_to_the_map_point():
    """Cost ||x_end - g||^2 with x_end = sum of the latents, plus lambda 0.5 ||z||^2: the
    optimum puts every segment's latent at g / (k + lambda / 2)."""
    goal, k, lam = jnp.array([2.0, -1.0]), 2, 1.0
    cfg = PlannerConfig(restarts=3, opponent_samples=1, segments=k, iterations=2000, learning_rate=0.02,
                        aggregate="mean", prior_weight=lam)
    opponent = lambda z: jnp.broadcast_to(goal, (k, 2))  # noqa: E731
    p = plan(cfg, path, opponent, chase_cost, (k, L), jax.random.PRNGKey(0))
    np.testing.assert_allclose(p.z_x, np.broadcast_to(goal / (k + lam / 2), (k, 2)), atol=2e-3)


def test_soft_worst_lies_between_the_mean_and_the_worst():
    losses = jnp.array([[0.0, 1.0, 5.0], [2.0, 2.0, 2.0]])
    mean, worst = (aggregate(PlannerConfig(aggregate=a), losses) for a in ("mean", "worst"))
    for t in (0.1, 1.0, 10.0):
        soft = aggregate(PlannerConfig(aggregate="soft_worst", temperature=t), losses)
        assert np.all(mean - 1e-6 <= soft) and np.all(soft <= worst + 1e-6)
    np.testing.assert_allclose(aggregate(PlannerConfig(aggregate="soft_worst", temperature=0.01), losses), worst,
                               atol=0.05)


def test_the_opponent_is_rolled_out_once_per_sample():
    calls = []

    def counting(z):
        calls.append(1)
        return path(z)
    cfg = PlannerConfig(restarts=3, opponent_samples=4, segments=2, iterations=7)
    jax.make_jaxpr(lambda k: plan(cfg, path, counting, chase_cost, (2, L), k))(jax.random.PRNGKey(0))
    assert len(calls) == 1, "traced once, under vmap over its samples, outside the optimisation loop"


def test_joint_planning_decodes_every_pair_together():
    """With a separable joint rollout the joint planner finds the independent planner's plan;
    with a coupled one (y ends where x ends, pushed by its latent) the chosen pair's
    trajectories are the rollout of the chosen latents, and worst-case selection holds."""
    cfg = PlannerConfig(restarts=4, opponent_samples=3, segments=2, iterations=20)
    key = jax.random.PRNGKey(4)
    independent = plan(cfg, path, path, chase_cost, (2, L), key)
    joint = plan_joint(cfg, lambda a, b: (path(a), path(b)), chase_cost, (2, L), key)
    for field in ("z_x", "x", "y", "losses", "i", "j"):
        np.testing.assert_allclose(getattr(joint, field), getattr(independent, field), rtol=1e-5, atol=1e-6)

    def coupled(a, b):
        return path(a), path(a) + jnp.tanh(path(b))
    p = plan_joint(cfg, coupled, chase_cost, (2, L), key)
    z_y = jax.random.normal(jax.random.split(key)[1], (cfg.opponent_samples, 2, L))
    x, y = coupled(p.z_x, z_y[p.j])
    np.testing.assert_allclose(p.x, x, rtol=1e-5)
    np.testing.assert_allclose(p.y, y, rtol=1e-5)
    assert int(p.j) == int(np.argmax(p.losses[p.i])) and int(p.i) == int(np.argmin(np.max(p.losses, 1)))


def test_joint_planning_differentiates_only_the_chosen_pairs_to_the_same_plan():
    """With the worst or best case, each iteration differentiates through restart i's
    chosen pair (i, j_i) alone (``search``'s ``chosen``): the plan of differentiating
    through every pair, on a rollout that couples the agents."""
    def coupled(a, b):
        x = path(a)
        return x, x + jnp.tanh(path(b) * x)
    z_x, z_y = jax.random.normal(jax.random.PRNGKey(6), (2, 5, 3, L))
    for case in ("worst", "best"):
        cfg = PlannerConfig(restarts=5, opponent_samples=5, segments=3, iterations=25, aggregate=case)

        def pairs(z):
            return jax.vmap(lambda a: jax.vmap(lambda b: coupled(a, b))(z_y))(z)
        every = latent.search(cfg, pairs, chase_cost, z_x)
        chosen = latent.search(cfg, pairs, chase_cost, z_x, lambda z, j: jax.vmap(coupled)(z, z_y[j]))
        assert int(every.i) == int(chosen.i) and int(every.j) == int(chosen.j)
        # two float32 paths, 25 Adam steps apart: 1e-4 without XLA's optimisations
        for field in ("z_x", "losses", "x", "y"):
            np.testing.assert_allclose(getattr(chosen, field), getattr(every, field), rtol=1e-3, atol=1e-5)
        assert not np.allclose(every.z_x, z_x[every.i]), "the optimisation moved the plan"


# "steps" (generation from the layers' cache, the fast path's whole machinery) with XLA's defaults,
# "none" with the tests' fast flags: each compile with optimisations costs seconds
@pytest.mark.parametrize("dynamics", ["none", pytest.param("steps", marks=pytest.mark.defaults)])
def test_fast_decoding_plans_as_the_models_definition(dynamics):
    """The planner's rollouts decode with the pruned stack and, for "steps", generate from
    the layers' cache: the plan (restart, opponent sample, latents, trajectories) of the
    TSM decoded by its definition, whole passes of the stack over every sequence."""
    from test_models import dynamics_by_whole_passes

    from matsm.models import tsm
    from matsm.models.kinds import TSMModel

    cfg = tsm.TSMConfig(horizon=4, latent=4, encoder_channels=(8, 8), decoder_channels=(8, 8, 8), dynamics=dynamics)
    model, h, c = TSMModel(cfg, 8, (0, 1)), cfg.horizon, 8
    params = model.init(jax.random.PRNGKey(0), jnp.zeros((1, h, c)), jnp.zeros((1, h, c)))
    decoder = tsm.Decoder(cfg, c if dynamics == "none" else 2)
    whole = {"params": params["params"]["decoder"]}

    def decode(past, z):  # past [H, C] in its frame, z [l] -> [H, C]
        seq = jnp.concatenate([past, jnp.zeros_like(past)])[None]
        out = decoder.apply(whole, seq, z[None], method=tsm.Decoder.stack)[0, h:]
        if dynamics == "none":
            return out
        actions = jnp.clip(out, -1.0, 1.0)
        dyn = tsm.Dynamics(cfg, c - 2, 1, mode="steps")
        states = dynamics_by_whole_passes(dyn, {"params": params["params"]["dynamics"]}, past[None], actions[None])
        return tsm.merge_steps(states[0], actions, 1)

    past = jax.random.normal(jax.random.PRNGKey(1), (h, 2, c)) * 0.3
    cfg_plan = PlannerConfig(restarts=4, opponent_samples=3, segments=2, iterations=6)

    def cost(x, y):
        return jnp.sum(jnp.linalg.norm(x[:, :2] - y[:, :2], axis=-1))

    def decide(rollout):
        return jax.jit(lambda k: plan(cfg_plan, lambda z: rollout(past[:, 0], z), lambda z: rollout(past[:, 1], z),
                                      cost, (2, cfg.latent), k))(jax.random.PRNGKey(2))
    fast = decide(lambda p, z: model.rollout(params, p, z))
    slow = decide(lambda p, z: tsm.chain(decode, p, z, (0, 1)))
    assert int(fast.i) == int(slow.i) and int(fast.j) == int(slow.j)
    for field in ("z_x", "losses", "x", "y"):
        np.testing.assert_allclose(getattr(fast, field), getattr(slow, field), rtol=1e-4, atol=1e-5)


def test_warm_start_replaces_the_first_restart():
    goal = jnp.array([2.0, -1.0])
    best = jnp.array([[1.0, -0.5], [1.0, -0.5]])  # reaches the goal exactly in two segments
    cfg = PlannerConfig(restarts=5, opponent_samples=1, segments=2, iterations=0, aggregate="mean")
    opponent = lambda z: jnp.broadcast_to(goal, (2, 2))  # noqa: E731
    p = plan(cfg, path, opponent, chase_cost, (2, L), jax.random.PRNGKey(0), init=best)
    assert int(p.i) == 0 and float(p.losses[0, 0]) < 1e-10
    np.testing.assert_array_equal(p.z_x, best)


def test_warm_start_shifts_the_previous_solution_by_one_segment():
    for planner, rows in ((small_planner("tsm"), 1), (small_planner("single_step"), 10)):  # rows per segment
        p = dataclasses.replace(planner, cfg=PlannerConfig(segments=3))
        z = jnp.arange(np.prod(p.shape()), dtype=jnp.float32).reshape(p.shape())
        shifted = p.shifted(z, jax.random.PRNGKey(0))
        np.testing.assert_array_equal(shifted[:-rows], z[rows:])
        assert shifted.shape == z.shape and not np.any(np.isin(np.asarray(shifted[-rows:]), np.asarray(z)))


def small_planner(model, cfg=PlannerConfig(), warm_start=False, env=None):
    """An untrained predator-prey TSM or single-step model's planner (C = 8 channels)."""
    from matsm.envs import make
    from matsm.models.kinds import SingleStepModel, TSMModel
    from matsm.models.single_step import SingleStepConfig
    from matsm.models.tsm import TSMConfig
    from matsm.planning.mpc import Planner

    env = env or make("predator_prey_safe_zone")
    zeros = jnp.zeros((1, 10, 8))
    if model == "tsm":
        m = TSMModel(TSMConfig(latent=4, encoder_channels=(8, 8), decoder_channels=(8, 8, 8), unroll=False), 8,
                     (0, 1))  # rolled: a test plays a few decisions, compiling takes the time
        return Planner(m, m.init(jax.random.PRNGKey(0), zeros, zeros), env.cost, cfg, warm_start=warm_start)
    m = SingleStepModel(SingleStepConfig(hidden=(16, 16)), 8, (0, 1))
    return Planner(m, m.init(jax.random.PRNGKey(0), zeros, zeros), env.cost, cfg, 10, warm_start)


def scripted(name, env):
    from matsm.envs import entry
    from matsm.planning.policies import Evader, Explore

    return Evader(env) if name == "evader" else Explore(entry("predator_prey").explore)


@pytest.mark.parametrize(("predator", "prey"), [("tsm", "tsm"), ("single_step", "exploration"),
                                                ("exploration", "tsm")])
def test_mpc_executes_the_first_segment_of_each_plan(predator, prey):
    """Either agent may plan (here with a warm start when both do); each executes its plan's
    first segment, and replaying the executed actions through the physics gives the path."""
    from matsm.envs import make
    from matsm.experiments.table1 import distance_outside_safe_zone
    from matsm.planning.episode import episode
    from matsm.planning.mpc import Planner

    env = make("predator_prey_safe_zone", start="different_sides", max_steps=20)
    cfg = PlannerConfig(restarts=3, opponent_samples=2, segments=2, iterations=2)
    policies = tuple(small_planner(name, cfg, predator == prey, env) if name in ("tsm", "single_step")
                     else scripted(name, env) for name in (predator, prey))
    state = env.reset(jax.random.PRNGKey(1))[1]
    ep = jax.jit(lambda k, s: episode(env, policies, k, s))(jax.random.PRNGKey(2), state)
    assert ep.pos.shape == (21, 2, 2)
    np.testing.assert_allclose(ep.pos[0], state.p_pos)
    for a, p in enumerate(policies):
        if isinstance(p, Planner):
            assert ep.predicted[a].shape == ep.against[a][0].shape == (2, 20, 8) and len(ep.against[a]) == 1
            first = np.clip(np.asarray(ep.predicted[a][:, :10, -2:]), -1, 1).reshape(-1, 2)
            np.testing.assert_array_equal(ep.actions[:, a], first)
        else:
            assert ep.predicted[a] is None
    assert float(jnp.abs(ep.actions).max()) <= 1.0
    pos, vel = state.p_pos, state.p_vel
    for t in range(20):
        pos, vel = env.step_physics(pos, vel, ep.actions[t])
        np.testing.assert_allclose(pos, ep.pos[t + 1], atol=1e-5)
    pos = np.asarray(ep.pos[1:])  # Table 1's metric by hand: the distance over the steps the prey is outside
    outside = ~np.asarray(env.prey_safe(jnp.asarray(pos[:, 1])))
    metric = np.linalg.norm(pos[:, 0] - pos[:, 1], axis=-1)[outside].mean() if outside.any() else np.nan
    np.testing.assert_allclose(float(distance_outside_safe_zone(env, ep.pos)), metric, rtol=1e-5)


@pytest.mark.parametrize("warmup", [False, pytest.param(True, marks=pytest.mark.defaults)])  # True: XLA's defaults
def test_the_host_runner_plays_the_compiled_runners_episode(warmup):
    """The same policies and key give the same episode whether the env is stepped inside
    the compiled function or from a Python loop around jitted decisions."""
    from matsm.envs import ExplorationPolicy, make
    from matsm.envs.host import JaxHost
    from matsm.planning.episode import episode, host_episode

    env = make("predator_prey_safe_zone", start="different_sides", max_steps=20)
    cfg = PlannerConfig(restarts=3, opponent_samples=2, segments=2, iterations=2)
    explore = ExplorationPolicy(random_coast=True)
    state = env.reset(jax.random.PRNGKey(1))[1]
    for policies in ((small_planner("tsm", cfg, True, env), scripted("evader", env)),
                     (scripted("exploration", env), scripted("exploration", env))):
        compiled = jax.jit(lambda k, s: episode(env, policies, k, s, warmup, explore))(jax.random.PRNGKey(2), state)
        host = host_episode(JaxHost(env, state), policies, jax.random.PRNGKey(2), warmup, explore)
        np.testing.assert_allclose(host.features, compiled.features, atol=1e-5)
        np.testing.assert_allclose(host.actions, compiled.actions, atol=1e-5)
        np.testing.assert_allclose(host.past, compiled.past, atol=1e-5)
        for a in (0, 1):
            if compiled.predicted[a] is not None:
                np.testing.assert_allclose(host.predicted[a], compiled.predicted[a], atol=1e-4)


def test_warm_up_gives_the_first_plan_a_real_past_and_the_same_start_to_every_policy():
    """With ``warmup`` the first past is H real steps of the data's policy from the start,
    the same for every policy given the same key, and the episode proper starts where they
    end (at rest and zero actions without it)."""
    from matsm.envs import ExplorationPolicy, make
    from matsm.planning.episode import episode
    from matsm.planning.policies import Explore

    env = make("predator_prey_safe_zone", start="different_sides", max_steps=20)
    explore = ExplorationPolicy(random_coast=True)
    planner = small_planner("tsm", PlannerConfig(restarts=2, opponent_samples=2, segments=2, iterations=1), env=env)
    evader = scripted("evader", env)
    state = env.reset(jax.random.PRNGKey(1))[1]
    key = jax.random.PRNGKey(3)
    eps = [jax.jit(lambda k, s, p=p: episode(env, (p, evader), k, s, True, explore))(key, state)
           for p in (planner, Explore(explore))]
    np.testing.assert_array_equal(eps[0].past, eps[1].past)
    np.testing.assert_array_equal(eps[0].pos[0], eps[1].pos[0])
    past = eps[0].past  # [H, 2, C]: features (position first) and actions
    np.testing.assert_allclose(past[0, :, :2], state.p_pos)
    assert set(np.round(np.linalg.norm(np.asarray(past[..., -2:]), axis=-1).ravel(), 5)) <= {0.0, 1.0}
    pos, vel = state.p_pos, state.p_vel
    for t in range(10):
        np.testing.assert_allclose(past[t, :, :2], pos, atol=1e-5)
        pos, vel = env.step_physics(pos, vel, past[t, :, -2:])
    np.testing.assert_allclose(eps[0].pos[0], pos, atol=1e-5)
    np.testing.assert_allclose(eps[0].vel[0], vel, atol=1e-5)
    cold = jax.jit(lambda k, s: episode(env, (planner, evader), k, s))(key, state)
    np.testing.assert_array_equal(cold.pos[0], state.p_pos)
    assert float(jnp.abs(cold.past[..., -2:]).max()) == 0.0


def both_agents_planner(model, cfg, env):
    """An untrained joint or conditional model of box bumper (C = 10 channels per agent)."""
    from matsm.models.config import JointConfig
    from matsm.models.kinds import ConditionalTSM, JointTSM
    from matsm.models.tsm import TSMConfig
    from matsm.planning.mpc import Planner

    tc = TSMConfig(latent=3, encoder_channels=(8, 8), decoder_channels=(8, 8, 8), delta=True, unroll=False)
    m = JointTSM(tc, 10, (), joint=JointConfig(noise=1)) if model == "joint" else ConditionalTSM(tc, 10)
    zeros = jnp.zeros((1, 10, 2, 10))
    return Planner(m, m.init(jax.random.PRNGKey(0), zeros, zeros), env.cost, cfg)


def test_mpc_plans_on_models_of_both_agents_in_box_bumper():
    """x on the joint model, y (the blocker, negated objective) on the conditional one: each
    executes the first segment of its plan; the conditional model's x path ignores z_y,
    the joint model's does not."""
    from matsm.envs import make
    from matsm.planning.episode import episode

    env = make("box_bumper", start="above_wall", max_steps=20)
    cfg = PlannerConfig(restarts=3, opponent_samples=2, segments=2, iterations=2)
    joint, conditional = both_agents_planner("joint", cfg, env), both_agents_planner("conditional", cfg, env)
    state = env.reset(jax.random.PRNGKey(1))[1]
    ep = jax.jit(lambda k, s: episode(env, (joint, conditional), k, s))(jax.random.PRNGKey(2), state)
    for a in (0, 1):
        assert ep.predicted[a].shape == (2, 20, 10)
        np.testing.assert_array_equal(ep.actions[:, a], np.clip(np.asarray(ep.predicted[a][:, :10, -2:]), -1, 1)
                                      .reshape(-1, 2))
    pos, vel = state.p_pos, state.p_vel
    for t in range(20):
        pos, vel = env.step_physics(pos, vel, ep.actions[t])
        np.testing.assert_allclose(pos, ep.pos[t + 1], atol=1e-5)

    past = jax.random.normal(jax.random.PRNGKey(3), (10, 2, 10))
    z_x, z_y, z_y2 = jax.random.normal(jax.random.PRNGKey(4), (3, 2, 3))
    for planner, x_moves in ((conditional, False), (joint, True)):
        a, b = planner.rollout(past, z_x, z_y), planner.rollout(past, z_x, z_y2)
        assert a.shape == (20, 2, 10)
        assert bool(jnp.any(a[:, 0] != b[:, 0])) == x_moves
        assert bool(jnp.any(a[:, 1] != b[:, 1]))


def test_the_evader_flees_the_predator_towards_the_safe_zone():
    from matsm.envs import make
    from matsm.planning.episode import episode

    env = make("predator_prey_safe_zone", start="different_sides", max_steps=20)
    state = env.reset(jax.random.PRNGKey(1))[1]
    policies = (scripted("exploration", env), scripted("evader", env))
    ep = jax.jit(lambda k, s: episode(env, policies, k, s))(jax.random.PRNGKey(2), state)
    away = np.asarray(ep.pos[1, 1] - ep.pos[0, 1]) @ np.asarray(state.p_pos[1] - state.p_pos[0])
    assert away > 0, "away from the predator at first"
    zone = np.asarray(env.config.safe_zone.center)
    assert np.linalg.norm(ep.pos[-1, 1] - zone) < np.linalg.norm(ep.pos[0, 1] - zone) - 0.3


def test_table1_metric_counts_only_steps_outside_the_safe_zone():
    from matsm.envs import make
    from matsm.experiments.table1 import distance_outside_safe_zone

    env = make("predator_prey_safe_zone")
    pred = jnp.zeros((4, 2))
    prey = jnp.array([[0.0, 0.0], [0.5, 0.0], [0.8, -0.8], [0.0, 0.3]])  # the 3rd step is in the zone
    pos = jnp.stack([pred, prey], 1)
    np.testing.assert_allclose(distance_outside_safe_zone(env, pos), (0.5 + 0.3) / 2, rtol=1e-6)
    assert np.isnan(float(distance_outside_safe_zone(env, pos.at[1:, 1].set(jnp.array([0.8, -0.8])))))
