"""The command line, as a user runs it."""

import argparse
import json
import subprocess
import sys

import pytest
from conftest import DEMO

from matsm import cli
from matsm.cli import main
from matsm.data import load, save


def test_collect_info_plot(tmp_path, capsys):
    out = tmp_path / "pp.npz"
    assert main(["collect", "predator_prey_safe_zone", "--episodes", "30", "--steps", "20", "--seed", "2",
                 "--out", str(out), "--quiet"]) == 0
    data = load(out)
    assert data.grid().obs.shape == (30, 21, 2, 8) and data.meta["env"] == "predator_prey_safe_zone"
    assert data.meta["env_config"]["safe_zone"] is not None
    assert main(["info", str(out)]) == 0
    assert "30 episodes x 20 steps" in capsys.readouterr().out
    assert main(["plot", str(out)]) == 0
    png = out.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["plot", "box_bumper", "--episodes", "5", "--out", str(tmp_path / "bb.png")]) == 0
    assert (tmp_path / "bb.png").stat().st_size > 10_000
    robots = tmp_path / "robots.npz"  # a host env's dataset (the hands' positions)
    assert main(["collect", "two_robot_coop", "--episodes", "2", "--steps", "10", "--out", str(robots), "--quiet"]) == 0
    assert main(["plot", str(robots)]) == 0 and robots.with_suffix(".png").stat().st_size > 10_000
    data.meta |= {"env": "my_env", "source": {"kind": "file", "path": "mine.csv"}}  # a user's own env
    save(tmp_path / "mine.npz", data)
    assert main(["plot", str(tmp_path / "mine.npz")]) == 2
    assert "its environment 'my_env' is not registered here" in capsys.readouterr().err


def test_user_mistakes_give_one_line_and_status_2(tmp_path, capsys, monkeypatch):
    (tmp_path / "junk.npz").write_text("nope")
    assert main(["info", str(tmp_path / "junk.npz")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("matsm info: error:") and "Traceback" not in err and err.count("\n") == 1
    assert main(["plot", "no_such_thing"]) == 2
    assert "neither an environment" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["collect", "predator_prey", "--episodes", "0", "--out", str(tmp_path / "x.npz")])
    assert e.value.code == 2 and "positive integer" in capsys.readouterr().err
    assert main(["collect", "predator_prey", "--episodes", "2", "--out", str(tmp_path), "--quiet"]) == 2
    assert "is a folder" in capsys.readouterr().err
    (tmp_path / "afile").write_text("")
    assert main(["collect", "predator_prey", "--out", str(tmp_path / "afile" / "x.npz"), "--quiet"]) == 2
    assert "afile is a file" in capsys.readouterr().err
    assert main(["info", str(tmp_path)]) == 2
    assert "is a folder, not a dataset file" in capsys.readouterr().err
    # an existing file where a folder is the output: refused before the work
    assert main(["eval-model", str(tmp_path / "none"), str(tmp_path / "none"), "--out", str(tmp_path / "afile")]) == 2
    assert "afile is a file; the output is a folder" in capsys.readouterr().err
    assert main(["reproduce", "table2", "--config", "configs/two_robot_tables_small.toml",
                 "--out", str(tmp_path / "afile")]) == 2
    assert "afile is a file; the output is a folder" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["collect", "predator_prey", "--seed", str(2 ** 32), "--out", str(tmp_path / "x.npz")])
    assert e.value.code == 2 and "seeds lie in [0, 2**32)" in capsys.readouterr().err
    (tmp_path / "t1.toml").write_text('tsm = "configs/small_tsm.toml"\nrollouts = 1\n')
    assert main(["reproduce", "table1", "--config", str(tmp_path / "t1.toml")]) == 2
    assert "rollouts must be at least 2" in capsys.readouterr().err
    (tmp_path / "t1.toml").write_text('prey = ["wolf"]\n')
    assert main(["reproduce", "table1", "--config", str(tmp_path / "t1.toml")]) == 2
    assert "prey must be distinct names" in capsys.readouterr().err
    assert main(["reproduce", "table1", "--config", str(tmp_path / "none.toml")]) == 2
    assert "no such config file" in capsys.readouterr().err
    (tmp_path / "latin1.toml").write_bytes('out = "f\u00fcr"\n'.encode("latin-1"))
    assert main(["train", str(tmp_path / "latin1.toml")]) == 2
    assert "latin1.toml: not valid TOML ('utf-8' codec" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path / "d"), "--prey", "evader,wolf"]) == 2
    assert "prey must be distinct names" in capsys.readouterr().err
    for huge in (["--episodes", "1000000000"], ["--steps", "1000000000"]):  # estimated, refused before any work
        assert main(["collect", "predator_prey", *huge, "--out", str(tmp_path / "x.npz"), "--quiet"]) == 2
        assert "GiB, more than this machine's" in capsys.readouterr().err
    from matsm.baselines.maddpg import Buffer
    from matsm.io import TooLarge

    with pytest.raises(TooLarge, match=r"a replay buffer of 1,000,000,000,000 would take [\d,.]+ GiB"):
        Buffer.empty(10 ** 12, 2, 8, 2)
    def exhausted(args):
        raise RuntimeError("INTERNAL: Error dispatching computation: Out of memory allocating 67200000048064 bytes.")
    monkeypatch.setattr(cli, "cmd_info", exhausted)
    assert main(["info", str(tmp_path / "junk.npz")]) == 2  # XLA's out-of-memory: one line
    assert "out of memory (" in capsys.readouterr().err
    monkeypatch.undo()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the demo reads configs/: refused before any work, not after 8 minutes
    assert main(["demo", "--out", str(tmp_path / "d")]) == 2
    assert "run matsm demo from the repository's root" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
    monkeypatch.undo()
    assert main(["rescore", str(tmp_path / "none.json")]) == 2
    assert "no table at" in capsys.readouterr().err
    (tmp_path / "t.json").write_text('{"table": "table1"}')
    assert main(["rescore", str(tmp_path / "t.json")]) == 2
    assert "two-robot table's JSON" in capsys.readouterr().err
    (tmp_path / "t.json").write_text('{"table": ')
    assert main(["rescore", str(tmp_path / "t.json")]) == 2
    err = capsys.readouterr().err
    assert "two-robot table's JSON" in err and err.count("\n") == 1


