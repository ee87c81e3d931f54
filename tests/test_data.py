"""Exploration policy, collection, dataset files and segment windows."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from matsm.data import DatasetError, Segments, collect, load, save
from matsm.data import dataset as dataset_module
from matsm.envs import ExplorationPolicy, make


@pytest.fixture(scope="module")
def small():
    return collect("predator_prey", 40, 30, seed=5, progress=False)


def test_policy_pushes_five_steps_then_coasts_then_turns(small):
    u = small.grid().actions[:, :, 0]  # [E, T, 2], the predator
    norm = np.linalg.norm(u, axis=-1)
    assert set(np.round(np.unique(norm), 6)) <= {0.0, 1.0}
    pushing = norm > 0.5
    for e in range(small.episodes):
        runs = np.diff(np.flatnonzero(np.diff(np.r_[0, pushing[e], 0])))[::2]  # lengths of push runs
        assert np.all(runs[1:-1] == 5), runs  # interior runs are whole pushes
        starts = np.flatnonzero(np.diff(np.r_[0, pushing[e]]) == 1)
        starts = starts[1:] if pushing[e, 0] else starts  # the episode may begin mid-push
        for s in starts:  # one direction per push
            push = u[e, s:s + 5][pushing[e, s:s + 5]]
            np.testing.assert_allclose(push, np.broadcast_to(u[e, s], push.shape))
        assert np.all(np.diff(starts) % 10 == 0), "a push starts every 10 steps"


def test_random_coasts_last_zero_to_five_steps_and_break_the_phase():
    d = collect("predator_prey", 200, 50, seed=2, policy=ExplorationPolicy(random_coast=True), progress=False)
    actions = d.grid().actions
    pushing = np.linalg.norm(actions, axis=-1) > 0.5  # [E, T, A]
    gaps, pushes, back_to_back = [], [], 0
    for e in range(d.episodes):
        for a in range(2):
            p = pushing[e, :, a]
            edges = np.flatnonzero(np.diff(np.r_[0, p, 0]))
            runs = np.diff(edges)  # push, coast, push, ... lengths
            pushes += list(runs[::2][1:-1])
            gaps += list(runs[1::2][:-1])
            u = actions[e, :, a]
            turns = np.flatnonzero(np.any(np.abs(np.diff(u, axis=0)) > 1e-6, -1) & p[1:] & p[:-1])
            back_to_back += len(turns)
    assert set(np.unique(gaps)) == {1, 2, 3, 4, 5}  # coasts of 0 join two pushes into one run
    assert np.all(np.asarray(pushes) % 5 == 0)  # whole pushes, some back to back
    assert back_to_back > 100, "a push follows a push in a new direction, with no coast"
    phase = np.flatnonzero(np.diff(np.r_[0, pushing[0, :, 0]]) == 1)
    assert np.any(np.diff(phase) % 10 != 0), "the push/coast cycle is not locked to 10 steps"


def test_corner_pushes_are_full_throttle_in_every_component_of_any_action_size():
    """With directions "corners" a push sets every action component to +-1, held for the push,
    every corner drawn; it still coasts at 0. A unit direction of 5 components pushes
    JaxMARL's MPE particle far less hard (its force: the differences of component pairs)."""
    policy = ExplorationPolicy(directions="corners")
    ps = policy.init(jax.random.PRNGKey(0), 3, 5)
    seen, act = [], jax.jit(policy.act)
    for t in range(1200):
        u, ps = act(jax.random.PRNGKey(t), ps, np.zeros((3, 2), np.float32))
        seen.append(np.asarray(u))
    u = np.concatenate(seen)
    pushing = np.abs(u).max(-1) > 0
    assert 0.4 < pushing.mean() < 0.6  # 5 steps pushing, 5 coasting
    np.testing.assert_array_equal(np.abs(u[pushing]), 1.0)
    assert len(np.unique(u[pushing], axis=0)) == 32, "every corner of [-1, 1]^5"

    def force(u):  # MPE's: [0, 1]^5 actions (no-op, left, right, down, up) -> (right - left, up - down)
        box = (u + 1) / 2
        return np.linalg.norm(np.stack([box[..., 2] - box[..., 1], box[..., 4] - box[..., 3]], -1), axis=-1)
    unit = ExplorationPolicy().draw(jax.random.PRNGKey(1), 4000, 5)
    corner = policy.draw(jax.random.PRNGKey(1), 4000, 5)
    assert force(np.asarray(corner)).mean() > 1.5 * force(np.asarray(unit)).mean()
    with pytest.raises(ValueError, match="unknown directions 'cube'"):
        ExplorationPolicy(directions="cube")
    with pytest.raises(ValueError, match="corners are not unit"):
        ExplorationPolicy(directions="corners", toward_other=1.0)


