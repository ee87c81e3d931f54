"""The registry (``matsm.envs.registry``): every env by name, JAX and host alike; an env
registered by a user goes through collection; a JAX env stepped from the host."""

import jax
import numpy as np
import pytest

from matsm.config import to_dict
from matsm.envs import REGISTRY, Entry, HostEnv, MultiAgentEnv, config_of, entry, known, make, names, register, spec_of
from matsm.envs.host import JaxHost


@pytest.mark.parametrize("name", names())
def test_every_entry_builds_its_env_with_its_spec_and_teams(name):
    e = entry(name)
    env = make(name, max_steps=40)
    assert isinstance(env, HostEnv if e.host else MultiAgentEnv)
    assert env.max_steps == 40 and env.spec == spec_of(name, max_steps=40)
    assert env.spec.agents == e.agents  # the teams name every agent, in agent order
    assert callable(e.cost(env)) and e.explore is not None
    assert config_of(name, to_dict(config_of(name))) == config_of(name)


def test_a_config_keeps_what_makes_its_entry():
    push_keep = to_dict(config_of("two_robot_push_keep"))
    with pytest.raises(ValueError, match="task 'push_keep', not 'coop'"):
        config_of("two_robot_coop", push_keep)
    with pytest.raises(KeyError, match="unknown environment 'chase'; choose one of predator_prey"):
        make("chase")


@pytest.fixture
def chase():
    """A user's env: predator-prey without the wall, from a registry entry alone."""
    from matsm.envs import PredatorPrey
    from matsm.envs.config import PredatorPreyConfig
    from matsm.envs.physics import Rect

    open_arena = PredatorPreyConfig(wall=Rect(center=(0.0, 0.0), half=(0.01, 0.01)))
    register("chase", Entry(PredatorPrey, lambda: open_arena, explore=entry("predator_prey").explore,
                            cost=lambda env: env.cost, teams=(("predator",), ("prey",))))
    yield "chase"
    REGISTRY.pop("chase")


def test_a_registered_env_is_collected_and_its_data_load(chase, tmp_path):
    """Collection takes the entry's env and exploration policy; the saved data name it,
    and loading checks them against its spec."""
    from matsm.data import collect, load, save

    data = collect(chase, episodes=3, steps=10, seed=0, progress=False)
    assert data.meta["env"] == "chase" and data.meta["spec"] == to_dict(make(chase).spec)
    back = load(save(tmp_path / "chase.npz", data))
    np.testing.assert_array_equal(back.obs, data.obs)
    with pytest.raises(ValueError, match="registered already"):
        register(chase, entry(chase))


def test_a_jax_env_on_the_host_steps_as_it_does_in_jax():
    """JaxHost's observations after each step are the env's own, and it is done at max_steps."""
    env = make("box_bumper", max_steps=6)
    obs, state = env.reset(jax.random.PRNGKey(0))
    host = JaxHost(env, state)
    keys = jax.random.split(jax.random.PRNGKey(1), 6)
    for t, k in enumerate(keys):
        u = np.full((2, 2), 0.5, np.float32)
        obs, state, _, dones, _ = env.step_env(k, state, dict(zip(env.agents, u)))
        host.step(u, k)
        np.testing.assert_array_equal(host.observe(), np.stack([obs[a] for a in env.agents]))
        assert host.done == (t == 5) == bool(dones["__all__"])
    host.restart_clock()
    assert not host.done and int(host.state.step) == 0


