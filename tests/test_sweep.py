"""``matsm sweep``: every point played once, each distinct model trained once, results kept and committed."""

import json
import subprocess

import numpy as np
import pytest

from matsm.experiments import sweep

TSM = """model = "{model}"
out = "unused"
[data]
env = "predator_prey"
episodes = 20
[tsm]
latent = 2
encoder_channels = [4, 4]
decoder_channels = [4, 4, 4]
unroll = false
[single_step]
hidden = [8, 8]
[train]
epochs = 1
batch_size = 64
"""
TABLE = """tsm = "{tsm}"
single_step = "{ss}"
rollouts = 3
steps = 20
prey = ["exploration"]
columns = ["ours", "single_step", "random"]
[planner]
restarts = 2
opponent_samples = 2
segments = 2
iterations = 1
"""


def configs(tmp_path, grid: str, **fields) -> sweep.SweepConfig:
    """A sweep of a tiny Table 1 over ``grid`` (TOML lines): test_table1's models and cells,
    whose programs the tests' compilation cache holds."""
    for model, fname in (("tsm", "tsm.toml"), ("single_step", "ss.toml")):
        (tmp_path / fname).write_text(TSM.format(model=model))
    (tmp_path / "t1.toml").write_text(TABLE.format(tsm=tmp_path / "tsm.toml", ss=tmp_path / "ss.toml"))
    extra = "".join(f"{k} = {json.dumps(v)}\n" for k, v in fields.items())
    (tmp_path / "sweep.toml").write_text(f'experiment = "table1"\nconfig = "{tmp_path / "t1.toml"}"\n'
                                         f'out = "{tmp_path / "sweep"}"\n{extra}[grid]\n{grid}')
    return sweep.load(tmp_path / "sweep.toml")


@pytest.mark.xdist_group("ray")  # with the cluster's tests (tests/test_cluster.py), one at a time
def test_a_sweep_plays_every_point_trains_each_model_once_and_commits_each_point(tmp_path, monkeypatch):
    """Two seeds: both points on one TSM and one single-step model, each point committed. Run
    again, nothing plays. Then a third seed on a local Ray instance of 2 CPUs: only the new
    point plays (as a Ray task, on the trained models), and the driver keeps its results."""
    repo = tmp_path / "repo"
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    for key, value in (("user.name", "t"), ("user.email", "t@t")):
        subprocess.run(["git", "-C", str(repo), "config", key, value], check=True)
    results = str(repo / "results")
    cfg = configs(tmp_path, "seed = [0, 1]\n", results=results, commit=True)
    assert [sweep.name(v) for v in sweep.points(cfg)] == ["seed=0", "seed=1"]
    result = sweep.run(cfg, progress=False)
    models = sorted(p.name.split("-")[0] for p in (tmp_path / "sweep" / "models").iterdir())
    assert models == ["single_step", "tsm"]  # one of each for both points
    for p in result["points"]:
        table = json.loads((repo / "results" / p["point"] / "table1.json").read_text())
        assert table["config"]["seed"] == p["values"]["seed"]
        row = p["summary"]["rows"]["same_side"]
        d = table["comparisons"]["exploration"]["same_side"]["single_step"]
        assert row["ours_minus_single_step"] == d["diff"] and row["n"] == d["n"]
    log = subprocess.run(["git", "-C", str(repo), "log", "--format=%s"], capture_output=True, text=True).stdout
    assert len(log.splitlines()) == 2 and "point seed=1" in log
    paths = sweep.write(result, cfg.out)
    assert {p.name for p in paths} == {"sweep.json", "sweep.md", "sweep.png"}
    assert "| seed=0 | same side |" in (tmp_path / "sweep" / "sweep.md").read_text()
    play = sweep.play_point
    monkeypatch.setattr(sweep, "play_point", lambda *a, **k: pytest.fail("a finished point was played again"))
    assert sweep.run(cfg, progress=False)["points"] == result["points"]
    monkeypatch.setattr(sweep, "play_point", play)
    ray = pytest.importorskip("ray")
    cfg = configs(tmp_path, "seed = [0, 1, 2]\n", results=results, commit=True)
    more = sweep.run(cfg, ray="local", progress=False)
    assert not ray.is_initialized()  # its local instance stopped with it (in a test worker, it outlived the suite)
    assert more["points"][:2] == result["points"] and more["points"][2]["values"]["seed"] == 2
    assert sorted(p.name.split("-")[0] for p in (tmp_path / "sweep" / "models").iterdir()) == models
    log = subprocess.run(["git", "-C", str(repo), "log", "--format=%s"], capture_output=True, text=True).stdout
    assert len(log.splitlines()) == 3 and "point seed=2" in log
    from matsm.cli import main  # the summary of the finished points, beside them and committed, playing none

    monkeypatch.setattr(sweep, "play_point", lambda *a, **k: pytest.fail("--summary played a point"))
    assert main(["sweep", str(tmp_path / "sweep.toml"), "--summary", "--quiet"]) == 0
    assert "| seed=2 | different sides |" in (repo / "results" / "sweep.md").read_text()
    log = subprocess.run(["git", "-C", str(repo), "log", "--format=%s"], capture_output=True, text=True).stdout
    assert log.splitlines()[0].endswith("summary of 3 points")