def test_box_bumper_directions_lean_towards_the_other_agent():
    def mean_cos(env_name, policy):
        d = collect(env_name, 200, 50, seed=1, policy=policy, progress=False)
        pos, u = d.step_obs()[..., :2], d.actions
        to_other = pos[:, ::-1] - pos
        push = np.linalg.norm(u, axis=-1) > 0.5
        cos = np.sum(u * to_other, -1) / (np.linalg.norm(to_other, axis=-1) + 1e-9)
        return cos[push].mean()
    assert mean_cos("box_bumper", ExplorationPolicy(toward_other=1.0)) > 0.5
    assert mean_cos("box_bumper", None) > 0.4  # the paper's: biased, then along an axis
    assert abs(mean_cos("box_bumper", ExplorationPolicy())) < 0.1


def test_box_bumper_pushes_along_the_axes():
    u = collect("box_bumper", 50, 30, seed=2, progress=False).actions.reshape(-1, 2)
    push = u[np.linalg.norm(u, axis=-1) > 0.5]
    np.testing.assert_array_equal(np.sort(np.abs(push), -1), np.broadcast_to([0.0, 1.0], push.shape))
    assert len(np.unique(push, axis=0)) == 4


@pytest.mark.defaults  # bit for bit with XLA's default CPU emitters: the tests' older ones round by batch shape
def test_same_seed_same_data_whatever_the_chunking():
    a, b = (collect("predator_prey", 40, 30, seed=5, chunk=c, progress=False) for c in (8192, 7))
    assert a.meta == b.meta
    for key in ("obs", "actions", "rewards", "dones"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    more = collect("predator_prey", 50, 30, seed=5, progress=False)
    np.testing.assert_array_equal(more.grid().obs[:40], a.grid().obs)
    other = collect("predator_prey", 40, 30, seed=6, progress=False)
    assert not np.allclose(other.obs, a.obs)


def test_collected_data_replays_in_the_environment(small):
    """Stepping the env from a recorded state with the recorded actions gives the next obs."""
    from matsm.envs import make_from_dict
    env = make_from_dict("predator_prey", small.meta["env_config"])
    e, t = 3, 12
    g = small.grid()
    pos, vel = g.obs[e, t, :, :2], g.obs[e, t, :, 2:4]
    new_pos, new_vel = env.step_physics(jnp.asarray(pos), jnp.asarray(vel), jnp.asarray(g.actions[e, t]))
    np.testing.assert_allclose(new_pos, g.obs[e, t + 1, :, :2], atol=1e-6)
    np.testing.assert_allclose(new_vel, g.obs[e, t + 1, :, 2:4], atol=1e-6)
    d = np.linalg.norm(g.obs[e, t + 1, 0, :2] - g.obs[e, t + 1, 1, :2])
    np.testing.assert_allclose(g.rewards[e, t], [-d, d], rtol=1e-5)
    assert g.dones[:, -1].all() and not g.dones[:, :-1].any()


def test_dataset_round_trip_and_metadata(small, tmp_path):
    path = save(tmp_path / "sub" / "d.npz", small)
    back = load(path)
    for key in ("obs", "actions", "rewards", "dones", "lengths"):
        np.testing.assert_array_equal(getattr(back, key), getattr(small, key))
    assert back.meta == json.loads(json.dumps(small.meta))
    assert back.meta["env"] == "predator_prey" and back.source["seed"] == 5
    assert back.meta["env_config"]["wall"]["half"] == [0.2, 0.5]
    assert back.source == {"kind": "exploration", "seed": 5, "policy": back.source["policy"]}
    assert back.source["policy"]["push_steps"] == 5
    assert back.spec == make("predator_prey").spec and back.spec.offset_features == (0, 1)
    assert [p.name for p in path.parent.iterdir()] == ["d.npz"], "no temporary file left"


def test_interrupted_write_leaves_nothing_that_looks_complete(small, tmp_path, monkeypatch):
    target = tmp_path / "d.npz"
    save(target, small)
    before = target.read_bytes()

    def dying_savez(f, **arrays):
        f.write(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt
    monkeypatch.setattr(dataset_module.np, "savez", dying_savez)
    with pytest.raises(KeyboardInterrupt):
        save(target, small)
    assert target.read_bytes() == before, "the old file is untouched"
    assert [p.name for p in tmp_path.iterdir()] == ["d.npz"]
    with pytest.raises(KeyboardInterrupt):
        save(tmp_path / "new.npz", small)
    assert not (tmp_path / "new.npz").exists()


@pytest.mark.parametrize(("damage", "message"), [
    (lambda d: d.obs.__setitem__((33, 0, 3), np.nan),
     r"obs has 1 non-finite values, the first at index \(33, 0, 3\)"),
    (lambda d: setattr(d, "actions", d.actions[:-1]), "actions has shape"),
    (lambda d: setattr(d, "rewards", d.rewards.astype(np.float64)), "rewards should be a float32 array"),
    (lambda d: d.meta.__setitem__("schema_version", 99), "schema version 99"),
    (lambda d: d.meta.pop("source"), "metadata lacks source"),
    (lambda d: d.meta.__setitem__("env", "tag"), "unknown environment 'tag'"),
    (lambda d: d.meta["spec"].__setitem__("agents", 2), "spec does not load"),
    (lambda d: d.meta["spec"].__setitem__("max_step", [0.1]), "spec does not load.*max_step"),
    (lambda d: d.meta["source"].__setitem__("kind", "dream"), "kind is one of"),
    (lambda d: setattr(d, "obs", d.obs[..., :5].copy()), "5 observation features"),
    (lambda d: d.lengths.__setitem__(0, 31), "obs has shape .* 1201 steps in all"),
    (lambda d: d.meta.__setitem__("steps", 29), r"lengths must lie in \[1, 29\]"),
    (lambda d: d.lengths.__setitem__(slice(0, 2), [0, 60]), "lengths must be at least 1, got 0"),
    (lambda d: d.meta.__setitem__("steps", "30"), "metadata's steps should be an integer, got '30'"),
    (lambda d: d.meta.__setitem__("steps", None), "metadata's steps should be an integer, got None"),
    (lambda d: d.meta.__setitem__("steps", 1e30), "metadata's steps should be an integer, got 1e"),
    (lambda d: d.meta.__setitem__("schema_version", "3"), "metadata's schema_version should be an integer, got '3'"),
    (lambda d: d.dones.__setitem__((3, 1), True), "dones ends an episode before its last step .*first at step 3"),
])
def test_loading_names_the_problem(small, tmp_path, damage, message):
    import copy
    bad = copy.deepcopy(small)
    damage(bad)
    path = tmp_path / "bad.npz"
    arrays = {k: getattr(bad, k) for k in ("obs", "actions", "rewards", "dones", "lengths")}
    np.savez(path, meta=np.array(json.dumps(bad.meta)), **arrays)  # bypass save()'s own check
    with pytest.raises(DatasetError, match=message):
        load(path)


def test_a_grid_too_large_for_memory_is_refused_before_it_is_made(small, monkeypatch):
    import copy

    import matsm.io
    from matsm.data.dataset import MAX_STEPS

    bad = copy.deepcopy(small)
    bad.meta["steps"] = MAX_STEPS  # the longest an episode may be: an integer, and lengths fit it
    assert bad.validate() is bad
    monkeypatch.setattr(matsm.io, "memory", lambda: 2 ** 30)  # a machine of 1 GiB, whatever this one has
    with pytest.raises(DatasetError, match=r"up to 10,000,000 steps .* would take .* GiB, more than"):
        bad.grid()


def test_loading_junk_or_missing_files(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"not a zip at all")
    with pytest.raises(DatasetError, match="not an .npz archive"):
        load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(DatasetError, match="missing obs"):
        load(tmp_path / "other.npz")
    with pytest.raises(DatasetError, match="no such file"):
        load(tmp_path / "absent.npz")


def naive_window(data, e, t0, agent, horizon, features=6):
    """The definition, one sample at a time."""
    g = data.grid()
    steps = np.concatenate([g.obs[e, t0:t0 + 2 * horizon, agent, :features],
                            g.actions[e, t0:t0 + 2 * horizon, agent]], -1).copy()
    steps[:, :2] -= steps[0, :2]
    return steps[:horizon], steps[horizon:]


def test_windows_never_cross_an_episodes_end(small):
    """Episodes that end early (as MADDPG's do) give windows only inside themselves."""
    from matsm.data import Dataset

    lengths = np.full(small.episodes, 30)
    lengths[[1, 4]] = [25, 19]  # 19 < 2H: no window at all
    short = Dataset.from_grid(*small.grid(), lengths, small.meta).validate()
    seg = Segments(short, horizon=10, episodes=np.arange(6))
    w = np.asarray(seg.windows)
    per_episode = np.bincount(w[:, 0], minlength=6) // 2
    np.testing.assert_array_equal(per_episode, [11, 6, 11, 11, 0, 11])
    start = w[:, 1] - short.first[w[:, 0]]
    assert np.all(start >= 0) and np.all(start + 20 <= short.lengths[w[:, 0]])
    past, _ = seg.batch(np.flatnonzero(w[:, 0] == 5)[:1])  # episode 5's first window, after the short ones
    np.testing.assert_allclose(past[0], naive_window(small, 5, 0, 0, 10)[0], atol=1e-6)
    full = np.asarray(Segments(small, horizon=10, episodes=np.arange(6)).windows)
    np.testing.assert_array_equal(w[w[:, 0] == 0], full[full[:, 0] == 0])  # same order as before


def test_segment_batches_match_the_definition(small):
    seg = Segments(small, horizon=10)
    assert len(seg) == small.episodes * (30 - 20 + 1) * 2 and seg.channels == 8
    idx = seg.order(seed=0)[:64]
    past, future = seg.batch(jnp.asarray(idx))
    assert past.shape == future.shape == (64, 10, 8)
    for b, i in enumerate(idx):
        e, row, agent = np.asarray(seg.windows[i])
        want_past, want_future = naive_window(small, e, row - small.first[e], agent, 10)
        np.testing.assert_allclose(past[b], want_past, atol=1e-6)
        np.testing.assert_allclose(future[b], want_future, atol=1e-6)
    np.testing.assert_array_equal(past[:, 0, :2], 0.0)  # offset by the window's first position


def test_segment_shuffles_are_deterministic_and_epochs_cover_windows(small):
    seg = Segments(small, horizon=10, episodes=np.arange(10))
    np.testing.assert_array_equal(seg.order(3), seg.order(3))
    assert not np.array_equal(seg.order(3), seg.order(4))
    epoch = np.asarray(seg.epoch(batch_size=16, seed=0))
    assert epoch.shape == (len(seg) // 16, 16) and len(np.unique(epoch)) == epoch.size
    assert int(seg.windows[:, 0].max()) == 9


def test_joint_segments_keep_both_agents_side_by_side():
    data = collect("box_bumper", 6, 25, seed=0, progress=False)
    seg = Segments(data, horizon=10, joint=True)
    assert len(seg) == 6 * 6
    past, future = seg.batch(jnp.arange(len(seg)))
    assert past.shape == (36, 10, 2, 10)
    e, row = np.asarray(seg.windows[7, :2])
    t0 = row - data.first[e]
    np.testing.assert_allclose(future[7, :, 1, :8], data.grid().obs[e, t0 + 10:t0 + 20, 1], atol=1e-6)  # no offset
    with pytest.raises(ValueError, match="at least 60 steps"):
        Segments(data, horizon=30)


def test_segments_refuse_indices_out_of_range(small):
    with pytest.raises(ValueError, match="episodes must be indices"):
        Segments(small, 5, episodes=[7, 40])
    with pytest.raises(ValueError, match="episodes must be indices"):
        Segments(small, 5, episodes=[-1])
    seg = Segments(small, 5)
    with pytest.raises(IndexError, match="window indices"):
        seg.batch(np.array([len(seg)]))