def test_a_mujoco_gl_without_a_backend_or_a_context_is_one_line(tmp_path):
    """MUJOCO_GL is read when mujoco is imported: a value it does not know fails any two-robot
    command, and glx with no display fails the renderer; each is one line and exit 2."""
    import os

    for gl, message in (("bogus", "invalid value for environment variable MUJOCO_GL: bogus; unset it"),
                        ("glx", "no OpenGL context with MUJOCO_GL='glx'")):
        env = {k: v for k, v in os.environ.items() if k != "DISPLAY"} | {"MUJOCO_GL": gl}
        r = subprocess.run([sys.executable, "-m", "matsm.cli", "render", "two_robot_coop", "--steps", "5", "--out",
                            str(tmp_path / "r.mp4")], capture_output=True, text=True, env=env)
        assert r.returncode == 2 and message in r.stderr and r.stderr.count("\n") == 1, r.stderr  # no GLFW warnings


def test_help_for_every_subcommand(capsys):
    """Every subcommand the parser has (read from it, so that a new one is covered too)."""
    from matsm.cli import parser

    sub = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert len(sub.choices) >= 16
    for cmd in ([], *([c] for c in sub.choices)):
        with pytest.raises(SystemExit) as e:
            main([*cmd, "--help"])
        out = capsys.readouterr().out
        assert e.value.code == 0 and f"usage: matsm {' '.join(cmd)}".strip() in out, cmd
    r = subprocess.run([sys.executable, "-m", "matsm.cli", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "usage: matsm" in r.stdout  # and as a program


def test_demo_runs_the_whole_pipeline(demo):
    assert load(demo / "predator_prey.npz").episodes == 40
    assert (demo / "predator_prey.png").exists()
    for model in ("tsm", "single_step", "box_bumper/conditional", "box_bumper/disentangled"):
        assert len((demo / model / "metrics.jsonl").read_text().splitlines()) == 2
    table = (demo / "eval" / "prediction_error.md").read_text()
    assert "| 50 |" in table and "single_step" in table
    result = json.loads((demo / "table1" / "table1.json").read_text())
    assert list(result["cells"]) == ["exploration"] and result["config"]["rollouts"] == 2
    for name in ("table1.md", "table1.csv", "table1.png", "figure3_chase.png", "figure3_safe_zone.png"):
        assert (demo / "table1" / name).stat().st_size > 100
    bumper = json.loads((demo / "box_bumper" / "box_bumper.json").read_text())
    assert set(bumper["models"]) == {"conditional", "disentangled", "oracle_actions", "oracle_prior"}
    assert bumper["config"]["starts"] == 2
    dis = json.loads((demo / "box_bumper" / "disentanglement.json").read_text())
    assert [m["disentangle"] for m in dis["models"]] == ["conditioning", "mutual_information"]
    for name in ("figure5.png", "freeze.png", "box_bumper.md", "disentanglement.md"):
        assert (demo / "box_bumper" / name).stat().st_size > 100


def test_the_demo_ends_with_an_index_of_every_figure_and_table_and_what_they_say(demo):
    """index.md links every figure and table the demo wrote (and only files that exist), and
    its headlines are the results' own numbers."""
    import re

    index = (demo / "index.md").read_text()
    links = re.findall(r"\]\(([^)]+)\)", index)
    assert links and all((demo / link).is_file() for link in links)
    written = {p.relative_to(demo).as_posix() for d in ("eval", "table1", "two_robot") for p in (demo / d).glob("*")
               if p.suffix in (".md", ".png", ".json", ".csv") and p.is_file()}
    written |= {f"box_bumper/{n}" for n in ("box_bumper.md", "figure5.png", "disentanglement.md", "freeze.png")}
    assert written <= set(links), written - set(links)
    table = json.loads((demo / "table1" / "table1.json").read_text())
    d = table["comparisons"]["exploration"]["same_side"]["single_step"]
    assert f"same side: ours - single step {d['diff']:+.3f} [{d['diff_ci'][0]:+.3f}, {d['diff_ci'][1]:+.3f}]" in index
    assert "undecided" in index and "docs/results.md" in index  # at this budget: a smoke test, and where to look


def test_demo_reuses_finished_runs(demo, monkeypatch):
    """Run again, the demo trains nothing: every run is finished (stopped before its tables)."""
    from matsm.experiments import prediction

    def stop(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(prediction, "prediction_error", stop)
    assert main(["demo", "--out", str(demo), *DEMO]) == 130
    assert len((demo / "tsm" / "metrics.jsonl").read_text().splitlines()) == 2
