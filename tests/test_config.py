"""Typed configs: base inheritance, type checks, JSON round trips; atomic writes' stale files."""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import pytest

from matsm.baselines.maddpg_run import MADDPGRunConfig
from matsm.config import ConfigError, from_dict, load_toml, to_dict
from matsm.envs.config import SAFE_ZONE, BoxBumperConfig, PredatorPreyConfig
from matsm.envs.physics import Circle
from matsm.experiments import two_robot
from matsm.experiments.box_bumper import BoxBumperExperiment
from matsm.experiments.evaluate import EvaluateConfig
from matsm.experiments.maddpg import MADDPGChecksConfig
from matsm.experiments.sweep import SweepConfig
from matsm.experiments.table1 import Table1Config
from matsm.experiments.two_robot import TwoRobotTablesConfig
from matsm.io import atomic_path
from matsm.models.config import RunConfig, load_config

ROOT = Path(__file__).parent.parent


@dataclass(frozen=True)
class Inner:
    rate: float = 0.1
    name: str = "x"
    sizes: tuple[int, ...] = (1,)


@dataclass(frozen=True)
class Outer:
    out: str = "o"
    seed: int = 0
    inner: Inner = field(default_factory=Inner)
    other: Inner = field(default_factory=Inner)


def round_trip(cfg):
    return from_dict(type(cfg), json.loads(json.dumps(to_dict(cfg))))


def test_every_shipped_config_resolves_to_one_class_and_round_trips(tmp_path):
    paths = sorted(ROOT.glob("configs/*.toml"))
    assert len(paths) >= 30
    loaded = {}
    for path in paths:
        fits = []
        for cls in (RunConfig, Table1Config, BoxBumperExperiment, MADDPGRunConfig, MADDPGChecksConfig,
                    TwoRobotTablesConfig, SweepConfig, EvaluateConfig):  # try each
            with contextlib.suppress(ConfigError):
                fits.append(load_toml(cls, path))
        assert len(fits) == 1, f"{path.name} loads into {len(fits)} of the config classes"
        assert round_trip(fits[0]) == fits[0]
        loaded[f"configs/{path.name}"] = fits[0]
    # an experiment's two models must be trained on the same data to be compared
    for cfg in loaded.values():
        if isinstance(cfg, Table1Config):
            assert loaded[cfg.tsm].data == loaded[cfg.single_step].data
        elif isinstance(cfg, BoxBumperExperiment):
            assert loaded[cfg.conditional].data == loaded[cfg.disentangled].data
        elif isinstance(cfg, EvaluateConfig) and cfg.single_step:  # a recipe of other exploration (corners)
            # is compared with the single step of the base data: the data's directions are the recipe
            ours = replace(loaded[cfg.ours].data, directions=loaded[cfg.single_step].data.directions)
            assert ours == loaded[cfg.single_step].data
        elif isinstance(cfg, SweepConfig):  # its points' configs build
            from matsm.experiments import sweep
            assert len(sweep.check(cfg)) == len(sweep.points(cfg))
        elif isinstance(cfg, TwoRobotTablesConfig):  # each budget's kinds on one data file
            cfg = replace(cfg, out=str(tmp_path / "tables"))  # where per-budget configs are written
            for b in cfg.budgets:
                cells = [two_robot.Cell("table2", b, k, "coop", 0) for k in two_robot.KINDS]
                assert len({load_config(two_robot.model_config(cfg, c)[0]).data for c in cells}) == 1


