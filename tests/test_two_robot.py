"""The two-robot MuJoCo domain against its physics: rest, a scripted push, planarity, the
observation against MuJoCo's own state, the fall test, determinism, resets, the spec."""

import dataclasses
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import mujoco
import numpy as np
import pytest

from matsm.envs.base import HostEnv
from matsm.envs.exploration import HeldTorques
from matsm.envs.spec import EnvSpec
from matsm.envs.two_robot import TwoRobot, TwoRobotConfig, TwoRobotHost, build_model, fell_off, scene_xml, yaw

C = TwoRobotConfig()
ARM_Z = C.table_height + C.object_half


def explore(seed: int, steps: int, scenes: int, hold: int = 5) -> np.ndarray:
    """The two-robot exploration's torques [steps, scenes, 2, 2] (``HeldTorques.torques``)."""
    return np.asarray(HeldTorques(hold=hold).torques(jax.random.PRNGKey(seed), steps, scenes), np.float64)


def place(env, i, object_xy):
    """Scene i at rest with the object at object_xy (yaw 0) and the arms at joint angles 0."""
    env.qpos[i, env.object_adr:env.object_adr + 7] = [*object_xy, ARM_Z, 1, 0, 0, 0]
    env.qpos[i, env.arm_adr] = 0
    env.batch.bind("qvel")[i] = 0
    env.batch.forward([i], stage=mujoco.mjtStage.mjSTAGE_VEL)


def run(env, actions):
    """Steps env through actions [T, B, 2, 2], resetting done scenes -> (obs [T + 1, ...],
    rewards [T, B, 2], dones [T, B]); obs after a done step are the reset's."""
    obs, rewards, dones = [env.obs()], [], []
    for a in actions:
        o, r, d = env.step(a)
        obs.append(env.reset(d) if d.any() else o)
        rewards.append(r)
        dones.append(d)
    return np.stack(obs), np.stack(rewards), np.stack(dones)


def test_object_at_rest_stays_put():
    """Zero torques, arms alongside their edges: over a whole episode the object moves
    less than 0.1 mm (the soft contact settles it by a few micrometres) and the episode
    ends at max_steps with the step reward only."""
    env = TwoRobot(scenes=4, seed=3, nthread=1)
    start = env.obs()
    obs, rewards, dones = run(env, np.zeros((C.max_steps, 4, 2, 2)))
    assert np.abs(obs[:-1, :, :, 16:21] - start[:, :, 16:21]).max() < 1e-4
    assert not dones[:-1].any() and dones[-1].all()
    np.testing.assert_array_equal(rewards, -0.005)


@pytest.mark.parametrize("task,fall_rewards", [("coop", (1.0, 1.0)), ("push_keep", (1.0, -1.0))])
def test_scripted_push_sends_the_object_off(task, fall_rewards):
    """The left shoulder at full torque (clockwise, the elbow free) sweeps its arm over the
    platform from +y to -y, carrying the object at (-0.25, 0.1) off the -y edge in about a
    second; that step pays +1 (coop; push_keep: +1 to the pusher, -1 to the keeper)."""
    env = TwoRobot(TwoRobotConfig(task=task), scenes=1, seed=0, nthread=1)
    place(env, 0, (-0.25, 0.1))
    push = np.array([[[-1.0, 0.0], [0.0, 0.0]]])
    for t in range(100):  # noqa: B007 (t is read after the loop)
        obs, rewards, dones = env.step(push)
        if dones[0]:
            break
        np.testing.assert_array_equal(rewards[0], [-0.005, 0.005 if task == "push_keep" else -0.005])
    assert dones[0] and t < 100
    pos = env.sensordata[0, env.object_pos_idx]
    assert fell_off(pos) and pos[1] < -C.table_half[1]  # off the -y edge, where it was swept
    np.testing.assert_array_equal(rewards[0], fall_rewards)


def test_arms_stay_planar():
    """Random torques, contacts and all: every link midpoint and hand stays at the arms'
    height, and every hinge axis stays vertical."""
    env = TwoRobot(scenes=8, seed=1, nthread=1)
    names = [f"{a}_{p}_pos" for a in ("left", "right") for p in ("upper", "lower", "hand")]
    for a in explore(0, 300, 8):
        env.step(a)
        for n in names:
            np.testing.assert_allclose(env.batch.sensor(n).data[:, 2], ARM_Z, atol=1e-9)
    m = env.model
    hinges = m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
    for i in range(env.scenes):
        d = env.batch.get_data(i)
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.xaxis[hinges], np.tile([0, 0, 1], (4, 1)), atol=1e-12)


