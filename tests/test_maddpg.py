"""MADDPG: its pieces against hand computations, learning a task of known optimum, the replay
data as a dataset, and exact resume (in process and after SIGKILL)."""

import dataclasses
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from matsm.baselines import maddpg_run
from matsm.baselines.maddpg import MADDPG, Buffer, MADDPGConfig
from matsm.baselines.maddpg_run import MADDPGRun, MADDPGRunConfig, train
from matsm.baselines.replay import replay_dataset
from matsm.config import ConfigError
from matsm.data import Segments
from matsm.envs.base import Box, MultiAgentEnv, State
from matsm.folder import TrainError

BEST = jnp.array([[0.5, -0.3], [-0.6, 0.2]])  # the bandit's optimal actions of agents 0 and 1


class Bandit(MultiAgentEnv):
    """A one-step cooperative game: both agents get -(|a_0 - BEST_0|^2 + |a_1 - BEST_1|^2), and
    the episode ends (terminally: before max_steps)."""

    agents = ["a", "b"]
    max_steps = 2

    def __init__(self):
        self.observation_spaces = {a: Box(-1.0, 1.0, (3,)) for a in self.agents}
        self.action_spaces = {a: Box(-1.0, 1.0, (2,)) for a in self.agents}

    def reset(self, key):
        state = State(done=jnp.array(False), step=jnp.array(0, jnp.int32))
        return self.get_obs(state), state

    def get_obs(self, state):
        return {a: jnp.array([1.0, float(i), 0.0]) for i, a in enumerate(self.agents)}

    def step_env(self, key, state, actions):
        err = sum(jnp.sum(jnp.square(actions[a] - BEST[i])) for i, a in enumerate(self.agents))
        state = State(done=jnp.array(True), step=state.step + 1)
        dones = {a: jnp.array(True) for a in self.agents} | {"__all__": jnp.array(True)}
        return self.get_obs(state), state, {a: -err for a in self.agents}, dones, {}


def mlp(params, x):
    """A flax MLP's forward pass by hand (relu hidden layers)."""
    layers = [params["params"][k] for k in sorted(params["params"], key=lambda k: int(k.split("_")[1]))]
    for i, layer in enumerate(layers):
        x = x @ layer["kernel"] + layer["bias"]
        x = np.maximum(x, 0) if i < len(layers) - 1 else x
    return x


def test_the_critic_target_and_the_soft_update_match_a_hand_computation():
    alg = MADDPG(MADDPGConfig(hidden=(8, 8), gamma=0.9, tau=0.2), agents=2, obs_dim=3, low=(-1.0, 0.0),
                 high=(1.0, 2.0))
    learner = jax.jit(alg.init)(jax.random.PRNGKey(0))
    learner = learner.replace(critic_target=jax.tree.map(lambda x: x + 0.1, learner.critic_target),
                              actor_target=jax.tree.map(lambda x: x - 0.05, learner.actor_target))
    rng = np.random.default_rng(0)
    batch = {"obs": rng.normal(size=(5, 2, 3)), "actions": rng.uniform(size=(5, 2, 2)),
             "rewards": rng.normal(size=(5, 2)), "next_obs": rng.normal(size=(5, 2, 3)),
             "terminal": np.array([0, 1, 0, 0, 1], bool)}
    batch = {k: jnp.asarray(v, jnp.float32 if v.dtype != bool else bool) for k, v in batch.items()}
    at = lambda tree, i: jax.tree.map(lambda x: np.asarray(x[i], np.float64), tree)  # noqa: E731
    target = jax.jit(alg.target, static_argnums=1)
    for i in range(2):
        nxt = np.stack([np.array([-1.0, 0.0]) + (np.tanh(mlp(at(learner.actor_target, j), np.asarray(
            batch["next_obs"][:, j], np.float64))) + 1) * np.array([2.0, 2.0]) / 2 for j in range(2)], 1)
        x = np.concatenate([np.asarray(batch["next_obs"]).reshape(5, -1), nxt.reshape(5, -1)], -1)
        q = mlp(at(learner.critic_target, i), x)[:, 0]
        y = np.asarray(batch["rewards"][:, i]) + 0.9 * (1 - np.asarray(batch["terminal"])) * q
        np.testing.assert_allclose(target(learner, i, batch), y, rtol=1e-5, atol=1e-5)
    mixed = jax.jit(alg.soft_update)(learner)
    for new, old, online in zip(*(jax.tree.leaves(t) for t in (mixed.critic_target, learner.critic_target,
                                                                 learner.critic))):
        np.testing.assert_allclose(new, 0.8 * np.asarray(old) + 0.2 * np.asarray(online), rtol=1e-6)


