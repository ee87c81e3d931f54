"""The tables' config, the paper's numbers, and what a cell's planner and model configs are."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from matsm.config import ConfigError, load_toml
from matsm.planning import PlannerConfig

TABLES = ("table2", "table3", "table4")


BUDGETS = ("short", "long")


KINDS = ("mi", "conditional", "gradient")


H = 20  # the paper's two-robot segments (mpc checks each model's against max_steps)


# the paper's numbers (mean, std): Tables 2 and 4 by budget and row, Table 3 by task and agent
PAPER = {
    "table2": {"short": {"maddpg": (-1.79, 0.76), "mi": (-0.72, 0.44)},
               "long": {"maddpg": (-0.79, 0.12), "mi": (-0.68, 0.42)}},
    "table3": {"push": {"maddpg": (-6.43, 3.97), "coop": (-5.52, 3.41), "comp": (-3.03, 3.54)},
               "keep": {"maddpg": (6.43, 3.97), "coop": (7.77, 3.12), "comp": (8.26, 2.81)}},
    "table4": {"short": {"maddpg": (-1.79, 0.76), "mi": (-0.72, 0.44), "conditional": (-0.73, 0.44),
                         "gradient": (-0.85, 0.33), "mi_no_opt": (-0.71, 0.42), "conditional_no_opt": (-0.83, 0.62),
                         "gradient_no_opt": (-0.94, 0.44), "mi_no_restarts": (-2.25, 3.29),
                         "conditional_no_restarts": (-1.24, 2.05)},
               # the paper prints MADDPG's long score as 0.79 here and -0.79 in Table 2
               "long": {"maddpg": (-0.79, 0.12), "mi": (-0.68, 0.42), "conditional": (-1.35, 2.07),
                        "gradient": (-1.11, 0.55), "mi_no_opt": (-0.97, 0.89), "conditional_no_opt": (-1.75, 2.79),
                        "gradient_no_opt": (-1.06, 2.10), "mi_no_restarts": (-1.10, 0.76),
                        "conditional_no_restarts": (-1.14, 2.17)}},
}


PAPER_STEPS = {"short": 650_000, "long": 3_300_000}  # MADDPG's env steps at the paper's budgets


@dataclass(frozen=True)
class TwoRobotTablesConfig:
    """Tables 2-4. Model configs are per budget (``budgets``' order); each is trained first
    unless its run is finished, on its ``data.file``, written first from the MADDPG run's replay
    data up to the budget's policy unless it exists; a MADDPG run is trained as far as needed."""

    out: str = "runs/two_robot_tables"
    maddpg: str = "configs/maddpg_two_robot_coop.toml"  # the cooperative run (its replay data: our models')
    maddpg_push_keep: str = "configs/maddpg_two_robot_push_keep.toml"
    push_keep_policy: str = "long"  # Table 3's MADDPG policy, and the "comp" model's data
    budgets: tuple[str, ...] = BUDGETS  # MADDPG policies of the cooperative run (its config's names)
    ceiling: str = ""  # a policy of that run (say "long") played as Tables 2 and 4's ceiling row; "" none
    models_per_budget: bool = False  # each kind's first config serves every budget (budget_config)
    mi: tuple[str, ...] = ("configs/two_robot_mi.toml", "configs/two_robot_mi_long.toml")
    conditional: tuple[str, ...] = ("configs/two_robot_conditional.toml", "configs/two_robot_conditional_long.toml")
    gradient: tuple[str, ...] = ("configs/two_robot_gradient.toml", "configs/two_robot_gradient_long.toml")
    comp: str = "configs/two_robot_comp.toml"  # the mutual-information model of push/keep's data
    table4_kinds: tuple[str, ...] = KINDS  # the model kinds of Table 4's rows (each with its ablations)
    planner: PlannerConfig = field(default_factory=lambda: PlannerConfig(segments=20))  # paper: N = m = 10, 30 it.
    no_optimisation_restarts: int = 20  # Table 4 (paper: 20)
    reach: float = 0.0  # PushCost's weight of the hands' distance to the object
    episodes: int = 20  # per cell (paper: 20)
    seed: int = 1000  # of the starts and keys: not the MADDPG or model seeds, and not tuned on
    max_steps: int = 2000  # per episode (paper: 2000)

    def __post_init__(self):
        if not self.budgets or len(set(self.budgets)) < len(self.budgets):
            raise ValueError(f"budgets must be distinct MADDPG policy names, got {list(self.budgets)}")
        for kind in KINDS:
            if len(getattr(self, kind)) < (1 if self.models_per_budget else len(self.budgets)):
                raise ValueError(f"{kind} needs a model config for each budget {list(self.budgets)} "
                                 "(or one, with models_per_budget)")
        if not self.table4_kinds or any(k not in KINDS for k in self.table4_kinds):
            raise ValueError(f"table4_kinds must be among {', '.join(KINDS)}, got {list(self.table4_kinds)}")
        if self.episodes < 2:
            raise ValueError("episodes must be at least 2 (a standard deviation needs two)")
        if self.max_steps < H or self.max_steps % H:
            raise ValueError(f"max_steps ({self.max_steps}) must be whole segments of {H} steps")
        if self.reach < 0 or self.no_optimisation_restarts < 1:
            raise ValueError("reach must be >= 0 and no_optimisation_restarts >= 1")


@dataclass(frozen=True)
class Cell:
    """One row of a table: the task, each agent's policy and the scored agent (tested against its
    group's MADDPG row)."""

    table: str
    group: str  # Tables 2 and 4: the budget; Table 3: "push" or "keep"
    row: str
    task: str  # "coop" or "push_keep"
    scored: int


def load(path: str | Path, **overrides) -> TwoRobotTablesConfig:
    """A TwoRobotTablesConfig from a TOML file; keyword arguments that are not None replace its fields.

    Args:
        path: the TOML file (``base`` as ``matsm.config.load_toml`` takes it).
        **overrides: fields to replace; None ones are ignored.

    Returns:
        The tables' config.
    """

    return load_toml(TwoRobotTablesConfig, path, **overrides)


def moved(path: str | Path, out: str | Path) -> TwoRobotTablesConfig:
    """The tables config of ``path`` with every MADDPG run, model run and data file it names
    moved under ``out``: each named config is rewritten there on top of the original (the
    demo runs the small tables in its own folder).

    Args:
        path: the tables config's TOML file.
        out: the folder everything moves under, the tables' ``out`` too; the configs go to OUT/configs/.

    Returns:
        The tables' config, naming the rewritten configs.

    Raises:
        ConfigError: when a config it names is not a file (relative to the working folder).
    """
    path, out = Path(path).absolute(), Path(out).absolute()
    cfg = load(path, out=str(out))
    (out / "configs").mkdir(parents=True, exist_ok=True)

    def move(name: str, data: bool) -> str:
        if not Path(name).is_file():
            raise ConfigError(f"{path} names {name}, which is not a file here ({Path.cwd()})")
        stem = Path(name).stem
        text = f'base = "{Path(name).absolute()}"\nout = "{out / stem}"\n'
        if data:
            text += f'\n[data]\nfile = "{out / "data" / stem}.npz"\n'
        (out / "configs" / f"{stem}.toml").write_text(text)
        return str(out / "configs" / f"{stem}.toml")

    kinds: dict[str, Any] = {k: tuple(move(n, True) for n in getattr(cfg, k)) for k in KINDS}
    return dataclasses.replace(cfg, maddpg=move(cfg.maddpg, False), maddpg_push_keep=move(cfg.maddpg_push_keep, False),
                               comp=move(cfg.comp, True), **kinds)


def planner_config(cfg: TwoRobotTablesConfig, row: str, cooperative: bool) -> PlannerConfig:
    """A row's planner config: ``cfg.planner`` with the best case over the other's samples (cooperative)
    or the worst (push/keep); without optimisation (``_no_opt``) ``no_optimisation_restarts``
    restarts of 0 iterations, without restarts (``_no_restarts``) one.

    Args:
        cfg: the tables' config.
        row: the cell's row ("mi", "mi_no_opt", "conditional_no_restarts", ...).
        cooperative: the cooperative task (max-max) rather than push/keep (max-min).

    Returns:
        The planner config.
    """
    p = dataclasses.replace(cfg.planner, aggregate="best" if cooperative else "worst")
    if row.endswith("_no_opt"):
        return dataclasses.replace(p, restarts=cfg.no_optimisation_restarts, iterations=0)
    if row.endswith("_no_restarts"):
        return dataclasses.replace(p, restarts=1)
    return p


def budget_config(cfg: TwoRobotTablesConfig, name: str, budget: str) -> str:
    """A model config for one budget (``models_per_budget``): ``name`` with its run at
    OUT/models/STEM-BUDGET and its data the MADDPG run's replay up to the budget, at
    OUT/data/MADDPG-BUDGET.npz (one file for every kind), written to OUT/configs/.

    Args:
        cfg: the tables' config (its ``out`` and ``maddpg``).
        name: the model config to start from.
        budget: the MADDPG policy's name.

    Returns:
        The written config's path (rewritten only where its text differs).
    """
    out, stem = Path(cfg.out).absolute(), f"{Path(name).stem}-{budget}"
    path = out / "configs" / f"{stem}.toml"
    text = (f'base = "{Path(name).absolute()}"\nout = "{out / "models" / stem}"\n\n'
            f'[data]\nfile = "{out / "data" / Path(cfg.maddpg).stem}-{budget}.npz"\n')
    if not path.exists() or path.read_text() != text:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return str(path)


def env_steps(cfg: TwoRobotTablesConfig) -> dict:
    """{budget: the env step of its MADDPG policy}; an unknown budget fails here, in one line.

    Args:
        cfg: the tables' config (its ``maddpg``, ``budgets`` and ``ceiling``).

    Returns:
        The env steps by policy name, the ceiling's included.

    Raises:
        ConfigError: when a budget or the ceiling is not a policy of the MADDPG run.
    """
    from matsm.baselines.maddpg_run import load_config
    from matsm.config import ConfigError

    m = load_config(cfg.maddpg)
    try:
        return {b: m.step_of(b) for b in [*cfg.budgets, *([cfg.ceiling] if cfg.ceiling else [])]}
    except ConfigError as err:
        raise ConfigError(f"{cfg.maddpg}: {err}") from None