def test_obs_equal_mujoco_state():
    """After random steps with contacts, every observed value equals the one computed from
    the scene's state alone (``get_data`` and ``mj_forward`` on a plain MjData): body
    headings from xquat, positions from site_xpos, velocities from mj_objectVelocity and
    the object's free-joint qvel."""
    env = TwoRobot(scenes=6, seed=2, nthread=2)
    for a in explore(1, 150, 6):
        obs, _, _ = env.step(a)
    m = env.model
    for i in range(env.scenes):
        d = env.batch.get_data(i)
        mujoco.mj_forward(m, d)

        def vel(site):
            v = np.zeros(6)
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, m.site(site).id, v, 0)
            return v  # [angular, linear], world frame

        for me, other, o in (("left", "right", obs[i, 0]), ("right", "left", obs[i, 1])):
            for k, link in enumerate(("upper", "lower")):
                row = o[6 * k:6 * k + 6]
                heading = yaw(d.body(f"{me}_{link}").xquat)
                assert abs(math.remainder(row[0] - heading, 2 * math.pi)) < 1e-9
                np.testing.assert_allclose(row[1:3], d.site(f"{me}_{link}").xpos[:2], atol=1e-12)
                v = vel(f"{me}_{link}")
                np.testing.assert_allclose(row[3:6], [v[3], v[4], v[2]], atol=1e-9)
            np.testing.assert_allclose(o[12:14], d.site(f"{me}_hand").xpos[:2], atol=1e-12)
            np.testing.assert_allclose(o[14:16], d.site(f"{other}_hand").xpos[:2], atol=1e-12)
            free = m.joint("object")
            np.testing.assert_allclose(o[16:18], d.body("object").xpos[:2], atol=1e-12)
            assert abs(math.remainder(o[18] - yaw(d.body("object").xquat), 2 * math.pi)) < 1e-9
            np.testing.assert_allclose(o[19:21], d.qvel[free.dofadr[0]:free.dofadr[0] + 2], atol=1e-12)


def test_fell_off_geometry():
    hx, hy = C.table_half
    top = C.table_height
    on = [0.0, 0.0, top + 0.05]
    cases = {
        "centre": (on, False), "near +x edge": ([hx - 1e-6, 0, top + 0.05], False),
        "corner inside": ([hx - 0.01, -hy + 0.01, top + 0.05], False),
        "past +x": ([hx + 1e-6, 0, top + 0.05], True), "past -x": ([-hx - 0.01, 0, top + 0.05], True),
        "past +y": ([0, hy + 0.01, top + 0.05], True), "past -y": ([0, -hy - 0.01, top + 0.05], True),
        "below the top": ([0, 0, top - 1e-6], True), "on the floor": ([0.2, 0.1, 0.05], True),
    }
    for name, (pos, expected) in cases.items():
        assert fell_off(pos) == expected, name
    batch = np.array([c[0] for c in cases.values()])
    np.testing.assert_array_equal(fell_off(batch), [c[1] for c in cases.values()])


def test_same_seed_same_episodes_any_thread_count():
    """Bit-identical obs, rewards and dones across 1 and 2 threads, over episodes that end
    by time and by falls and are reset; another seed starts elsewhere."""
    config = TwoRobotConfig(max_steps=150)
    actions = explore(5, 600, 8, hold=20)
    one = run(TwoRobot(config, scenes=8, seed=7, nthread=1), actions)
    two = run(TwoRobot(config, scenes=8, seed=7, nthread=2), actions)
    assert (one[1][..., 0] == 1).any() and (one[2] & (one[1][..., 0] < 0)).any()  # falls and time-outs
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a, b)
    other = TwoRobot(config, scenes=8, seed=8, nthread=1).obs()
    assert not np.array_equal(other[:, 0, 16:18], one[0][0, :, 0, 16:18])


def test_reset_mask_resets_only_its_scenes():
    """Masked scenes start their next episode, the draw of (seed, scene, 1) whatever the
    others did; the rest keep their state and clock."""
    env = TwoRobot(scenes=4, seed=4, nthread=1)
    for a in explore(2, 30, 4):
        env.step(a)
    before, state = env.obs(), env.batch.state.copy()
    mask = np.array([True, False, True, False])
    after = env.reset(mask)
    fresh = TwoRobot(scenes=4, seed=4, nthread=1)
    second = fresh.reset()  # every scene's second episode
    np.testing.assert_array_equal(after[mask], second[mask])
    np.testing.assert_array_equal(after[~mask], before[~mask])
    np.testing.assert_array_equal(env.batch.state[~mask], state[~mask])
    np.testing.assert_array_equal(env.t, [0, 30, 0, 30])
    np.testing.assert_array_equal(env.episodes, [2, 1, 2, 1])
    assert np.all(after[mask][..., [3, 4, 5, 9, 10, 11, 19, 20]] == 0)  # at rest