def test_a_jaxmarl_env_by_name_is_collected_as_jaxmarl_steps_it(tmp_path):
    """jaxmarl:MPE_simple_spread_v3: three agents, 5-D actions (JaxMARL's in [0, 1], the
    wrapper's in [-1, 1]); its spec reads JaxMARL's spaces (the MPE layout: velocity, then
    position) and its team is all three. The collected data are JaxMARL's own episodes
    under the recorded actions mapped into its box, exactly, and the data figure draws
    them at the spec's positions."""
    pytest.importorskip("jaxmarl")
    from matsm.data import collect
    from matsm.envs.jaxmarl import to_box
    from matsm.plot import plot_data

    name = "jaxmarl:MPE_simple_spread_v3"
    data = collect(name, episodes=2, steps=12, seed=0, progress=False)
    spec = make(name).spec
    assert (spec.num_agents, spec.obs_dim, spec.action_dim, spec.position) == (3, 18, 5, (2, 3))
    assert entry(name).teams == (("agent_0", "agent_1", "agent_2"),)
    grid = data.grid()
    assert -1.0 <= grid.actions.min() < 0.0 and grid.actions.max() <= 1.0
    env = make(name, max_steps=12).env  # JaxMARL's own
    k_reset, _, k_run = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(0), 1), 3)  # episode 1's keys
    obs, state = env.reset(k_reset)
    seen = [np.stack([obs[a] for a in env.agents])]
    for t, k in enumerate(jax.random.split(k_run, 12)):
        own = to_box(grid.actions[1, t], 0.0, 1.0)
        obs, state, *_ = env.step_env(jax.random.split(k)[1], state, dict(zip(env.agents, own)))
        seen.append(np.stack([obs[a] for a in env.agents]))
    np.testing.assert_array_equal(np.stack(seen), grid.obs[1])
    assert plot_data(make(name), grid.obs, name, tmp_path / "spread.png").stat().st_size > 0
    tag = make("jaxmarl:MPE_simple_tag_v3")  # its predators observe 16 values, its prey 14: padded with zeros
    obs, state = tag.reset(jax.random.PRNGKey(0))
    own = tag.env.get_obs(state)
    assert tag.spec.obs_dim == 16 and entry("jaxmarl:MPE_simple_tag_v3").team_of(tag.agents) == (0, 1, 2)
    for a in tag.agents:
        d = own[a].shape[0]
        np.testing.assert_array_equal(obs[a][:d], own[a])
        np.testing.assert_array_equal(obs[a][d:], 0.0)
    assert own["agent_0"].shape == (14,)
    assert not known("jaxmarl:NoSuchEnv")


def test_exploration_in_any_action_size_and_with_any_number_of_agents():
    """Directions are unit vectors of the action space, for any number of agents; box
    bumper's pull and axis directions refuse what they cannot mean; to_box maps [-1, 1]
    into a box, and leaves [-1, 1] alone."""
    from matsm.envs import ExplorationPolicy
    from matsm.envs.jaxmarl import to_box

    ps = ExplorationPolicy().init(jax.random.PRNGKey(0), 4, 5)
    np.testing.assert_allclose(np.linalg.norm(ps.direction, axis=-1), 1.0, rtol=1e-6)
    actions, _ = ExplorationPolicy().act(jax.random.PRNGKey(1), ps, np.zeros((4, 2), np.float32))
    assert actions.shape == (4, 5)
    with pytest.raises(ValueError, match="cardinal directions are 2-D"):
        ExplorationPolicy(cardinal=True).init(jax.random.PRNGKey(0), 4, 3)
    with pytest.raises(ValueError, match="two agents"):
        pull = ExplorationPolicy(toward_other=1.0)
        pull.act(jax.random.PRNGKey(1), pull.init(jax.random.PRNGKey(0), 3), np.zeros((3, 2), np.float32))
    np.testing.assert_allclose(to_box(np.array([-1.0, 0.0, 1.0]), 0.0, 1.0), [0.0, 0.5, 1.0])
    x = np.array([0.3, -0.2])
    assert to_box(x, -1.0, 1.0) is x


def test_the_jaxmarl_task_costs_are_their_closed_forms():
    """TagCost: per step, the nearest predator's distance to each prey, summed; SpreadCost: the
    nearest agent's distance to each landmark, summed, plus the overlap hinge of agents closer
    than ``touch`` (their offsets to the landmarks are in features 4-9)."""
    import jax.numpy as jnp

    from matsm.envs.jaxmarl import SpreadCost, TagCost

    def agent(pos, rest=()):
        return jnp.asarray([[0.0, 0.0, *pos, *rest]])  # [T = 1, F]: velocity, position, ...
    predators = [agent((0.0, 0.0)), agent((3.0, 4.0)), agent((1.0, 1.0))]
    prey = agent((1.0, 2.0))
    assert float(TagCost(predators=3)(*predators, prey)[0]) == pytest.approx(1.0)  # (1, 1) is 1 away
    landmarks = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])

    def spread_agent(pos):
        return agent(pos, (landmarks - np.asarray(pos)).ravel())
    a, b, c = spread_agent((0.0, 0.0)), spread_agent((2.0, 0.1)), spread_agent((0.0, 2.0))
    cover = 0.0 + 0.1 + 0.0  # each landmark's nearest agent
    assert float(SpreadCost(touch=0.3)(a, b, c)[0]) == pytest.approx(cover, abs=1e-6)
    close = spread_agent((0.1, 0.0))  # 0.1 from agent a: overlap 1 - 0.1 / 0.3
    assert float(SpreadCost(touch=0.3)(a, close, c)[0]) == pytest.approx(0.0 + 1.9 + 0.0 + 2 / 3, abs=1e-5)
