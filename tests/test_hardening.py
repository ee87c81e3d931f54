"""Ways found to break the tool, each kept broken-proof: the command line and its files."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from matsm.cli import main
from matsm.data import DatasetError, collect, load, save
from matsm.data.dataset import Dataset


def test_argument_errors_are_one_line(capsys):
    for argv in (["collect", "predator_prey", "--episodes", "0", "--out", "x.npz"], ["nope"], ["train"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        err = capsys.readouterr().err
        assert e.value.code == 2 and err.count("\n") == 1 and ": error: " in err and "usage" not in err


def test_the_qa_sweeps_last_cases_are_one_line_before_any_work(tmp_path, capfd):
    """A plot to a file that is not a PNG; a config file that sets nothing (it would run the
    paper's full budget); a JaxMARL env with discrete actions; a render whose frames would not
    fit in memory; an OS error names the file asked for, not its temporary, and no "[Errno"."""
    if importlib.util.find_spec("jaxmarl") is None:  # not importorskip: its import would print here
        pytest.skip("jaxmarl is not installed")
    (tmp_path / "empty.toml").write_text("# nothing\n")
    cases = [(["plot", "predator_prey", "--out", str(tmp_path / "x.txt")], "plot writes a PNG; name a .png file"),
             (["train", str(tmp_path / "empty.toml")], "empty.toml sets no field"),
             (["collect", "jaxmarl:hanabi", "--out", str(tmp_path / "h.npz")],
              "jaxmarl:hanabi: agent agent_0's actions are Discrete, not a vector in a box"),
             (["render", "two_robot_coop", "--steps", "1000000000", "--out", str(tmp_path / "r.mp4")],
              "1,000,000,001 frames would take"),
             (["collect", "predator_prey", "--episodes", "2", "--quiet", "--out", "/proc/x.npz"],
              "error: /proc/x.npz: No such file or directory")]
    for argv, message in cases:
        try:
            code = main(argv)
        except SystemExit as e:  # argparse's own checks (ENV)
            code = e.code
        out, err = capfd.readouterr()
        assert code == 2 and message in err and err.count("\n") == 1 and "[Errno" not in err, err
        assert out == "", out  # JaxMARL's import prints nothing either
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.toml"]


def test_a_config_field_of_the_wrong_type_is_one_line(tmp_path, capsys):
    (tmp_path / "c.toml").write_text("out = 5\n")
    assert main(["train", str(tmp_path / "c.toml")]) == 2
    err = capsys.readouterr().err
    assert "out: expected a string" in err and err.count("\n") == 1


def test_collect_into_a_folder_fails_before_collecting(tmp_path, capsys, monkeypatch):
    import matsm.data

    monkeypatch.setattr(matsm.data, "collect", lambda *a, **k: pytest.fail("collected"))
    assert main(["collect", "predator_prey", "--out", str(tmp_path), "--quiet"]) == 2
    assert "is a folder" in capsys.readouterr().err


def test_a_dataset_without_episodes_is_refused(tmp_path, capsys):
    d = collect("predator_prey", 2, 20, 0, progress=False)
    empty = Dataset(obs=d.obs[:0], actions=d.actions[:0], rewards=d.rewards[:0], dones=d.dones[:0],
                    lengths=d.lengths[:0], meta=d.meta | {"episodes": 0})
    path = tmp_path / "empty.npz"
    np.savez(path, meta=np.array(json.dumps(empty.meta)), **{k: getattr(empty, k) for k in
                                                             ("obs", "actions", "rewards", "dones", "lengths")})
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "no data" in err and "nan" not in err.lower()


def test_a_text_file_is_not_a_dataset_and_not_called_pickled(tmp_path):
    (tmp_path / "notes.txt").write_text("some notes\n")
    with pytest.raises(DatasetError, match="not an .npz archive") as e:
        load(tmp_path / "notes.txt")
    assert "pickle" not in str(e.value)


def test_a_nonsensical_env_config_in_a_dataset_is_refused(tmp_path):
    d = collect("predator_prey", 2, 20, 0, progress=False)
    d.meta["env_config"]["predator"]["size"] = -0.1
    path = tmp_path / "bad.npz"
    np.savez(path, meta=np.array(json.dumps(d.meta)), **{k: getattr(d, k) for k in
                                                         ("obs", "actions", "rewards", "dones", "lengths")})
    with pytest.raises(DatasetError, match="environment config does not load.*size"):
        load(path)


def test_eval_model_on_an_untrained_run_leaves_it_as_it_was(tmp_path, capsys):
    from matsm.models.config import RunConfig
    from matsm.models.run import Run

    run = Run.start(RunConfig(out=str(tmp_path / "r")), resume=False)
    before = sorted(p.name for p in run.out.iterdir())
    assert main(["eval-model", str(run.out), str(run.out), "--out", str(tmp_path / "e")]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    assert sorted(p.name for p in run.out.iterdir()) == before and not run.ckpt_dir.exists()


def test_eval_model_refuses_either_runs_training_seed(tmp_path, capsys):
    from dataclasses import replace

    from matsm.models.config import DataConfig, RunConfig
    from matsm.models.run import Run

    tsm = Run.start(RunConfig(out=str(tmp_path / "tsm"), data=DataConfig(seed=1)), resume=False)
    ss = Run.start(RunConfig(out=str(tmp_path / "ss"), model="single_step", data=replace(DataConfig(), seed=7)),
                   resume=False)
    assert main(["eval-model", str(tsm.out), str(ss.out), "--seed", "7"]) == 2
    assert "seed 7 is a training data seed" in capsys.readouterr().err


def test_schema_1_files_still_read(tmp_path):
    """A file as matsm wrote it before schema 2: fixed-length episodes, no spec, no source."""
    d = collect("predator_prey", 3, 20, 4, progress=False)
    meta = {k: d.meta[k] for k in ("matsm_version", "env", "env_config", "episodes", "steps")}
    meta |= {"schema_version": 1, "agents": d.agents, "seed": 4,
             "policy": d.meta["source"]["policy"]}
    path = tmp_path / "old.npz"
    np.savez(path, meta=np.array(json.dumps(meta)), **d.grid()._asdict())
    old = load(path)
    np.testing.assert_array_equal(old.obs, d.obs)
    np.testing.assert_array_equal(old.lengths, [20, 20, 20])
    assert old.meta["spec"] == d.meta["spec"] and old.source == d.source
    save(tmp_path / "new.npz", old)  # and it is written as schema 3
    assert load(tmp_path / "new.npz").meta["schema_version"] == 3


def test_schema_2_files_still_read(tmp_path):
    """A file as matsm wrote it before schema 3: episodes padded to the longest, with lengths."""
    d = collect("predator_prey", 3, 20, 4, progress=False)
    grid = d.grid()
    lengths = np.array([20, 7, 12], np.int32)
    for e, n in enumerate(lengths):  # as schema 2 padded them: zeros past each episode's end
        for a in grid:
            a[e, n + (a is grid.obs):] = 0
    path = tmp_path / "old.npz"
    np.savez(path, meta=np.array(json.dumps(d.meta | {"schema_version": 2})), lengths=lengths, **grid._asdict())
    old = load(path)
    assert old.meta == d.meta and old.obs.shape == (39 + 3, 2, d.obs.shape[-1])
    for key, a in old.grid()._asdict().items():
        np.testing.assert_array_equal(a, getattr(grid, key))
    np.testing.assert_array_equal(old.obs[21:29], d.obs[21:29])  # episode 1: its 7 steps' 8 observations
    assert np.isfinite(old.obs).all()


def test_rescore_refuses_a_table_that_no_run_could_have_written(tmp_path, capsys):
    """Each damage of a committed two-robot table is one line, exit status 2, nothing written:
    a group without its MADDPG row (its claims vanished without a word), an overflowing or
    infinite score (an interval of [-0.69, +nan]; NaN, an undefined episode, is taken), a
    score that is no episode's return, returns cut short, an unknown config field or key, and
    nesting beyond any table's (a RecursionError)."""
    import copy
    import json

    from matsm.cli import main

    repo = Path(__file__).resolve().parents[1]
    table = json.loads((repo / "docs/two_robot_tables_medium_rc/table4.json").read_text())

    def damaged(change):
        t = copy.deepcopy(table)
        change(t)
        return t
    cases = {
        "no maddpg row": damaged(lambda t: t["groups"]["long"].pop("maddpg")),
        "below 1e+12": damaged(lambda t: t["groups"]["long"]["mi"]["scores"].__setitem__(0, 1e308)),
        "in size, or NaN": damaged(lambda t: t["groups"]["long"]["mi"]["scores"].__setitem__(0, float("inf"))),
        "not its episode's return": damaged(lambda t: t["groups"]["long"]["mi"]["scores"].__setitem__(1, 0.123)),
        "one entry per score": damaged(lambda t: t["groups"]["long"]["mi"]["returns"].pop()),
        "shorter only where the cube fell": damaged(lambda t: t["groups"]["long"]["mi"]["fell"].__setitem__(0, False)),
        "epizodes": damaged(lambda t: t["config"].__setitem__("epizodes", 3)),
        "unknown keys": damaged(lambda t: t.__setitem__("extra", 1)),
    }
    for said, t in cases.items():
        (tmp_path / "t.json").write_text(json.dumps(t))
        assert main(["rescore", str(tmp_path / "t.json"), "--out", str(tmp_path / "out")]) == 2, said
        err = capsys.readouterr().err
        assert said in err and err.count("\n") == 1, (said, err)
    (tmp_path / "t.json").write_text("[" * 100_000 + "]" * 100_000)
    assert main(["rescore", str(tmp_path / "t.json"), "--out", str(tmp_path / "out")]) == 2
    assert "nested deeper" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_the_last_bad_inputs_are_one_line_before_any_work(tmp_path, capsys):
    """An empty --out (it wrote beside the data) or --prey (it was the default), a render --out
    that is no MP4 (r.txt gave r.mp4), no encoder layers, epochs beyond any run, and rollouts
    whose episodes alone overflow memory: each one line, exit status 2, before any work."""
    from matsm.cli import main
    from matsm.models.config import TrainConfig
    from matsm.models.tsm import TSMConfig

    for argv, said in ((["collect", "predator_prey", "--out", ""], "empty"),
                       (["plot", "predator_prey", "--out", " "], "empty"),
                       (["reproduce", "table1", "--prey", ""], "policies separated by commas"),
                       (["reproduce", "table1", "--prey", "planner,"], "policies separated by commas"),
                       (["render", "two_robot_coop", "--steps", "10", "--out", str(tmp_path / "r.txt")], "not a .txt")):
        try:
            code = main(argv)
        except SystemExit as stop:  # argparse's
            code = stop.code
        err = capsys.readouterr().err
        assert code == 2 and said in err and err.count("\n") == 1, (argv, err)
    assert not list(tmp_path.iterdir())
    with pytest.raises(ValueError, match="at least one layer"):
        TSMConfig(encoder_channels=(), encoder_dilations=())
    with pytest.raises(ValueError, match="more than a year"):
        TrainConfig(epochs=10 ** 20)
    (tmp_path / "ss.toml").write_text(f'out = "{tmp_path / "ss"}"\nmodel = "single_step"\n[data]\nepisodes = 10\n')
    (tmp_path / "e.toml").write_text(f'out = "{tmp_path / "e"}"\nours = "{tmp_path / "ss.toml"}"\nhorizon = 10\n'
                                     "rollouts = 1000000000\n")
    assert main(["evaluate", str(tmp_path / "e.toml")]) == 2
    assert "would take" in capsys.readouterr().err and not (tmp_path / "ss").exists()
    assert main(["reproduce", "table1", "--rollouts", "1000000000", "--out", str(tmp_path / "t1")]) == 2
    assert "would take" in capsys.readouterr().err and not (tmp_path / "t1").exists()


def test_a_start_that_fails_leaves_nothing(tmp_path):
    """A run that fails before its first epoch (here: a data file of another env than its
    config names) leaves no folder, so it is not taken for a run started."""
    from matsm.data import collect, save
    from matsm.folder import TrainError
    from matsm.models.config import DataConfig, RunConfig, TrainConfig
    from matsm.models.train import train

    save(tmp_path / "bb.npz", collect("box_bumper", episodes=4, steps=25, seed=0, progress=False))
    cfg = RunConfig(out=str(tmp_path / "run"), model="single_step",
                    data=DataConfig(env="predator_prey", file=str(tmp_path / "bb.npz")), train=TrainConfig(epochs=1))
    with pytest.raises((TrainError, ValueError)):
        train(cfg, progress=False)
    assert not (tmp_path / "run").exists()


def test_reproduce_refuses_models_of_another_env_before_training_them(tmp_path, capsys):
    """Table 1 on a box-bumper run config (it said so after a minute of training), and the box
    bumper experiment on a single-step model: one line, exit status 2, nothing trained."""
    from matsm.cli import main

    (tmp_path / "bb.toml").write_text(f'out = "{tmp_path / "bb"}"\n[data]\nenv = "box_bumper"\n')
    (tmp_path / "t1.toml").write_text(f'tsm = "{tmp_path / "bb.toml"}"\n')
    (tmp_path / "b.toml").write_text(f'conditional = "{tmp_path / "bb.toml"}"\n')
    for table, cfg, said in (("table1", "t1.toml", "needs a tsm model of predator-prey"),
                             ("box-bumper", "b.toml", "needs a conditional model of box_bumper, not a tsm")):
        assert main(["reproduce", table, "--config", str(tmp_path / cfg), "--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err
        assert said in err and err.count("\n") == 1, err
    assert not (tmp_path / "bb").exists()


def test_info_refuses_metadata_of_absurd_episode_lengths(tmp_path, capsys):
    """Metadata that says episodes run up to 10^15 steps (it exited 0; a padded grid of it would
    not fit anywhere): one line, exit status 2."""
    d = collect("predator_prey", 2, 20, 0, progress=False)
    path = tmp_path / "absurd.npz"
    np.savez(path, meta=np.array(json.dumps(d.meta | {"steps": 10 ** 15})),
             **{k: getattr(d, k) for k in ("obs", "actions", "rewards", "dones", "lengths")})
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "beyond 10,000,000" in err and err.count("\n") == 1