def test_starts_are_clear_of_the_arms():
    """Over 200 starts the object rests on the platform touching nothing but it."""
    env = TwoRobot(scenes=200, seed=9, nthread=2)
    m, platform = env.model, env.model.geom("platform").id
    for i in range(env.scenes):
        d = env.batch.get_data(i)
        mujoco.mj_forward(m, d)
        assert {frozenset((c.geom1, c.geom2)) for c in d.contact[:d.ncon]} <= {
            frozenset((platform, m.geom("object").id))}
    assert not fell_off(env.sensordata[:, env.object_pos_idx]).any()


@pytest.mark.parametrize("task,agents", [("coop", ("left", "right")), ("push_keep", ("pusher", "keeper"))])
def test_spec_matches_the_observation(task, agents):
    env = TwoRobot(TwoRobotConfig(task=task), scenes=2, seed=0, nthread=1)
    spec = env.spec
    assert isinstance(spec, EnvSpec) and spec.agents == agents
    assert (spec.obs_dim, spec.action_dim, spec.model_features, spec.offset_features) == (21, 2, 21, ())
    obs, rewards, dones = env.step(np.zeros((2, 2, 2)))
    assert obs.shape == (2, 2, spec.obs_dim) and rewards.shape == (2, 2) and dones.shape == (2,)
    position = list(spec.position)
    np.testing.assert_array_equal(obs[:, 0, position], env.batch.sensor("left_hand_pos").data[:, :2])
    np.testing.assert_array_equal(obs[:, 1, position], env.batch.sensor("right_hand_pos").data[:, :2])


def test_max_step_holds_on_random_episodes():
    """The energy bound on a hand's step holds on random torques: the exploration policy's
    (held 5 steps) and bang-bang torques held 50 steps, the most violent; the largest step
    seen is about three quarters of the bound."""
    env = TwoRobot(scenes=32, seed=11, nthread=2)
    rng = np.random.default_rng(3)
    bang = np.repeat(rng.choice([-1.0, 1.0], (40, 32, 2, 2)), 50, axis=0)
    largest = 0.0
    for actions in (explore(3, 2000, 32), bang):
        env.reset()
        obs, _, dones = run(env, actions)
        moved = np.linalg.norm(np.diff(obs[..., 12:14], axis=0), axis=-1)[~dones]  # not across resets
        largest = max(largest, moved.max())
    assert 0.5 * env.spec.max_step[0] < largest <= env.spec.max_step[0]


def test_the_model_keeps_to_what_mjx_supports():
    """MJX (mujoco-mjx 4.0.1 is not published, so it cannot be installed beside our pin) lacks
    cylinder collisions and PGS and takes condim 1, 3, 4 or 6: checked on the compiled model."""
    m = build_model()
    assert mujoco.mjtGeom.mjGEOM_CYLINDER not in set(m.geom_type)
    assert set(m.geom_condim) <= {1, 3, 4, 6} and m.opt.solver != mujoco.mjtSolver.mjSOL_PGS