def test_a_config_inherits_its_base_merged_table_by_table(tmp_path):
    (tmp_path / "a.toml").write_text('out = "a"\nseed = 3\n[inner]\nrate = 0.5\nname = "a"\nsizes = [1, 2, 3]\n')
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub/b.toml").write_text('base = "../a.toml"\nout = "b"\n[inner]\nname = "b"\n[other]\nrate = 2\n')
    (tmp_path / "c.toml").write_text('base = "sub/b.toml"\n[inner]\nsizes = [7]\n')
    b = load_toml(Outer, tmp_path / "sub/b.toml")  # base is relative to b's folder, not the working one
    assert b == Outer(out="b", seed=3, inner=Inner(rate=0.5, name="b", sizes=(1, 2, 3)), other=Inner(rate=2.0))
    c = load_toml(Outer, tmp_path / "c.toml", seed=9)
    assert c == replace(b, seed=9, inner=Inner(rate=0.5, name="b", sizes=(7,)))  # a list replaces, not extends

    (tmp_path / "a.toml").write_text('base = "c.toml"\n')
    with pytest.raises(ConfigError, match="cycle") as e:
        load_toml(Outer, tmp_path / "c.toml")
    assert all(name in str(e.value) for name in ("a.toml", "b.toml", "c.toml"))
    (tmp_path / "a.toml").write_text('base = "gone.toml"\n')
    with pytest.raises(ConfigError, match="no such config file") as e:
        load_toml(Outer, tmp_path / "c.toml")
    assert "gone.toml: no such config file (the base of " in str(e.value) and str(e.value).endswith("a.toml)")
    # a wrong value that came from the base is still named by its dotted field path
    (tmp_path / "a.toml").write_text('[inner]\nrate = "fast"\n')
    with pytest.raises(ConfigError, match=r"c\.toml\.inner\.rate: expected a number, got 'fast'"):
        load_toml(Outer, tmp_path / "c.toml")


@pytest.mark.parametrize("fields, message", [
    ({"out": 5}, r"^out: expected a string, got 5$"),
    ({"inner": {"name": ["a"]}}, r"^inner\.name: expected a string, got \['a'\]$"),
    ({"inner": {"rate": True}}, r"^inner\.rate: expected a number, got True$"),
    ({"other": {"rate": "1e-2"}}, r"^other\.rate: expected a number, got '1e-2'$"),
    ({"seed": 1.0}, r"^seed: expected an integer, got 1\.0$"),
    ({"inner": {"sizes": [1, "2"]}}, r"^inner\.sizes\[1\]: expected an integer, got '2'$"),
])
def test_values_of_the_wrong_type_are_refused_by_field(fields, message):
    with pytest.raises(ConfigError, match=message):
        from_dict(Outer, fields)


def test_numbers_fit_float_fields_and_infinity_reads_back():
    cfg = from_dict(Outer, {"inner": {"rate": 1}, "other": {"rate": "-inf"}})
    assert type(cfg.inner.rate) is float and cfg.inner.rate == 1.0 and cfg.other.rate == -math.inf
    pp = PredatorPreyConfig(safe_zone=SAFE_ZONE, predator=Circle(size=0.075, accel=3.0, max_speed=math.inf))
    for cfg in (RunConfig(), Table1Config(), BoxBumperExperiment(), PredatorPreyConfig(), pp, BoxBumperConfig()):
        assert round_trip(cfg) == cfg
    assert to_dict(pp)["predator"]["max_speed"] == "inf"


@pytest.mark.parametrize("rate", [math.inf, math.nan, 0.0])
def test_a_learning_rate_must_be_positive_and_finite(rate):
    from matsm.baselines.maddpg import MADDPGConfig
    from matsm.models.config import TrainConfig
    from matsm.planning import PlannerConfig

    for cls in (MADDPGConfig, TrainConfig, PlannerConfig):
        with pytest.raises(ValueError, match="learning_rate.*positive and finite|finite learning_rate > 0"):
            cls(learning_rate=rate)


def test_atomic_path_removes_only_stale_partial_files_of_its_target(tmp_path):
    target = tmp_path / "x.json"
    stale, fresh = tmp_path / ".x.json.abc_1234.partial", tmp_path / ".x.json.def_5678.partial"
    other = tmp_path / ".x.json.json.ghi_9012.partial"  # a partial file of x.json.json, not of x.json
    unrelated = tmp_path / "notes.partial"
    old = time.time() - 2 * 3600
    for p in (stale, fresh, other, unrelated):
        p.write_text("half")
    for p in (stale, other, unrelated):
        os.utime(p, (old, old))
    with atomic_path(target) as tmp:
        tmp.write_text("{}")
    assert target.read_text() == "{}"
    assert not stale.exists() and fresh.exists() and other.exists() and unrelated.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in (fresh, other, unrelated, target))
