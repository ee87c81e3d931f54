"""A JaxMARL MPE env's spec marks as positions only features that are every agent's own
position (``matsm.envs.jaxmarl.MPE_LAYOUTS``), checked against the env's own state: over
every MPE env id JaxMARL registers (simple world comm's and simple speaker listener's
agents of different action sizes padded to the largest), a few random steps from a
reset, the position features equal ``state.p_pos`` and move by the previous step's
velocity features (``state.p_vel``) times dt (MPE moves before it accelerates); where not
every agent observes its own position, the spec marks none, and says so once."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxmarl.registration import registered_envs  # a test extra, installed

import matsm.envs.jaxmarl as jm
from matsm.envs.jaxmarl import MPE_LAYOUTS, STILL_SPEED, JaxMARL, JaxMARLConfig
from matsm.envs.spec import EnvSpec

IDS = ["MPE_simple_v3", "MPE_simple_tag_v3", "MPE_simple_world_comm_v3", "MPE_simple_spread_v3",
       "MPE_simple_crypto_v3", "MPE_simple_speaker_listener_v4", "MPE_simple_push_v3", "MPE_simple_adversary_v3",
       "MPE_simple_reference_v3", "MPE_simple_facmac_v1", "MPE_simple_facmac_3a_v1", "MPE_simple_facmac_6a_v1",
       "MPE_simple_facmac_9a_v1"]
PADDED = {"MPE_simple_world_comm_v3", "MPE_simple_speaker_listener_v4"}  # agents with different action sizes
STEPS = 5


def test_the_table_covers_every_mpe_env_jaxmarl_registers():
    mpe = {n for n in registered_envs if n.startswith("MPE_")}
    assert mpe == set(IDS) == set(MPE_LAYOUTS)


def rollout(env, key):
    """Observations [T + 1, A, F] and the agents' p_pos, p_vel [T + 1, A, 2] from a reset, under
    random actions in [-1, 1]^U: one compiled function."""
    n = len(env.agents)

    def run(key):
        key, k = jax.random.split(key)
        obs, state = env.reset(k)

        def step(carry, key):
            state = carry
            ka, ks = jax.random.split(key)
            acts = {a: jax.random.uniform(k, env.action_spaces[a].shape, minval=-1.0, maxval=1.0)
                    for a, k in zip(env.agents, jax.random.split(ka, n))}
            obs, state, *_ = env.step_env(ks, state, acts)
            return state, (jnp.stack([obs[a] for a in env.agents]), state.p_pos[:n], state.p_vel[:n])

        _, (o, p, v) = jax.lax.scan(step, state, jax.random.split(key, STEPS))
        first = (jnp.stack([obs[a] for a in env.agents]), state.p_pos[:n], state.p_vel[:n])
        return tuple(jnp.concatenate([f[None], x]) for f, x in zip(first, (o, p, v)))

    return tuple(map(np.asarray, jax.jit(run)(key)))


@pytest.mark.parametrize("name", IDS)
def test_position_features_are_the_agents_own_and_move_by_velocity_times_dt(name, monkeypatch):
    monkeypatch.setattr(jm, "_TOLD", set())
    with warnings.catch_warnings(record=True) as told:
        warnings.simplefilter("always")
        env = JaxMARL(JaxMARLConfig(name))
        JaxMARL(JaxMARLConfig(name))  # told once per env name, not per env made
    spec, row, dt = env.spec, MPE_LAYOUTS[name], env.env.dt
    own = tuple(env.env.action_space(a).shape[0] for a in env.agents)
    assert spec.action_dim == max(own) and spec.action_sizes == (own if name in PADDED else ())
    assert type(env.env).__name__ == row.scenario
    obs, pos, vel = rollout(env, jax.random.PRNGKey(3))
    if row.velocity:  # the table's velocity features are every agent's own
        np.testing.assert_allclose(obs[..., list(row.velocity)], vel, atol=1e-6)
    moving = np.asarray(env.env.moveable)[:spec.num_agents]
    if moving.any():  # the steps below move (the checks are not of agents at rest)
        assert np.abs(np.diff(pos, axis=0)).max() > 1e-3
    if spec.position:  # the env's own state first, then the spec's other fields
        p = obs[..., list(spec.position)]
        np.testing.assert_allclose(p, pos, atol=1e-6)  # every agent's own absolute position
        np.testing.assert_allclose(p[1:] - p[:-1], obs[:-1][..., [0, 1]] * dt, atol=1e-5)  # previous velocity * dt
        step = np.linalg.norm(np.diff(pos, axis=0), axis=-1).max(0)  # [A]
        assert np.all(step <= np.asarray(spec.max_step) + 1e-6), (step, spec.max_step)
        assert spec.position == spec.offset_features == (2, 3) and row.velocity == (0, 1) and spec.model_features == 4
        assert not told, [str(w.message) for w in told]
    else:
        assert spec.position == spec.offset_features == () and spec.model_features == spec.obs_dim
        assert len(told) == 1 and str(told[0].message).startswith(f"jaxmarl:{name}: "), [str(w.message) for w in told]
        assert "\n" not in str(told[0].message)
        assert not row.position
        # the table is right to mark none: some agent's features 2-3 are not its own position
        own = [np.allclose(obs[:, a, 2:4], pos[:, a], atol=1e-6) for a in range(spec.num_agents)]
        assert spec.obs_dim < 4 or not all(own)
    assert all(s > 0 for s in spec.max_step)
    assert all(s == pytest.approx(STILL_SPEED * dt) for s, m in zip(spec.max_step, moving) if not m)


def test_registered_spread_and_tag_keep_their_specs():
    """Simple spread's (model features 10) and simple tag's (8), as the registry makes them,
    are the specs they were: velocity, position, then offsets; positions 2 and 3."""
    spread = JaxMARL(JaxMARLConfig("MPE_simple_spread_v3", model_features=10)).spec
    assert spread == EnvSpec(agents=("agent_0", "agent_1", "agent_2"), obs_dim=18, action_dim=5, model_features=10,
                             offset_features=(2, 3), position=(2, 3), max_step=(0.2828427255153656,) * 3)
    tag = JaxMARL(JaxMARLConfig("MPE_simple_tag_v3", model_features=8)).spec
    assert tag == EnvSpec(agents=("adversary_0", "adversary_1", "adversary_2", "agent_0"), obs_dim=16, action_dim=5,
                          model_features=8, offset_features=(2, 3), position=(2, 3),
                          max_step=(0.10000000149011612,) * 3 + (0.12999999523162842,))
