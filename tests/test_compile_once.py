"""Parameters are arguments of compiled functions, never their constants: models of one
architecture share every program. Programs are counted where they are lowered to MLIR
(``matsm.compiles``), which a hit in the persistent compilation cache does not skip: a
parameter baked in as a constant makes a new program to lower even where XLA's compile
of it comes from the cache."""

import jax
import jax.numpy as jnp
import numpy as np
from test_planning import scripted, small_planner
from test_table1 import tiny_models

from matsm.compiles import Compiles
from matsm.envs import make
from matsm.envs.host import JaxHost
from matsm.experiments import table1
from matsm.planning import PlannerConfig
from matsm.planning.episode import host_episode, rollouts

SMALL = PlannerConfig(restarts=2, opponent_samples=2, segments=2, iterations=1)


def reinit(planner, seed: int):
    """The planner on other parameters of its architecture."""
    zeros = jnp.zeros((1, 10, 8))
    return planner.replace(params=planner.model.init(jax.random.PRNGKey(seed), zeros, zeros))


def test_a_second_table1_on_other_parameters_compiles_nothing():
    """Every program of Table 1 (its cells' episodes, Figure 3's plans, the gauges) serves a
    second run on models of the same architectures with other parameters: it compiles
    nothing, and its numbers differ (the parameters are used). (test_table1's config: with
    the tests' persistent compilation cache the first run reuses its programs.)"""
    cfg = table1.Table1Config(rollouts=3, steps=20, seed=5, prey=("exploration",), planner=SMALL)
    tsm, tsm_params, ss, ss_params, data = tiny_models()
    first = table1.run_models(cfg, (tsm, tsm_params, ss, ss_params, data), progress=False)
    zeros = jnp.zeros((1, 10, 8))
    other = (tsm, tsm.init(jax.random.PRNGKey(7), zeros, zeros), ss, ss.init(jax.random.PRNGKey(8), zeros, zeros),
             data)
    with Compiles() as c:
        second = table1.run_models(cfg, other, progress=False)
    assert c.of("lower") == []
    for column in ("ours", "oracle_prior"):  # the oracle plans on the TSM's action prior: its parameters too
        cells = [(first, second)[i]["cells"]["exploration"]["different_sides"][column].values for i in (0, 1)]
        assert not np.allclose(*cells, equal_nan=True)


def test_rollouts_compile_once_for_equal_envs_and_planners_of_one_architecture():
    """Two planners of one architecture with other parameters, in two env objects of one config
    (equal envs, equal costs): one program; another planner budget is another program."""
    env, twin = (make("predator_prey_safe_zone", start="different_sides", max_steps=20) for _ in range(2))
    assert env == twin and hash(env) == hash(twin) and env.cost == twin.cost and env is not twin
    keys = jax.random.split(jax.random.PRNGKey(2), 2)
    states = jax.vmap(lambda k: env.reset(k)[1])(keys)
    a = small_planner("tsm", SMALL, env=env)
    b = reinit(small_planner("tsm", SMALL, env=twin), 5)
    with Compiles() as c:
        ep_a = rollouts(env, (a, scripted("evader", env)), keys, states)
        ep_b = rollouts(twin, (b, scripted("evader", twin)), keys, states)
    assert c.count("jit(rollouts)", "lower") == 1
    assert not np.allclose(ep_a.actions[:, :, 0], ep_b.actions[:, :, 0])
    with Compiles() as c:
        rollouts(env, (a.replace(cfg=PlannerConfig(restarts=3, opponent_samples=2, segments=2, iterations=1)),
                       scripted("evader", env)), keys, states)
    assert c.count("jit(rollouts)", "lower") == 1


def test_host_episodes_compile_their_decisions_once_per_structure():
    """Host episodes of two planners of one architecture (the two-robot cells' runner) share
    the compiled decision and action programs."""
    env = make("predator_prey_safe_zone", start="different_sides", max_steps=20)
    state = env.reset(jax.random.PRNGKey(1))[1]
    a = small_planner("tsm", SMALL, env=env)
    eps = []
    with Compiles() as c:
        for p in (a, reinit(a, 5)):
            eps.append(host_episode(JaxHost(env, state), (p, scripted("evader", env)), jax.random.PRNGKey(2)))
    assert c.count("jit(decide)", "lower") == 1 and c.count("jit(step_actions)", "lower") == 1
    assert not np.allclose(eps[0].actions, eps[1].actions)
