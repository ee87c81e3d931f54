"""The registry (``matsm.envs.registry``): every env by name, JAX and host alike; an env
registered by a user goes through collection; a JAX env stepped from the host."""

import jax
import numpy as np
import pytest

from matsm.config import to_dict
from matsm.envs import REGISTRY, Entry, HostEnv, MultiAgentEnv, config_of, entry, make, names, register, spec_of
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