def test_run_configs_are_named_by_their_content(tmp_path):
    """A grid over a model field gives each value its own run folder; the other model's is shared."""
    cfg = configs(tmp_path, '"tsm.train.epochs" = [1, 2]\n"models.data.episodes" = [20]\n')
    outs = []
    for values in sweep.points(cfg):
        runs = sweep.run_configs(cfg, sweep.experiment_config(cfg, values), values)
        assert runs["tsm"].train.epochs == values["tsm.train.epochs"] and runs["single_step"].train.epochs == 1
        outs.append((runs["tsm"].out, runs["single_step"].out))
    assert outs[0][0] != outs[1][0] and outs[0][1] == outs[1][1]


def test_bad_grids_fail_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="grid is empty"):
        sweep.SweepConfig(grid={})
    with pytest.raises(ValueError, match="non-empty list"):
        sweep.SweepConfig(grid={"rollouts": 3})
    with pytest.raises(ValueError, match="both in grid and fixed: seed"):
        sweep.SweepConfig(grid={"seed": [0, 1]}, fixed={"seed": 2})
    cfg = configs(tmp_path, '"tsm.train.epoch" = [1]\n')
    with pytest.raises(ValueError, match="epoch"):
        sweep.check(cfg)
    cfg = configs(tmp_path, "seed = [0]\n[fixed]\nrollouts = 1\n")
    with pytest.raises(ValueError, match="rollouts must be at least 2"):
        sweep.check(cfg)
    for text in ('grid = 3\n', '[grid]\n"tsm.train.epochs" = [1]\n'):
        (tmp_path / "s.toml").write_text(f'experiment = "table2"\n{text}')
        with pytest.raises(ValueError):
            sweep.load(tmp_path / "s.toml")
    assert not (tmp_path / "sweep").exists()
    with pytest.raises(ValueError, match="grid.rollouts lists 2 more than once"):
        sweep.SweepConfig(grid={"rollouts": [2, 3, 2]})


def test_a_finished_point_is_known_by_its_configs_not_its_name(tmp_path):
    """A point.json whose configs hash otherwise (the base config's rollouts changed since) is not
    finished: the point plays again under the same name."""
    cfg = configs(tmp_path, "seed = [0]\n")
    (point,) = sweep.plan(cfg)
    folder = cfg.results_dir / point.name
    folder.mkdir(parents=True)
    record = {"experiment": sweep.to_dict(point.experiment),
              "runs": {w: sweep.to_dict(rc) for w, rc in point.runs.items()}}
    (folder / "point.json").write_text(json.dumps(record))
    assert sweep.done(cfg, point) == record
    (tmp_path / "t1.toml").write_text((tmp_path / "t1.toml").read_text().replace("rollouts = 3", "rollouts = 4"))
    assert sweep.done(cfg, sweep.plan(cfg)[0]) is None