def test_package_data_and_config_drive_the_scene(tmp_path):
    """The template ships with the package: setuptools' build of it (pyproject's package
    data) holds it, and the env builds from that built package's path alone. Every
    placeholder is filled from the config, and a changed constant changes the scene."""
    pytest.importorskip("setuptools")
    root = Path(__file__).parent.parent
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(root / name, tmp_path)
    shutil.copytree(root / "src", tmp_path / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    build = [sys.executable, "-c", "import setuptools; setuptools.setup()", "-q", "build_py", "-d", "out"]
    subprocess.run(build, cwd=tmp_path, check=True, capture_output=True)
    probe = ("import matsm, importlib.resources as r; from matsm.envs.two_robot import TwoRobot; TwoRobot(); "
             "print(matsm.__file__, r.files('matsm.envs').joinpath('assets/two_robot.xml'))")
    where = subprocess.run([sys.executable, "-c", probe], env={**os.environ, "PYTHONPATH": str(tmp_path / "out")},
                           check=True, capture_output=True, text=True).stdout.split()
    assert all(w.startswith(str(tmp_path / "out")) for w in where)
    assert "$" not in scene_xml()
    changed = dataclasses.replace(C, table_half=(0.6, 0.4), gear=2.0, timestep=0.004, object_mass=0.5)
    m = build_model(changed)
    np.testing.assert_allclose(m.geom("platform").size[:2], (0.6, 0.4))
    np.testing.assert_allclose(m.actuator_gear[:, 0], 2.0)
    assert m.opt.timestep == 0.004 and math.isclose(m.body("object").mass[0], 0.5)
    assert m.opt.solver != mujoco.mjtSolver.mjSOL_PGS and m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    assert set(m.geom_condim[m.geom_contype > 0]) <= {1, 3, 4, 6}
    assert mujoco.mjtGeom.mjGEOM_CYLINDER not in m.geom_type


@pytest.mark.parametrize("bad", [dict(gear=-1.0), dict(table_half=(0.5, 0.0)), dict(link_lengths=(0.3,)),
                                 dict(task="chase"), dict(max_steps=0), dict(start_margin=0.01),
                                 dict(start_angle=0.5), dict(elbow_limit=3.5)])
def test_config_refuses_nonsense(bad):
    with pytest.raises(ValueError):
        TwoRobotConfig(**bad)


def test_host_env_is_one_scene():
    host = TwoRobotHost(seed=6)
    assert isinstance(host, HostEnv) and (host.num_agents, host.max_steps) == (2, C.max_steps)
    assert host.spec == TwoRobot(scenes=1, seed=6).spec
    same = TwoRobot(scenes=1, seed=6, nthread=1)
    np.testing.assert_array_equal(host.observe(), same.obs()[0])
    for a in explore(4, 20, 1):
        host.step(a[0], key=None)
        obs, rewards, _ = same.step(a)
    np.testing.assert_array_equal(host.observe(), obs[0])
    np.testing.assert_array_equal(host.rewards, rewards[0])
    host.restart_clock()
    assert host.env.t[0] == 0 and host.observe().shape == (2, 21)


def test_explore_holds_uniform_torques():
    """Uniform in [-1, 1], held 5 steps; the policy's decision is one such hold."""
    actions = explore(0, 23, 3, hold=5)
    assert actions.shape == (23, 3, 2, 2) and np.abs(actions).max() <= 1
    blocks = actions[:20].reshape(4, 5, 3, 2, 2)
    np.testing.assert_array_equal(blocks, np.broadcast_to(blocks[:, :1], blocks.shape))
    assert not np.array_equal(actions[0], actions[5])
    np.testing.assert_array_equal(actions, explore(0, 23, 3, hold=5))


def test_collected_exploration_data_are_episodes_of_the_env(tmp_path):
    """``collect_host``: episodes that end where the object fell (+1) or at the step
    limit, padded after their end, starting where the env's seeded resets start, the same
    for the same seed; the CLI writes them and the models' windows stay inside them."""
    from matsm.cli import main
    from matsm.data import Segments, collect_host, load

    data = collect_host("two_robot_coop", 6, 2000, seed=3, scenes=4, progress=False)
    d = data.grid()
    assert d.obs.shape == (6, 2001, 2, 21) and data.spec == TwoRobot(scenes=1).spec
    assert data.obs.shape == (data.lengths.sum() + 6, 2, 21)
    assert 0 < np.sum(data.lengths < 2000) < 6, "some episodes end early, where the object fell"
    np.testing.assert_array_equal(d.obs[:4, 0], TwoRobot(scenes=4, seed=3).reset().astype(np.float32))
    for e, n in enumerate(data.lengths):
        fell = n < 2000
        assert d.dones[e, n - 1].all() and not d.dones[e, :n - 1].any()
        np.testing.assert_allclose(d.rewards[e, n - 1], 1.0 if fell else -0.005)
        np.testing.assert_allclose(d.rewards[e, :n - 1], -0.005)
        assert not d.actions[e, n:].any() and not d.obs[e, n + 1:].any()
        if not fell:  # still over the platform at the end
            assert not fell_off(np.r_[d.obs[e, n, 0, 16:18], 1.0])
    n = data.lengths[0] // 5 * 5
    held = d.actions[0, :n].reshape(-1, 5, 2, 2)  # each draw held 5 steps
    np.testing.assert_array_equal(held, np.broadcast_to(held[:, :1], held.shape))
    again = collect_host("two_robot_coop", 6, 2000, seed=3, scenes=4, progress=False)
    np.testing.assert_array_equal(again.obs, data.obs)
    out = tmp_path / "tr.npz"
    assert main(["collect", "two_robot_push_keep", "--episodes", "2", "--steps", "60", "--out", str(out),
                 "--quiet"]) == 0
    loaded = load(out)
    assert loaded.meta["env"] == "two_robot_push_keep" and loaded.agents == ["pusher", "keeper"]
    np.testing.assert_allclose(loaded.rewards[..., 1], -loaded.rewards[..., 0])
    seg = Segments(data, horizon=20, joint=True)
    w = np.asarray(seg.windows)
    start = w[:, 1] - data.first[w[:, 0]]
    assert np.all(start >= 0) and np.all(start + 40 <= data.lengths[w[:, 0]])