def test_the_ring_buffer_keeps_the_latest_transitions():
    buf = Buffer.empty(5, agents=1, obs_dim=1, action_dim=1)
    for start in (0, 3, 6):
        n = 3
        items = {"obs": jnp.arange(start, start + n, dtype=jnp.float32).reshape(n, 1, 1),
                 "actions": jnp.zeros((n, 1, 1)), "rewards": jnp.zeros((n, 1)), "next_obs": jnp.zeros((n, 1, 1)),
                 "terminal": jnp.zeros(n, bool)}
        buf = buf.add(items)
    assert int(buf.size) == 5 and int(buf.pos) == 4
    assert sorted(np.asarray(buf.data["obs"]).ravel().tolist()) == [4, 5, 6, 7, 8]
    drawn = np.asarray(buf.sample(jax.random.PRNGKey(0), (2000,))["obs"]).ravel()
    assert set(drawn.tolist()) == {4, 5, 6, 7, 8} and np.bincount(drawn.astype(int))[4:].min() > 300


def test_maddpg_learns_the_optimum_of_a_one_step_game(tmp_path, monkeypatch):
    monkeypatch.setattr(maddpg_run, "make_env", lambda cfg, **_: Bandit())
    cfg = MADDPGRunConfig(out=str(tmp_path / "bandit"), env="bandit", max_steps=1, steps=10_000, scenes=20,
                          checkpoint_every=10_000, log_every=2000, named=(), names=(), replay=False,
                          maddpg=MADDPGConfig(hidden=(32, 32), learning_rate=3e-3, batch_size=64, updates=20,
                                              learning_starts=500, noise=0.3, buffer=10_000))
    run = train(cfg, progress=False)
    alg, actor = maddpg_run.load_policy(run)
    actions = alg.policy(actor, jnp.stack([Bandit().get_obs(None)[a] for a in Bandit.agents]))
    np.testing.assert_allclose(actions, BEST, atol=0.05)


