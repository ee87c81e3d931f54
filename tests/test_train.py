"""Training runs: fitting, exact resume after a kill, divergence, and the paper's first claim."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from matsm.data.dataset import DatasetError
from matsm.folder import TrainError
from matsm.models import train as train_module
from matsm.models.config import DataConfig, RunConfig, TrainConfig, load_config
from matsm.models.run import Run
from matsm.models.train import train
from matsm.models.tsm import TSMConfig

TINY_TSM = TSMConfig(latent=4, encoder_channels=(16, 16), decoder_channels=(16, 16, 16))


def tiny(out, model="tsm", epochs=4, episodes=40, **train_fields):
    fields = dict(epochs=epochs, batch_size=32, checkpoint_every=1, validation=0.1) | train_fields
    return RunConfig(out=str(out), model=model, data=DataConfig(episodes=episodes, steps=25, seed=3),
                     tsm=TINY_TSM, train=TrainConfig(**fields))


def leaves(params):
    return [np.asarray(x) for x in jax.tree.leaves(params)]


def test_a_tiny_model_overfits_a_tiny_dataset(tmp_path):
    cfg = tiny(tmp_path / "run", episodes=8, epochs=150, learning_rate=3e-3, validation=0.0, checkpoint_every=150)
    cfg = dataclasses.replace(cfg, tsm=dataclasses.replace(TINY_TSM, beta=0.0))
    train(cfg, progress=False)
    lines = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert len(lines) == 150
    first, last = lines[0]["train/recon"], lines[-1]["train/recon"]
    assert last < 0.05 * first, (first, last)


@pytest.mark.defaults
def test_resume_after_stopping_equals_an_uninterrupted_run(tmp_path):
    _, straight = train(tiny(tmp_path / "a"), progress=False)
    cfg = tiny(tmp_path / "b")
    train(cfg, progress=False, stop_after=2)
    _, resumed = train(cfg, resume=True, progress=False)
    for x, y in zip(leaves(straight), leaves(resumed)):
        np.testing.assert_array_equal(x, y)
    lines = (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["epoch"] for x in lines] == [1, 2, 3, 4]
    strip = lambda ls: [{k: v for k, v in json.loads(x).items() if k != "seconds"} for x in ls]  # noqa: E731
    assert strip(lines) == strip((tmp_path / "a" / "metrics.jsonl").read_text().splitlines())


@pytest.mark.defaults
def test_killed_process_resumes_to_the_same_parameters(tmp_path):
    """SIGKILL a real `matsm train` once it has written a checkpoint, resume it, compare."""
    cfg = tiny(tmp_path / "killed", epochs=6)
    path = tmp_path / "cfg.toml"
    path.write_text(to_toml(cfg))
    cmd = [sys.executable, "-m", "matsm.cli", "train", str(path), "--quiet"]
    done = killed_after_a_checkpoint(cmd, tmp_path / "killed" / "checkpoints")
    assert done and max(done) < 6, "killed mid-run"
    assert subprocess.run(cmd + ["--resume"], capture_output=True).returncode == 0
    _, straight = train(tiny(tmp_path / "straight", epochs=6), progress=False)
    _, resumed, _ = Run.open(tmp_path / "killed").model_and_params()
    for x, y in zip(leaves(straight), leaves(resumed)):
        np.testing.assert_array_equal(x, y)


def killed_after_a_checkpoint(cmd: list[str], ckpt: Path) -> set[int]:
    """Run ``cmd``, SIGKILL it as soon as ``ckpt`` holds a checkpoint; -> the steps saved."""
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        deadline = time.time() + 240
        while time.time() < deadline and not (ckpt.exists() and any(p.name.isdigit() for p in ckpt.iterdir())):
            if proc.poll() is not None:
                err.seek(0)
                raise AssertionError(f"it ended before a checkpoint: {err.read().decode()[-2000:]}")
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    return {int(p.name) for p in ckpt.iterdir() if p.name.isdigit()}


def to_toml(cfg) -> str:
    from matsm.config import to_dict

    d = to_dict(cfg)
    def value(v):
        return json.dumps(v)
    out = [f"{k} = {value(v)}" for k, v in d.items() if not isinstance(v, dict) and v is not None]
    for k, v in d.items():
        if isinstance(v, dict):  # TOML has no null: a field left None keeps its default
            out += [f"[{k}]"] + [f"{kk} = {value(vv)}" for kk, vv in v.items() if vv is not None]
    return "\n".join(out) + "\n"


def test_a_non_finite_loss_stops_training_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    real = train_module.make_epoch

    def failing(*args):
        epoch = real(*args)
        calls = []

        def wrapped(*a):
            calls.append(1)
            params, opt_state, terms = epoch(*a)
            if len(calls) == 3:
                terms = dict(terms, kl=terms["kl"] * np.nan)
            return params, opt_state, terms
        return wrapped
    monkeypatch.setattr(train_module, "make_epoch", failing)
    with pytest.raises(TrainError, match=r"epoch 3: train/kl not finite.*last good checkpoint is epoch 2"):
        train(tiny(tmp_path / "run"), progress=False)
    run = Run.open(tmp_path / "run")
    assert run.latest() == 2


def test_a_flipped_bit_or_a_truncated_file_in_a_checkpoint_stops_its_restore_in_one_line(tmp_path):
    """Every single-bit flip in a checkpoint's files is caught by its manifest on restore and on
    resume, naming the earlier checkpoint to fall back on; without a manifest (a checkpoint of
    before them) a truncated file is still one line; manifests of dropped checkpoints go."""
    import shutil

    cfg = tiny(tmp_path / "run", epochs=3)
    train(cfg, progress=False)
    run = Run.open(cfg.out)
    ckpt = run.ckpt_dir / "3"
    assert sorted(p.name for p in (run.out / "manifests" / "checkpoints").iterdir()) == ["2.json", "3.json"]
    good = leaves(run.model_and_params()[1])
    files = sorted(p for p in ckpt.rglob("*") if p.is_file())
    rng = np.random.default_rng(0)
    for f in files:  # one flip in each file, at a random bit
        data = bytearray(f.read_bytes())
        if not data:
            continue
        i = int(rng.integers(len(data) * 8))
        data[i // 8] ^= 1 << (i % 8)
        original = f.read_bytes()
        f.write_bytes(bytes(data))
        with pytest.raises(TrainError, match=r"/3: checkpoint damaged \(.+ changed since it was saved\); to go on "
                                             r"from checkpoint 2, move .*/3 out of checkpoints/"):
            run.model_and_params()
        f.write_bytes(original)
    assert [np.array_equal(a, b) for a, b in zip(leaves(run.model_and_params()[1]), good)] == [True] * len(good)
    shutil.copytree(run.ckpt_dir / "2", run.ckpt_dir / "7")  # a stray checkpoint: the latest, with no manifest
    with pytest.raises(TrainError, match="/7: a checkpoint without a manifest in a run whose checkpoints have them"):
        run.model_and_params()
    shutil.rmtree(run.ckpt_dir / "7")
    (ckpt / "default" / "_sharding").write_bytes(b"{")
    with pytest.raises(TrainError, match="checkpoint damaged"):
        train(cfg, resume=True, progress=False)
    shutil.rmtree(run.out / "manifests")  # as a checkpoint written before manifests
    meta = ckpt / "_CHECKPOINT_METADATA"
    meta.write_bytes(meta.read_bytes()[:5])
    with pytest.raises(TrainError, match=r"/3: checkpoint unreadable \(") as e:
        run.model_and_params()
    assert "\n" not in str(e.value)


def test_one_trainer_a_folder_and_a_resume_survives_a_cut_metrics_line_or_another_spelling_of_out(tmp_path,
                                                                                                   monkeypatch):
    """A second process's start on a folder being trained is refused in one line (an flock, so
    a killed trainer leaves no stale lock); a metrics line cut short is dropped on resume; ./x
    and x are one folder; a truncated config.json is one line; a start that failed before any
    training is redone after the fix, not refused as an existing run."""
    cfg = tiny(tmp_path / "run", epochs=2)
    train(dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, epochs=2)), progress=False)
    held = Run.start(cfg, resume=True)  # as another process would hold it: flocks are per open file
    with pytest.raises(TrainError, match=rf"run is being trained by another process \(pid {os.getpid()}\)"):
        train(cfg, resume=True, progress=False)
    held.release()
    metrics = tmp_path / "run" / "metrics.jsonl"
    metrics.write_text(metrics.read_text() + '{"epoch": 3, "train/kl": 1.2')  # killed mid-write
    monkeypatch.chdir(tmp_path)
    longer = dataclasses.replace(cfg, out="./run", train=dataclasses.replace(cfg.train, epochs=3))
    with pytest.raises(TrainError, match="config differs"):  # epochs differ; out's spelling does not count
        train(longer, resume=True, progress=False)
    train(dataclasses.replace(cfg, out="./run"), resume=True, progress=False)
    assert [json.loads(ln)["epoch"] for ln in metrics.read_text().splitlines()] == [1, 2]
    config = tmp_path / "run" / "config.json"
    config.write_text(config.read_text()[:40])
    with pytest.raises(TrainError, match=r"config.json: unreadable \(JSONDecodeError"):
        Run.open(tmp_path / "run")

    with pytest.raises(TrainError, match="out is '': name a folder of its own"):
        train(dataclasses.replace(cfg, out=""), progress=False)
    bad = dataclasses.replace(cfg, out=str(tmp_path / "retry"), data=DataConfig(file=str(tmp_path / "none.npz")))
    with pytest.raises(DatasetError, match="no such file"):
        train(bad, progress=False)
    assert not (tmp_path / "retry").exists()  # a start that failed leaves nothing
    train(dataclasses.replace(cfg, out=str(tmp_path / "retry")), progress=False)  # fixed: the retry goes through
    assert Run.open(tmp_path / "retry").latest() == 2


def test_a_full_disk_during_a_checkpoint_is_one_line_and_resume_goes_on_from_the_last(tmp_path, monkeypatch):
    """ENOSPC while Orbax writes epoch 2's checkpoint: one line naming the intact checkpoint 1;
    with the space back, --resume ends where an uninterrupted run does, bit for bit."""
    import errno

    import orbax.checkpoint as ocp

    cfg = tiny(tmp_path / "run", epochs=2)
    real = ocp.CheckpointManager.save

    def full(self, step, *a, **k):
        if step == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, step, *a, **k)
    monkeypatch.setattr(ocp.CheckpointManager, "save", full)
    with pytest.raises(TrainError, match=r"checkpoint 2 not written \(No space left on device\); checkpoint 1 is "
                                         r"intact: free the space and resume with --resume"):
        train(cfg, progress=False)
    monkeypatch.setattr(ocp.CheckpointManager, "save", real)
    _, resumed = train(cfg, resume=True, progress=False)
    _, straight = train(dataclasses.replace(cfg, out=str(tmp_path / "straight")), progress=False)
    assert all(np.array_equal(a, b) for a, b in zip(leaves(resumed), leaves(straight)))


def test_starting_over_an_existing_run_or_resuming_a_changed_config_is_refused(tmp_path):
    cfg = tiny(tmp_path / "run", epochs=1)
    train(cfg, progress=False)
    with pytest.raises(TrainError, match="already holds a run"):
        train(cfg, progress=False)
    with pytest.raises(TrainError, match="config differs"):
        train(dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, epochs=2)), resume=True, progress=False)


def test_the_shipped_configs_load():
    from matsm.baselines import maddpg_run
    from matsm.experiments import box_bumper, maddpg, table1, two_robot

    root = Path(__file__).parent.parent
    experiments = sorted(root.glob("configs/table1*.toml"))
    bumpers = sorted(root.glob("configs/box_bumper*.toml"))
    agents = sorted(root.glob("configs/maddpg_*.toml"))
    tables = sorted(root.glob("configs/two_robot_tables*.toml"))
    sweeps = set(root.glob("configs/sweep_*.toml")) | set(root.glob("configs/evaluate_*.toml"))  # test_config's
    configs = sorted(set(root.glob("configs/*.toml")) - set(experiments) - set(bumpers) - set(agents) - set(tables)
                     - sweeps)
    assert len(tables) >= 3
    for path in tables:  # and the MADDPG and model configs they name, on the right data
        cfg = two_robot.load(path)
        for name in (cfg.maddpg, cfg.maddpg_push_keep):
            assert maddpg_run.load_config(root / name).env.startswith("two_robot_")
        for kind in two_robot.KINDS:
            for name in getattr(cfg, kind):
                run = load_config(root / name)
                assert run.data.env == "two_robot_coop" and run.model == ("conditional" if kind == "conditional"
                                                                          else "joint")
        assert load_config(root / cfg.comp).data.env == "two_robot_push_keep"
    assert len(configs) >= 4 and len(experiments) >= 2 and len(bumpers) >= 2 and len(agents) >= 5
    for path in configs:
        load_config(path)
    checks = maddpg.load(root / "configs/maddpg_checks.toml")
    for path in set(agents) - {root / "configs/maddpg_checks.toml"}:
        maddpg_run.load_config(path)
    for name in ("spread", "predator_prey", "two_robot"):
        maddpg_run.load_config(root / getattr(checks, name))
    for path in experiments:  # and the run configs they name
        cfg = table1.load(path)
        assert load_config(root / cfg.tsm).model == "tsm"
        assert load_config(root / cfg.single_step).model == "single_step"
    for path in bumpers:
        cfg = box_bumper.load(path)
        assert load_config(root / cfg.conditional).model == "conditional"
        disentangled = load_config(root / cfg.disentangled)
        assert disentangled.model == "joint" and disentangled.joint.disentangle == "mutual_information"
    with pytest.raises(Exception, match="unknown field"):
        load_config(configs[0], epochz=3)
    from matsm.config import ConfigError
    with pytest.raises(ConfigError, match="must be positive"):
        load_config(configs[0], train={"epochs": 0})
    with pytest.raises(ConfigError, match="unknown environment"):
        load_config(configs[0], data={"env": "tag"})


@pytest.mark.optimized  # its time is training
def test_a_trained_tsm_beats_the_single_step_model_at_50_steps(tmp_path):
    """The paper's first claim, on held-out episodes, with small models trained here."""
    from matsm.experiments import prediction

    data = DataConfig(episodes=200, steps=50, seed=0)  # at 50 steps 0.36 of the single-step error
    fit = dict(epochs=8, batch_size=128, checkpoint_every=8)
    train(RunConfig(out=str(tmp_path / "tsm"), model="tsm", data=data, train=TrainConfig(**fit)), progress=False)
    train(RunConfig(out=str(tmp_path / "ss"), model="single_step", data=data, train=TrainConfig(**fit)),
          progress=False)
    result = prediction.prediction_error(tmp_path / "tsm", tmp_path / "ss", episodes=100, samples=2, seed=99)
    ss, tsm = result["per_step"]["single_step"]["mean"], result["per_step"]["tsm_encoder"]["mean"]
    assert ss[0] < tsm[0], "one step ahead the single-step model is the better one"
    assert tsm[49] < 0.7 * ss[49], "but it accumulates error: at 50 steps the TSM is well ahead"
    paths = prediction.write(result, tmp_path / "eval")
    assert all(p.exists() for p in paths)


def test_impossible_configs_are_refused_before_any_work(tmp_path):
    with pytest.raises(TrainError, match="at least 20 steps"):
        train(dataclasses.replace(tiny(tmp_path / "a"), data=DataConfig(episodes=10, steps=15)), progress=False)
    with pytest.raises(TrainError, match="fewer than batch_size"):
        train(tiny(tmp_path / "b", episodes=2, batch_size=512), progress=False)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    from matsm.config import ConfigError
    with pytest.raises(ConfigError, match="must be positive"):
        load_config(Path(__file__).parent.parent / "configs/small_tsm.toml", tsm={"decoder_dilations": [1, -3, 9]})