def test_the_extrapolation_fits_a_line_in_log_budget_through_the_largest_epochs():
    """Points on y = 0.1 - 0.05 log10(episodes) at 40 epochs (10 epochs: off the line, left
    out): the line's slope, and its value at the paper's 30,000 episodes; the target's
    distance beyond the grid."""
    import math

    grid = {"models.data.episodes": [1000, 3000, 10000], "models.train.epochs": [10, 40]}
    pts = []
    for e in grid["models.data.episodes"]:
        for p in grid["models.train.epochs"]:
            y = 0.1 - 0.05 * math.log10(e) if p == 40 else 5.0
            rows = {"same_side": {"ours_minus_single_step": y, "ci": [y - 0.0392, y + 0.0392]}}
            pts.append({"values": {"models.data.episodes": e, "models.train.epochs": p}, "summary": {"rows": rows}})
    target = {"models.data.episodes": 30000, "models.train.epochs": 2000}
    ex = sweep.extrapolate({"config": {"experiment": "table1", "grid": grid, "target": target}, "points": pts})
    r = ex["rows"]["same_side"]
    assert r["slope_per_decade"] == pytest.approx(-0.05) and r["value"] == pytest.approx(0.1 - 0.05 * math.log10(3e4))
    assert r["se"] > r["slope_se"] > 0 and ex["beyond"] == {"models.data.episodes": 3.0, "models.train.epochs": 50.0}
    assert ex["at"] == {"models.train.epochs": 40}
    assert sweep.extrapolate({"config": {"experiment": "table1", "grid": grid, "target": {}}, "points": pts}) == {}


BUMPER = """model = "{model}"
out = "unused"
[data]
env = "box_bumper"
episodes = 20
[tsm]
latent = 2
encoder_channels = [4, 4]
decoder_channels = [4, 4, 4]
dynamics = "segment"
unroll = false
[joint]
disentangle = "{disentangle}"
[train]
epochs = 1
batch_size = 64
"""


def test_a_sweep_plays_box_bumper_from_its_run_configs(tmp_path):
    """Any experiment with the interface sweeps: box bumper over two seeds of its starts, its two
    models trained once for both points; each point's summary is that of its own result file."""
    for name, model, disentangle in (("cond", "conditional", "none"), ("mi", "joint", "mutual_information")):
        (tmp_path / f"{name}.toml").write_text(BUMPER.format(model=model, disentangle=disentangle))
    (tmp_path / "bb.toml").write_text(
        f'conditional = "{tmp_path / "cond.toml"}"\ndisentangled = "{tmp_path / "mi.toml"}"\nstarts = 2\n'
        'steps = 20\nplanners = ["conditional", "disentangled"]\n'
        '[planner]\nrestarts = 2\nopponent_samples = 2\nsegments = 1\niterations = 1\n')
    (tmp_path / "sweep.toml").write_text(f'experiment = "box-bumper"\nconfig = "{tmp_path / "bb.toml"}"\n'
                                         f'out = "{tmp_path / "sweep"}"\n[grid]\nseed = [0, 1]\n')
    result = sweep.run(sweep.load(tmp_path / "sweep.toml"), progress=False)
    assert sorted(p.name.split("-")[0] for p in (tmp_path / "sweep" / "models").iterdir()) == \
        ["conditional", "disentangled"]
    assert [p["point"] for p in result["points"]] == ["seed=0", "seed=1"]
    for p in result["points"]:
        played = json.loads((tmp_path / "sweep" / "results" / p["point"] / "box_bumper.json").read_text())
        executed = {m: np.array(r["per_start"]["executed"], float) for m, r in played["models"].items()}
        s = p["summary"]
        assert s["disentangled_minus_conditional"] == pytest.approx(np.mean(executed["disentangled"]
                                                                            - executed["conditional"]))
        assert s["models"]["conditional"]["executed"] == pytest.approx(executed["conditional"].mean())
        assert played["config"]["seed"] == p["values"]["seed"]
    paths = sweep.write(result, tmp_path / "summary")
    assert [q.name for q in paths] == ["sweep.json", "sweep.md"]  # Table 1's figure is not drawn
    assert "| seed=1 |" in paths[1].read_text()