def test_a_diverging_maddpg_stops_at_its_first_non_finite_record_and_keeps_its_finite_checkpoints(tmp_path,
                                                                                                  monkeypatch):
    """The bandit at learning rate 1e30: its losses turn NaN once learning starts; the run stops
    in one line naming the last good checkpoint, every saved policy and checkpoint is finite,
    and metrics.jsonl is valid JSON (the NaN written as "nan") that still holds the losses."""
    from matsm.folder import TrainError

    monkeypatch.setattr(maddpg_run, "make_env", lambda cfg, **_: Bandit())
    cfg = MADDPGRunConfig(out=str(tmp_path / "bandit"), env="bandit", max_steps=1, steps=4000, scenes=20,
                          checkpoint_every=1000, log_every=1000, named=(2000,), names=("short",), replay=False,
                          maddpg=MADDPGConfig(hidden=(8, 8), learning_rate=1e30, batch_size=64, updates=2,
                                              learning_starts=1500, buffer=4000))
    with pytest.raises(TrainError, match=r"step 2000: .* not finite; training stopped, the last good "
                                         r"checkpoint is step 1000 in .*bandit"):
        train(cfg, progress=False)
    run = MADDPGRun.open(cfg.out)
    assert run.latest() == 1000 and run.latest("policies") == 1000  # not the NaN policy named at 2000
    assert bool(maddpg_run.finite(saved_state(run)["learner"]))

    def strict(line):
        return json.loads(line, parse_constant=lambda c: pytest.fail(f"bare {c} in metrics.jsonl"))
    records = [strict(line) for line in (tmp_path / "bandit" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records] == [1000, 2000]
    assert "critic_loss/a" not in records[0]  # no loss before learning starts
    assert records[1]["critic_loss/a"] in ("nan", "inf") and records[1]["return/a"] == "nan"


def tiny(out, env="predator_prey", **fields):
    """Rounds of 20 updates on batches of 256: slow enough (some 10 ms) for a kill to land mid-run."""
    maddpg = MADDPGConfig(hidden=(32, 32), batch_size=256, updates=20, buffer=10_000, learning_starts=300)
    base = dict(out=str(out), env=env, max_steps=50 if env == "predator_prey" else 120, steps=8000, scenes=10,
                checkpoint_every=1000, log_every=1000, named=(2000,), names=("short",), maddpg=maddpg)
    return MADDPGRunConfig(**(base | fields))


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """An uninterrupted tiny predator-prey run (its buffer holds every transition)."""
    return train(tiny(tmp_path_factory.mktemp("maddpg") / "straight"), progress=False)


def saved_state(run: MADDPGRun):
    cfg = run.cfg
    env = maddpg_run.make_env(cfg)
    alg = maddpg_run.algorithm(cfg, env)
    play = maddpg_run.stepper(env, alg, cfg.scenes, alg.cfg.round // cfg.scenes)
    return run.restore(maddpg_run.initial_state(cfg, alg, play))


def assert_same(a, b):
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.defaults  # bit for bit with XLA's default CPU emitters (the tests' older ones round an ulp apart)
@pytest.mark.xdist_group("maddpg")
def test_the_replay_dataset_up_to_a_step_is_what_the_buffer_had_seen(straight, tmp_path):
    state = saved_state(straight)  # at the end, 8000 steps; the buffer holds all of them
    data = replay_dataset(straight, "short")
    assert data.source == {"kind": "maddpg", "run": str(straight.out), "step": 2000, "seed": 0, "scenes": 10}
    assert int(data.lengths.sum()) == 2000 and data.episodes == 40  # 10 scenes x 50-step episodes x 4
    g = data.grid()
    valid = np.arange(data.steps)[None] < data.lengths[:, None]
    seen = np.concatenate([g.obs[:, :-1][valid].reshape(2000, -1), g.actions[valid].reshape(2000, -1),
                           g.rewards[valid], g.obs[:, 1:][valid].reshape(2000, -1)], 1)
    buf = {k: np.asarray(v)[:2000] for k, v in state["buffer"].data.items()}  # the first 2000 added
    held = np.concatenate([buf["obs"].reshape(2000, -1), buf["actions"].reshape(2000, -1), buf["rewards"],
                           buf["next_obs"].reshape(2000, -1)], 1)
    order = lambda x: x[np.lexsort(x.T[::-1])]  # noqa: E731  (the obs alone fix the order: identical)
    seen, held = order(seen), order(held)
    # obs, actions, rewards and the next observation, which the step returns (the buffer's) and the
    # next step observes (the dataset's): the same arrays, bit for bit
    np.testing.assert_array_equal(seen, held)
    assert not buf["terminal"].any()  # predator-prey ends only at its time limit: MADDPG bootstraps across
    assert (g.dones.any(-1).sum(1) == 1).all() and g.dones[:, 49].all()
    seg = Segments(data, horizon=5)
    ep, start = np.asarray(seg.windows[:, 0]), np.asarray(seg.windows[:, 1]) - data.first[seg.windows[:, 0]]
    assert (start >= 0).all() and (start + 10 <= data.lengths[ep]).all()  # windows never cross an episode's end
    assert replay_dataset(straight).source["step"] == 8000
    assert straight.cfg.step_of("short") == 2000 and straight.cfg.step_of("final") == 8000
    with pytest.raises(TrainError, match=r"no policy named '1M' \(named: .*short.*, final\)"):
        replay_dataset(straight, "1M")  # one message for an unknown name, wherever it is asked
    with pytest.raises(ConfigError, match="no policy named '1M'"):
        straight.cfg.step_of("1M")

    # a TSM trains on exactly these data (matsm maddpg-data, then data.file)
    from matsm.cli import main
    from matsm.data import load
    from matsm.models.config import DataConfig, RunConfig, TrainConfig
    from matsm.models.train import train as train_model
    from matsm.models.tsm import TSMConfig

    assert main(["maddpg-data", str(straight.out), "--upto", "short", "--out", str(tmp_path / "d.npz")]) == 0
    cfg = RunConfig(out=str(tmp_path / "tsm"), data=DataConfig(file=str(tmp_path / "d.npz")),
                    tsm=TSMConfig(latent=4, encoder_channels=(8, 8), decoder_channels=(8, 8, 8), horizon=5),
                    train=TrainConfig(epochs=1, batch_size=64, checkpoint_every=1))
    train_model(cfg, progress=False)
    assert_same(load(tmp_path / "tsm" / "data.npz").obs, data.obs)


@pytest.mark.xdist_group("maddpg")
def test_replay_files_missing_overlapping_truncated_or_stray_are_refused_before_any_data(straight, tmp_path,
                                                                                          capsys):
    """maddpg-data on a copy of the run with each fault: one line, exit 2, no dataset written."""
    import shutil

    from matsm.cli import main

    out = tmp_path / "d.npz"

    def refused(run, message, upto="short"):
        assert main(["maddpg-data", str(run), "--upto", upto, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and not out.exists(), err

    for fault in ("missing", "overlap", "truncated", "stray", "shape", "last", "swapped"):
        run = tmp_path / fault
        shutil.copytree(straight.out, run)
        replay = run / "replay"
        if fault == "missing":  # the first file: the rest would pass for steps 0 on
            (replay / "0000000000.npz").unlink()
            refused(run, "the replay data of steps 0 to 1,000 are missing (before 0000001000.npz)")
            refused(run, "are missing", upto="1000")
            with pytest.raises(TrainError, match="are missing"):  # and a resume goes on from no gap either
                train(dataclasses.replace(straight.cfg, out=str(run)), resume=True, progress=False)
            shutil.rmtree(run / "policies" / "2000")  # a resume checks the policies it has saved, too
            with pytest.raises(TrainError, match="the policies of steps 2,000 are missing"):
                train(dataclasses.replace(straight.cfg, out=str(run)), resume=True, progress=False)
        elif fault == "overlap":
            shutil.copy(replay / "0000001000.npz", replay / "0000000500.npz")
            refused(run, "the replay data of steps 500 to 1,000 are in two files (0000000500.npz and")
        elif fault == "truncated":
            data = (replay / "0000001000.npz").read_bytes()
            (replay / "0000001000.npz").write_bytes(data[: len(data) // 2])
            refused(run, "0000001000.npz: not a readable replay file")
        elif fault == "stray":
            (replay / "notes.npz").write_bytes(b"")
            refused(run, "notes.npz: not one of the run's replay files")
        elif fault == "last":  # all of them, not up to a step: the data must reach the last checkpoint
            (replay / "0000007000.npz").unlink()
            assert main(["maddpg-data", str(run), "--out", str(out)]) == 2
            assert "reach step 7,000, not the run's last checkpoint 8,000" in capsys.readouterr().err
        elif fault == "swapped":  # each file holds the steps its name says
            a, b = replay / "0000000000.npz", replay / "0000001000.npz"
            a.rename(tmp_path / "x.npz"), b.rename(a), (tmp_path / "x.npz").rename(b)
            refused(run, "0000000000.npz: holds the steps from 1,000, not from 0 (its name)")
        else:  # another run's file: 5 scenes, not 10
            with np.load(replay / "0000001000.npz") as z:
                arrays = {k: z[k][:, :5] if z[k].ndim else z[k] for k in z.files}
            np.savez(replay / "0000001000.npz", **arrays)
            refused(run, "0000001000.npz: not this run's replay file")
    refused(straight.out, "must be a positive multiple", upto="-5")


@pytest.mark.defaults
@pytest.mark.xdist_group("maddpg")
def test_a_killed_maddpg_process_resumes_to_the_same_state(straight, tmp_path):
    """SIGKILL a real `matsm maddpg` once it has written a checkpoint, resume it, compare."""
    from test_train import killed_after_a_checkpoint, to_toml

    cfg = tiny(tmp_path / "killed")
    path = tmp_path / "cfg.toml"
    path.write_text(to_toml(cfg))
    cmd = [sys.executable, "-m", "matsm.cli", "maddpg", str(path), "--quiet"]
    done = killed_after_a_checkpoint(cmd, tmp_path / "killed" / "checkpoints")
    assert done and max(done) < 8000, "killed mid-run"
    killed = train(cfg, resume=True, progress=False)  # in this process, where the fixture compiled it all
    assert_same(saved_state(straight), saved_state(killed))
    assert_same(replay_dataset(straight).obs, replay_dataset(killed).obs)


@pytest.mark.defaults
def test_an_interrupted_two_robot_run_resumes_bit_for_bit(tmp_path):
    cfg = tiny(tmp_path / "straight", env="two_robot_coop", steps=3000, maddpg=MADDPGConfig(
        hidden=(16, 16), batch_size=32, updates=2, buffer=4000, learning_starts=300))
    straight = train(cfg, progress=False)
    cfg = dataclasses.replace(cfg, out=str(tmp_path / "parts"))
    train(cfg, progress=False, stop_after=1000)
    parts = train(cfg, resume=True, progress=False)
    assert_same(saved_state(straight), saved_state(parts))
    a, b = replay_dataset(straight), replay_dataset(parts)
    assert a.episodes > 25 and (a.lengths < 120).any()  # some objects fell: episodes of every length
    assert_same({k: getattr(a, k) for k in ("obs", "actions", "rewards", "dones", "lengths")},
                {k: getattr(b, k) for k in ("obs", "actions", "rewards", "dones", "lengths")})
    for x, y in zip(*(r.out.joinpath("metrics.jsonl").read_text().splitlines() for r in (straight, parts))):
        x, y = json.loads(x), json.loads(y)
        assert x.pop("steps_per_second") > 0 and y.pop("steps_per_second") > 0 and x == y


@pytest.mark.xdist_group("maddpg")
def test_a_trained_actor_plays_in_both_runners_on_its_observations(straight):
    """The actor as an mpc policy acts on each agent's full observation (the predator's holds
    the prey's position), in the compiled runner and the host one alike."""
    from matsm.baselines.maddpg import Actor
    from matsm.envs import entry
    from matsm.envs.host import JaxHost
    from matsm.planning.episode import episode, host_episode
    from matsm.planning.policies import Explore

    alg, actor = maddpg_run.load_policy(straight, "short")
    env = maddpg_run.make_env(straight.cfg)
    policies = (Actor(alg, actor), Explore(entry("predator_prey").explore))
    obs, state = env.reset(jax.random.PRNGKey(3))
    ep = jax.jit(lambda k, s: episode(env, policies, k, s, horizon=10))(jax.random.PRNGKey(4), state)
    f = np.asarray(ep.features)
    pred_obs = np.concatenate([f[:-1, 0], f[:-1, 1, :2]], -1)  # [own pos, vel, to wall, prey pos]
    np.testing.assert_allclose(ep.actions[:, 0], alg.policy(actor, jnp.stack([pred_obs] * 2, 1))[:, 0], atol=1e-6)
    host = host_episode(JaxHost(env, state), policies, jax.random.PRNGKey(4), horizon=10)
    np.testing.assert_allclose(host.features, ep.features, atol=1e-5)
