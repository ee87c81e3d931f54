"""The cells of a table: what each plays, what its episodes depend on, and the table's run over them
(each cell played once, its episodes kept in OUT/cells/)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from matsm.config import to_dict
from matsm.experiments.runs import maddpg_actor, replay_model
from matsm.experiments.two_robot.config import (
    KINDS,
    TABLES,
    Cell,
    TwoRobotTablesConfig,
    budget_config,
    env_steps,
    planner_config,
)
from matsm.experiments.two_robot.play import play, prior_errors, summarize_gauges
from matsm.experiments.two_robot.report import scored
from matsm.io import shown
from matsm.planning.mpc import Planner


def cells(cfg: TwoRobotTablesConfig, table: str) -> list[Cell]:
    """A table's cells, group by group: each group's MADDPG row (and ceiling row) first, then ours.

    Args:
        cfg: the tables' config.
        table: "table2", "table3" or "table4".

    Returns:
        The cells: per budget, Table 2's "mi" and Table 4's kinds with their ablations; Table 3's "coop" and
        "comp" as the pusher (agent 0 scored) and the keeper (agent 1).

    Raises:
        ValueError: when ``table`` is not one of ``TABLES``.
    """
    first = ("maddpg", "ceiling") if cfg.ceiling else ("maddpg",)
    if table == "table2":
        return [Cell(table, b, r, "coop", 0) for b in cfg.budgets for r in (*first, "mi")]
    if table == "table4":
        kinds = [k for k in KINDS if k in cfg.table4_kinds]
        rows = (*first, *kinds, *(f"{k}_no_opt" for k in kinds),
                *(f"{k}_no_restarts" for k in kinds if k != "gradient"))  # the paper has no gradient row here
        return [Cell(table, b, r, "coop", 0) for b in cfg.budgets for r in rows]
    if table == "table3":
        return [Cell(table, g, r, "push_keep", a)
                for g, a in (("push", 0), ("keep", 1)) for r in ("maddpg", "coop", "comp")]
    raise ValueError(f"unknown table {table!r}; choose one of {', '.join(TABLES)}")


def maddpg_policy(cfg: TwoRobotTablesConfig, cell: Cell) -> str:
    """The cooperative MADDPG policy a cell plays: its budget's, or the ceiling's.

    Args:
        cfg: the tables' config.
        cell: a cooperative cell.

    Returns:
        The policy's name in the cooperative MADDPG run.
    """
    return cfg.ceiling if cell.row == "ceiling" else cell.group


def policies(cfg: TwoRobotTablesConfig, cell: Cell, cost, progress: bool = True) -> tuple:
    """The cell's two policies, MADDPG's run or our model trained first where it is not.

    Args:
        cfg: the tables' config.
        cell: the cell.
        cost: the task's planning cost (``PushCost``), for our planners.
        progress: show progress bars of the training and data writing this may need first.

    Returns:
        Agent 0's policy and agent 1's, each MADDPG's actor or our ``Planner`` (the shared cost and the
        best case in the cooperative task; the zero-sum cost and the worst case against MADDPG's in push/keep).
    """
    if cell.task == "coop":
        if cell.row in ("maddpg", "ceiling"):
            actor = maddpg_actor(cfg.maddpg, maddpg_policy(cfg, cell), progress)
            return actor, actor
        m, params, _ = replay_model(*model_config(cfg, cell), progress)
        ours = Planner(m, params, cost, planner_config(cfg, cell.row, True), objective="shared")
        return ours, ours
    adversary = maddpg_actor(cfg.maddpg_push_keep, cfg.push_keep_policy, progress)
    if cell.row == "maddpg":
        return adversary, adversary
    m, params, _ = replay_model(*model_config(cfg, cell), progress)
    ours = Planner(m, params, cost, planner_config(cfg, cell.row, False), objective="zero_sum")
    return (ours, adversary) if cell.scored == 0 else (adversary, ours)


def model_config(cfg: TwoRobotTablesConfig, cell: Cell) -> tuple[str, str, str]:
    """The model config of a cell of ours and the MADDPG run and policy of its data.

    Args:
        cfg: the tables' config.
        cell: a cell of ours (not a MADDPG or ceiling row).

    Returns:
        (model config, MADDPG config, policy), as ``runs.replay_model`` takes them: a cooperative row's kind
        at its budget; Table 3's "coop" the first budget's mutual-information model, "comp" ``cfg.comp``.
    """
    if cell.task == "coop":
        configs = getattr(cfg, cell.row.split("_no_")[0])
        if cfg.models_per_budget:
            return budget_config(cfg, configs[0], cell.group), cfg.maddpg, cell.group
        return configs[cfg.budgets.index(cell.group)], cfg.maddpg, cell.group
    if cell.row == "coop":
        first = budget_config(cfg, cfg.mi[0], cfg.budgets[0]) if cfg.models_per_budget else cfg.mi[0]
        return first, cfg.maddpg, cfg.budgets[0]
    return cfg.comp, cfg.maddpg_push_keep, cfg.push_keep_policy


def model_check(cfg: TwoRobotTablesConfig, cell: Cell, progress: bool = True) -> dict:
    """A cell's model's ``prior_errors`` on its run's validation episodes; {} for the conditional kind.

    Args:
        cfg: the tables' config.
        cell: a cell of ours.
        progress: show progress bars of the training and data writing this may need first.

    Returns:
        ``prior_errors``'s dict, or {} where the model is not a joint one.
    """
    from matsm.models.config import load_config
    from matsm.models.run import split_episodes

    name, maddpg, policy = model_config(cfg, cell)
    m, params, data = replay_model(name, maddpg, policy, progress)
    if m.name != "joint":
        return {}
    t = load_config(name).train
    return prior_errors(m, params, data, split_episodes(data.episodes, t.validation, t.seed)[1])


def cell_key(cfg: TwoRobotTablesConfig, cell: Cell) -> dict:
    """Everything a cell's episodes depend on: cells of equal keys (Table 4's MADDPG and
    mutual-information rows are Table 2's; Table 3's MADDPG rows are one set of episodes,
    scored for either agent) are played once, in OUT/cells/.

    Args:
        cfg: the tables' config.
        cell: the cell.

    Returns:
        The key, JSON's kinds of values only: the MADDPG and model configs as their contents, not their names.
    """
    key = {"task": cell.task, "seed": cfg.seed, "episodes": cfg.episodes, "max_steps": cfg.max_steps}
    if cell.task == "coop":
        key |= {"maddpg": cfg.maddpg, "budget": maddpg_policy(cfg, cell)}
    else:
        key |= {"maddpg": cfg.maddpg_push_keep, "policy": cfg.push_keep_policy}
        if cell.row != "maddpg":
            key |= {"ours": cell.scored}
    if cell.row not in ("maddpg", "ceiling"):
        key |= {"model": model_config(cfg, cell)[0]}
    if "model" in key:
        key |= {"reach": cfg.reach, "planner": to_dict(planner_config(cfg, cell.row, cell.task == "coop"))}
    from matsm.baselines import maddpg_run
    from matsm.models.config import load_config

    key["maddpg"] = to_dict(maddpg_run.load_config(str(key["maddpg"])))  # what the files say, not their names
    if "model" in key:
        key["model"] = to_dict(load_config(str(key["model"])))
    return key


def save_cell(path: Path, key: dict, played: dict, eps: list) -> None:
    """Write a played cell: its episodes' arrays as PATH.npz, then its key and measures as PATH.json.

    Args:
        path: the cell's file, less its suffix (OUT/cells/HASH).
        key: the cell's ``cell_key``.
        played: ``play``'s measures of its episodes.
        eps: ``play``'s episodes, {"qpos", "features"} each.
    """
    from matsm.io import atomic_path

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path.with_suffix(".npz")) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **{f"{e}/{part}": v for e, ep in enumerate(eps) for part, v in ep.items()})
    with atomic_path(path.with_suffix(".json")) as tmp:
        tmp.write_text(json.dumps({"key": key, "played": played}))


def run(cfg: TwoRobotTablesConfig, table: str, progress: bool = True) -> tuple[dict, dict]:
    """One table: every cell's episodes (played unless OUT/cells/ holds them), statistics against its
    MADDPG cell, gauges.

    Args:
        cfg: the tables' config.
        table: "table2", "table3" or "table4".
        progress: show progress bars (the episodes, and any training first).

    Returns:
        The result (``scored``'s: per group and row the cell's measures, scores and statistics; the
        claims; each model's ``model_check``) and the episodes themselves,
        {"GROUP/ROW/E": {"qpos": [T + 1, nq], "features": [T + 1, 2, 21]}}.
    """
    from matsm.envs import config_of
    from matsm.envs.two_robot import PushCost

    result: dict[str, Any] = {"table": table, "config": to_dict(cfg), "groups": {}, "models": {}}
    episodes: dict[str, dict] = {}
    if table != "table3":
        steps = env_steps(cfg)
        result["env_steps"] = {b: steps[b] for b in cfg.budgets}
        if cfg.ceiling:
            result["ceiling"] = {"policy": cfg.ceiling, "env_steps": steps[cfg.ceiling]}
    for cell in cells(cfg, table):
        name = None if cell.row in ("maddpg", "ceiling") else shown(model_config(cfg, cell)[0], cfg.out)
        if name is not None and name not in result["models"]:
            result["models"][name] = model_check(cfg, cell, progress)
        key = cell_key(cfg, cell)
        saved = Path(cfg.out) / "cells" / hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
        if saved.with_suffix(".json").exists() and json.loads(saved.with_suffix(".json").read_text())["key"] == key:
            played = json.loads(saved.with_suffix(".json").read_text())["played"]
            with np.load(saved.with_suffix(".npz")) as z:
                eps = [{part: z[f"{e}/{part}"] for part in ("qpos", "features")} for e in range(len(played["lengths"]))]
        else:
            cost = PushCost.of(config_of(f"two_robot_{cell.task}"), cfg.reach)
            played, eps = play(cfg, cell, policies(cfg, cell, cost, progress), cost, progress)
            save_cell(saved, key, played, eps)
        episodes |= {f"{cell.group}/{cell.row}/{e}": ep for e, ep in enumerate(eps)}
        result["groups"].setdefault(cell.group, {})[cell.row] = {
            **played, "scores": [r[cell.scored] for r in played["returns"]],
            "fell_share": float(np.mean(played["fell"])), "mean_length": float(np.mean(played["lengths"])),
            "gauges_summary": summarize_gauges(played["gauges"])}
    return scored(result), episodes
