"""Tables 2, 3 and 4 (Sec. 5.2-5.3 and the appendix): latent MPC against MADDPG in the two-robot domain.

Every cell plays ``episodes`` episodes from the same starts: episode e is the scene of seed
``seed + e`` (``two_robot.TwoRobot``'s starts) with the key ``PRNGKey(seed + e)``, each agent
following its policy, until the object falls or ``max_steps``. A policy is MADDPG's saved
actor (an action per step, no noise) or ours: MPC with Algorithm 1 on a trained model of
both agents, the plan over k segments, the first executed. The first past of our planners
is the arms at rest (``mpc.at_rest``; the scene starts at rest, so it is a past the physics
can produce). The score is the paper's: the return of the scored agent (the paper's reward,
``two_robot``), agent 0 in the cooperative task, the pusher or the keeper in push/keep.

* **Table 2** (cooperative): MADDPG at a budget (a policy its run names: the paper's
  ``short`` and ``long``, or any others) playing both arms, against both arms ours, on the
  mutual-information model trained on the replay data up to the same step. In the cooperative
  task each of our arms plans for itself with the shared cost and the best case over the
  other's samples (the paper's max-max). With ``models_per_budget`` one model config serves
  every budget, and Table 2 is the paper's claim as a curve: MADDPG's return and ours against
  env steps (``table2_curve.png``), paired at each budget.
* **Table 3** (push/keep): MADDPG trained on push/keep against itself; ours as the pusher
  against MADDPG's keeper and as the keeper against MADDPG's pusher, max-min against the
  zero-sum cost; "co-op" is the cooperative short model, "comp" the model of push/keep's data.
* **Table 4** (cooperative ablations): the conditional and gradient-penalty models, and
  each kind without optimisation (``no_optimisation_restarts`` restarts, 0 iterations, the
  best case chosen) and without restarts (N = 1).

Ours, since the paper leaves them open: the planning cost (``two_robot.PushCost``: the
object's distance from the nearest edge, plus ``reach`` times the pushers' hands' distance
to it), the Adam step on the latents, and each arm planning for itself in the cooperative task.

Statistics (``matsm.experiments.stats``): each cell's mean, sd and IQM with bootstrap 95%
intervals; each row against the MADDPG cell of its group paired (episode e of both starts
alike), with Welch's and Student's two-sided t-tests beside it (the paper's kind); the claim
(``claim``): each row of ours against MADDPG decided by the paired interval, and with a
``ceiling`` (a MADDPG policy of more steps, say 3.3M, played as a row of every cooperative
group on the same starts) the headroom it leaves MADDPG and ours' share of it. Gauges of
every planned decision: the cost its first segment predicts against the cost the executed
segment achieves (the real steps, both arms as they moved), and the mean distance between the
predicted and the real object and own hand over that segment.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import warnings
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import jax
import numpy as np

from matsm.config import to_dict
from matsm.experiments import report, stats
from matsm.io import shown
from matsm.planning import PlannerConfig
from matsm.planning.mpc import OBJECTIVES, Planner, host_episode
from matsm.progress import progress_bar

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


def load(path: str | Path, **overrides) -> TwoRobotTablesConfig:
    """A TwoRobotTablesConfig from a TOML file; keyword arguments that are not None replace its fields."""
    from matsm.config import load_toml

    return load_toml(TwoRobotTablesConfig, path, **{k: v for k, v in overrides.items() if v is not None})


def moved(path: str | Path, out: str | Path) -> TwoRobotTablesConfig:
    """The tables config of ``path`` with every MADDPG run, model run and data file it names
    moved under ``out``: each named config is rewritten there on top of the original (the
    demo runs the small tables in its own folder)."""
    path, out = Path(path).absolute(), Path(out).absolute()
    cfg = load(path, out=str(out))
    (out / "configs").mkdir(parents=True, exist_ok=True)

    def move(name: str, data: bool) -> str:
        stem = Path(name).stem
        text = f'base = "{Path(name).absolute()}"\nout = "{out / stem}"\n'
        if data:
            text += f'\n[data]\nfile = "{out / "data" / stem}.npz"\n'
        (out / "configs" / f"{stem}.toml").write_text(text)
        return str(out / "configs" / f"{stem}.toml")

    return dataclasses.replace(cfg, maddpg=move(cfg.maddpg, False), maddpg_push_keep=move(cfg.maddpg_push_keep, False),
                               comp=move(cfg.comp, True),
                               **{k: tuple(move(n, True) for n in getattr(cfg, k)) for k in KINDS})


# -- what the cells need: MADDPG's runs, replay data, models -----------------------------------


def maddpg_run(config: str, policy: str, progress: bool = True):
    """The MADDPG run of ``config`` with ``policy`` saved and its replay data flushed past it:
    trained (or resumed) up to the first checkpoint at or after the policy's step, if needed."""
    from matsm.baselines.maddpg_run import MADDPGRun, load_config, train

    cfg = load_config(config)
    started = (Path(cfg.out) / "config.json").exists()
    if (need := cfg.step_of(policy)) is None:
        raise ValueError(f"{config}: no policy named {policy!r} (named: {', '.join(cfg.names)}, final)")
    upto = min(cfg.steps, -(-need // cfg.checkpoint_every) * cfg.checkpoint_every)
    done = MADDPGRun.open(cfg.out).latest() if started else None
    if done is None or done < upto:
        train(cfg, resume=started, progress=progress, stop_after=upto - (done or 0))
    return MADDPGRun.open(cfg.out)


def model(config: str, maddpg: str, policy: str, progress: bool = True):
    """(model, params, data) of a model config, its data file first written from the MADDPG
    run's replay data up to ``policy`` if missing, then trained unless its run is finished."""
    from matsm.baselines.maddpg_run import replay_dataset
    from matsm.data import save
    from matsm.experiments.runs import trained_model
    from matsm.runs import load_config

    file = Path(load_config(config).data.file)
    if not file.exists():
        save(file, replay_dataset(maddpg_run(maddpg, policy, progress), policy))
    return trained_model(config, progress)


def maddpg_actor(config: str, policy: str, progress: bool = True):
    from matsm.baselines.maddpg import Actor
    from matsm.baselines.maddpg_run import load_policy

    return Actor(*load_policy(maddpg_run(config, policy, progress), policy))


# -- the cells ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Cell:
    """One row of a table: the task, each agent's policy, the scored agent and the MADDPG cell it is tested against."""

    table: str
    group: str  # Tables 2 and 4: the budget; Table 3: "push" or "keep"
    row: str
    task: str  # "coop" or "push_keep"
    scored: int
    baseline: str = "maddpg"  # the row of the same group that the t-tests compare with


def cells(cfg: TwoRobotTablesConfig, table: str) -> list[Cell]:
    first = ("maddpg", "ceiling") if cfg.ceiling else ("maddpg",)
    if table == "table2":
        return [Cell(table, b, r, "coop", 0) for b in cfg.budgets for r in (*first, "mi")]
    if table == "table4":
        kinds = [k for k in KINDS if k in cfg.table4_kinds]
        rows = (*first, *kinds, *(f"{k}_no_opt" for k in kinds),
                *(f"{k}_no_restarts" for k in kinds if k != "gradient"))  # the paper has no gradient row here
        return [Cell(table, b, r, "coop", 0) for b in cfg.budgets for r in rows]
    if table == "table3":
        return [Cell(table, g, r, "push_keep", a) for g, a in (("push", 0), ("keep", 1)) for r in ("maddpg", "coop", "comp")]
    raise ValueError(f"unknown table {table!r}; choose one of {', '.join(TABLES)}")


def maddpg_policy(cfg: TwoRobotTablesConfig, cell: Cell) -> str:
    """The cooperative MADDPG policy a cell plays: its budget's, or the ceiling's."""
    return cfg.ceiling if cell.row == "ceiling" else cell.group


def planner_config(cfg: TwoRobotTablesConfig, row: str, cooperative: bool) -> PlannerConfig:
    p = dataclasses.replace(cfg.planner, aggregate="best" if cooperative else "worst")
    if row.endswith("_no_opt"):
        return dataclasses.replace(p, restarts=cfg.no_optimisation_restarts, iterations=0)
    if row.endswith("_no_restarts"):
        return dataclasses.replace(p, restarts=1)
    return p


def policies(cfg: TwoRobotTablesConfig, cell: Cell, cost, progress: bool = True) -> tuple:
    """The cell's two policies."""
    if cell.task == "coop":
        if cell.row in ("maddpg", "ceiling"):
            actor = maddpg_actor(cfg.maddpg, maddpg_policy(cfg, cell), progress)
            return actor, actor
        m, params, _ = model(*model_config(cfg, cell), progress)
        ours = Planner(m, params, cost, planner_config(cfg, cell.row, True), objective="shared")
        return ours, ours
    adversary = maddpg_actor(cfg.maddpg_push_keep, cfg.push_keep_policy, progress)
    if cell.row == "maddpg":
        return adversary, adversary
    m, params, _ = model(*model_config(cfg, cell), progress)
    ours = Planner(m, params, cost, planner_config(cfg, cell.row, False), objective="zero_sum")
    return (ours, adversary) if cell.scored == 0 else (adversary, ours)


def decision_gauges(cost, objective: str, agent: int, ep, h: int) -> dict:
    """Per planned decision of ``agent`` in a host episode: its first segment's predicted cost
    and the cost the executed steps achieved (both as the agent's objective: negated for the
    keeper), and the mean distance between predicted and real object and own hand over them."""
    obj = OBJECTIVES[objective](cost, agent)
    real = np.asarray(ep.features)
    out = {"predicted_cost": [], "achieved_cost": [], "object_error": [], "hand_error": []}
    for d in range(ep.predicted[agent].shape[0]):
        steps = real[d * h:(d + 1) * h]  # the states at which the segment's actions were taken
        n = len(steps)
        own, (other,) = np.asarray(ep.predicted[agent][d, :n]), (np.asarray(o[d, :n]) for o in ep.against[agent])
        f = own.shape[-1] - 2
        out["predicted_cost"].append(float(obj(own[:, :f], (other[:, :f],))))
        out["achieved_cost"].append(float(obj(steps[:, agent], (steps[:, 1 - agent],))))
        out["object_error"].append(float(np.linalg.norm(own[:, 16:18] - steps[:, agent, 16:18], axis=-1).mean()))
        out["hand_error"].append(float(np.linalg.norm(own[:, 12:14] - steps[:, agent, 12:14], axis=-1).mean()))
    return out


def play(cfg: TwoRobotTablesConfig, cell: Cell, pols: tuple, cost, progress: bool = True) -> dict:
    """The cell's episodes: both agents' returns, lengths, falls and, for each planning agent, its gauges."""
    from matsm.envs import config_of
    from matsm.envs.two_robot import TwoRobotHost

    env_cfg = config_of(f"two_robot_{cell.task}", max_steps=cfg.max_steps)
    returns, lengths, fell, gauges, episodes = [], [], [], {}, []
    with progress_bar(f"{cell.table} {cell.group} {cell.row}", total=cfg.episodes, unit="episodes",
                      enabled=progress) as bar:
        for e in range(cfg.episodes):
            host = TwoRobotHost(env_cfg, seed=cfg.seed + e)
            ep = host_episode(host, pols, jax.random.PRNGKey(cfg.seed + e))
            returns.append(host.returns.tolist())
            lengths.append(int(ep.actions.shape[0]))
            fell.append(bool(host.env.fell[0]))
            episodes.append({"qpos": np.stack(host.trace), "features": np.asarray(ep.features)})
            for a, p in enumerate(pols):
                if isinstance(p, Planner):
                    g = decision_gauges(cost, p.objective, a, ep, p.steps)
                    for k, v in g.items():
                        gauges.setdefault(f"{a}/{k}", []).extend(v)
            bar.advance(1)
    return {"returns": returns, "lengths": lengths, "fell": fell, "gauges": gauges}, episodes


def cell_stats(values, against=None) -> dict:
    """A cell's ``stats.describe``; against its baseline's scores (MADDPG's, from the same
    episode seeds, so episode e of each starts alike) the paired comparison of the two
    (``vs``: this cell minus the baseline), and Welch's and Student's p (the paper's kind)."""
    from scipy import stats as st

    v = np.asarray(values, float)
    out = stats.describe(v)
    if against is not None:
        a = np.asarray(against, float)
        with warnings.catch_warnings():  # scores of no spread give NaN, which the tables print as such
            warnings.simplefilter("ignore", RuntimeWarning)
            out["welch_p"] = float(st.ttest_ind(v, a, equal_var=False).pvalue)
            out["student_p"] = float(st.ttest_ind(v, a).pvalue)
            if v.shape == a.shape:
                out["vs"] = stats.paired(v, a)
    return out


def summarize_gauges(gauges: dict) -> dict:
    out = {}
    for key, v in gauges.items():
        out[key] = float(np.mean(v)) if v else math.nan
    for a in (0, 1):
        if f"{a}/predicted_cost" in gauges:
            gap = np.subtract(gauges[f"{a}/achieved_cost"], gauges[f"{a}/predicted_cost"])
            out[f"{a}/cost_gap"] = float(gap.mean())
            out[f"{a}/decisions"] = len(gap)
    return out


def prior_errors(model, params, data, episodes, windows: int = 256, seed: int = 0) -> dict:
    """Do a joint model's decodings continue the past they are given? On ``windows`` windows
    of the held-out ``episodes``: the mean distance over the segment between the decoded and
    the true object and hands (arm 0's view of the object, both hands), decoding the
    encoder's latent, the prior's mean (0) and prior samples; and how far the object truly
    moved. Prior decodings that miss by far more than the encoder's mean a model whose latent
    carries the future rather than what the past leaves open: planning from the prior then
    exploits it."""
    from matsm.data import Segments

    seg = Segments(data, model.horizon, joint=True, episodes=episodes)
    idx = np.random.default_rng(seed).choice(len(seg), min(windows, len(seg)), replace=False)
    past, future = seg.batch(np.asarray(idx))
    f = np.asarray(future)

    def errors(out):
        out = np.asarray(out)
        return {"object": float(np.linalg.norm(out[:, :, 0, 16:18] - f[:, :, 0, 16:18], axis=-1).mean()),
                "hands": float(np.linalg.norm(out[:, :, :, 12:14] - f[:, :, :, 12:14], axis=-1).mean())}

    decoded = three_decodings(model, params, past, future, jax.random.PRNGKey(seed))
    return {k: errors(v) for k, v in decoded.items()} | {
        "object_moved": float(np.linalg.norm(f[:, :, 0, 16:18] - np.asarray(past)[:, -1:, 0, 16:18], axis=-1).mean())}


@partial(jax.jit, static_argnames="model")
def three_decodings(model, params, past, future, key) -> dict:
    """A joint model's futures [B, H, 2, C] from pasts [B, H, 2, C]: decoded from the encoder's
    latent of the true future, the prior's mean (0) and a prior sample."""
    from matsm.models import tsm

    b, h = past.shape[:2]
    k_eps, k_prior = jax.random.split(key)
    eps = jax.random.normal(k_eps, (b, model.latent))
    _, z = tsm.elbo_terms(model.module, params["tsm"], past.reshape(b, h, -1), future.reshape(b, h, -1), eps)
    return {"posterior": model.decode(params, past, z), "zero": model.decode(params, past, 0 * z),
            "prior": model.decode(params, past, jax.random.normal(k_prior, z.shape))}


def budget_config(cfg: TwoRobotTablesConfig, name: str, budget: str) -> str:
    """A model config for one budget (``models_per_budget``): ``name`` with its run at
    OUT/models/STEM-BUDGET and its data the MADDPG run's replay up to the budget, at
    OUT/data/MADDPG-BUDGET.npz (one file for every kind), written to OUT/configs/."""
    out, stem = Path(cfg.out).absolute(), f"{Path(name).stem}-{budget}"
    path = out / "configs" / f"{stem}.toml"
    text = (f'base = "{Path(name).absolute()}"\nout = "{out / "models" / stem}"\n\n'
            f'[data]\nfile = "{out / "data" / Path(cfg.maddpg).stem}-{budget}.npz"\n')
    if not path.exists() or path.read_text() != text:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return str(path)


def model_config(cfg: TwoRobotTablesConfig, cell: Cell) -> tuple[str, str, str]:
    """(the model config of a cell of ours, the MADDPG config and policy of its data)."""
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
    """A cell's model's ``prior_errors`` on its run's validation episodes; {} for the conditional kind."""
    from matsm.runs import load_config, split_episodes

    name, maddpg, policy = model_config(cfg, cell)
    m, params, data = model(name, maddpg, policy, progress)
    if m.name != "joint":
        return {}
    t = load_config(name).train
    return prior_errors(m, params, data, split_episodes(data.episodes, t.validation, t.seed)[1])


def cell_key(cfg: TwoRobotTablesConfig, cell: Cell) -> dict:
    """Everything a cell's episodes depend on: cells of equal keys (Table 4's MADDPG and
    mutual-information rows are Table 2's; Table 3's MADDPG rows are one set of episodes,
    scored for either agent) are played once, in OUT/cells/."""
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
    from matsm.runs import load_config

    key["maddpg"] = to_dict(maddpg_run.load_config(key["maddpg"]))  # what the files say, not their names
    if "model" in key:
        key["model"] = to_dict(load_config(key["model"]))
    return key


def save_cell(path: Path, key: dict, played: dict, eps: list) -> None:
    from matsm.io import atomic_path

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path.with_suffix(".npz")) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **{f"{e}/{part}": v for e, ep in enumerate(eps) for part, v in ep.items()})
    with atomic_path(path.with_suffix(".json")) as tmp:
        tmp.write_text(json.dumps({"key": key, "played": played}))


def run(cfg: TwoRobotTablesConfig, table: str, progress: bool = True) -> tuple[dict, dict]:
    """One table: every cell's episodes, statistics against its MADDPG cell, gauges; and the
    episodes themselves, {"GROUP/ROW/E": {"qpos": [T + 1, nq], "features": [T + 1, 2, 21]}}."""
    from matsm.envs import config_of
    from matsm.envs.two_robot import PushCost

    result, episodes = {"table": table, "config": to_dict(cfg), "groups": {}, "models": {}}, {}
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
        group = result["groups"].setdefault(cell.group, {})
        base = group.get(cell.baseline)
        played = {**played, "scores": [r[cell.scored] for r in played["returns"]]}
        group[cell.row] = {**played, "stats": cell_stats(played["scores"], base and base["scores"]),
                           "fell_share": float(np.mean(played["fell"])), "mean_length": float(np.mean(played["lengths"])),
                           "gauges_summary": summarize_gauges(played["gauges"])}
    result["claim"] = claim(result)
    return result, episodes


def env_steps(cfg: TwoRobotTablesConfig) -> dict:
    """{budget: the env step of its MADDPG policy}; an unknown budget fails here, in one line."""
    from matsm.baselines.maddpg_run import load_config
    from matsm.config import ConfigError

    m = load_config(cfg.maddpg)
    policies_ = [*cfg.budgets, *([cfg.ceiling] if cfg.ceiling else [])]
    if missing := [b for b in policies_ if b not in m.names]:
        raise ConfigError(f"{cfg.maddpg} names no policy {', '.join(map(repr, missing))} (named: {', '.join(m.names)})")
    return {b: m.named[m.names.index(b)] for b in policies_}


def claim(result: dict) -> dict:
    """Per group and row of ours: the verdict (``stats.verdict``) of its paired difference from
    MADDPG's cell against the paper's (its two cells' means), or, where the paper has no such
    cell (a curve's other budgets), of its direction (ours at least MADDPG's). With a ceiling
    row: the headroom it leaves MADDPG (the ceiling's mean minus MADDPG's) and ours' share."""
    out = {}
    for g, rows_ in result["groups"].items():
        paper = PAPER[result["table"]].get(g, {})
        for r, cell in rows_.items():
            if r in ("maddpg", "ceiling") or "vs" not in cell["stats"]:
                continue
            d, known = cell["stats"]["vs"], r in paper and "maddpg" in paper
            effect = paper[r][0] - paper["maddpg"][0] if known else 1.0
            c = {"diff": d["diff"], "diff_ci": d["diff_ci"], "mde": d["mde"], "paper": effect if known else None,
                 "verdict": stats.verdict(d, effect, sign_only=not known)}
            if "ceiling" in rows_:  # higher returns are better: stats.headroom's costs are their negatives
                m = {k: rows_[k]["stats"]["mean"] for k in ("maddpg", "ceiling")}
                c |= stats.headroom(-m["maddpg"], -cell["stats"]["mean"], -m["ceiling"])
            out.setdefault(g, {})[r] = c
    return out


def fmt(s: dict) -> str:
    return f"{s['mean']:.2f} ± {s['std']:.2f}"


def markdown(result: dict) -> str:
    table, c = result["table"], result["config"]
    paper = PAPER[table]
    lines = [f"## {table}: {c['episodes']} episodes per cell of at most {c['max_steps']} steps, seed {c['seed']}",
             f"planner: N = {c['planner']['restarts']}, m = {c['planner']['opponent_samples']}, "
             f"k = {c['planner']['segments']}, {c['planner']['iterations']} iterations; reach {c['reach']}",
             *([] if "env_steps" not in result else ["budgets (MADDPG's env steps): " + ", ".join(
                 f"{g} {n:,}" for g, n in result["env_steps"].items())]), "",
             "| group | row | ours (mean ± std) | paper | minus MADDPG, paired [95% CI] | Welch p | Student p | fell | "
             "mean steps | predicted / achieved cost | object err (m) | hand err (m) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for g, rows in result["groups"].items():
        for r, cell in rows.items():
            s, gs = cell["stats"], cell["gauges_summary"]
            p = paper.get(g, {}).get(r)
            a = "0" if "0/predicted_cost" in gs else "1" if "1/predicted_cost" in gs else None
            gauge = (f"{gs[a + '/predicted_cost']:.2f} / {gs[a + '/achieved_cost']:.2f} | "
                     f"{gs[a + '/object_error']:.3f} | {gs[a + '/hand_error']:.3f}") if a else "- | - | -"
            pw = "-" if "welch_p" not in s or math.isnan(s["welch_p"]) else f"{s['welch_p']:.3g}"
            ps = "-" if "student_p" not in s or math.isnan(s["student_p"]) else f"{s['student_p']:.3g}"
            d = s.get("vs")
            vs = f"{d['diff']:+.2f} [{d['diff_ci'][0]:+.2f}, {d['diff_ci'][1]:+.2f}]" if d else "-"
            paper_cell = "-" if p is None else f"{p[0]:.2f} ± {p[1]:.2f}"
            lines.append(f"| {g} | {r} | {fmt(s)} | {paper_cell} | {vs} | {pw} | {ps} | "
                         f"{cell['fell_share']:.2f} | {cell['mean_length']:.0f} | {gauge} |")
    if result.get("claim"):
        lines += ["", "Claims: ours minus MADDPG, paired [95% CI], against the paper's difference (its direction "
                  "where the paper has no such cell)" + (f"; the ceiling is MADDPG's {result['ceiling']['policy']} "
                  f"policy ({result['ceiling']['env_steps']:,} env steps)" if "ceiling" in result else ""), ""]
        for g, rows_ in result["claim"].items():
            for r, c in rows_.items():
                paper_d = "its direction" if c["paper"] is None else f"{c['paper']:+.2f}"
                room = "" if "headroom" not in c else (
                    f"; headroom (ceiling minus MADDPG) {c['headroom']:+.2f}, ours' share "
                    + ("-" if math.isnan(c["share"]) else f"{c['share']:.0%}"))
                lines.append(f"- {g}, {r}: {c['diff']:+.2f} [{c['diff_ci'][0]:+.2f}, {c['diff_ci'][1]:+.2f}] "
                             f"(MDE {c['mde']:.2f}; paper {paper_d}): **{c['verdict']}**{room}")
    if any(result.get("models", {}).values()):
        lines += ["", "Decodings of held-out windows (mean distance over a segment, m; the object truly moved "
                  "the last column): the encoder's latent, the prior's mean, prior samples", "",
                  "| model | posterior: object / hands | z = 0 | prior samples | object moved |", "|---|---|---|---|---|"]
        for name, e in result["models"].items():
            if e:
                lines.append(f"| {name} | " + " | ".join(f"{e[k]['object']:.3f} / {e[k]['hands']:.3f}"
                                                         for k in ("posterior", "zero", "prior"))
                             + f" | {e['object_moved']:.3f} |")
    return "\n".join(lines) + "\n"


def rows(result: dict) -> list[list]:
    out = [["table", "group", "row", "mean", "std", "n", "welch_p", "student_p", "fell_share", "mean_length"]]
    for g, cells_ in result["groups"].items():
        for r, cell in cells_.items():
            s = cell["stats"]
            out.append([result["table"], g, r, s["mean"], s["std"], s["n"], s.get("welch_p", ""), s.get("student_p", ""),
                        cell["fell_share"], cell["mean_length"]])
    return out


# -- Figure 4: the behaviours the paper shows, found in the tables' own episodes -------------

FIGURE4 = {  # panel -> (table, group, row, what the episode shows)
    "together": ("table2", None, "mi", "both of our arms touch the cube at once, and it falls"),
    "in_turn": ("table2", None, "mi", "each of our arms touches the cube, never both at once, and it falls"),
    "alone": ("table2", None, "mi", "one of our arms pushes the cube off, the other never touches it (not the paper's)"),
    "out_of_reach": ("table3", "push", "maddpg", "neither arm touches the cube, which stays on"),
    "push_back": ("table3", "keep", "comp", "our keeper touches the cube while the pusher does, and it stays on"),
}


def touches(model, qpos) -> np.ndarray:
    """[T, 2]: whether any geom of each arm (links or hand) touches the cube, at each qpos [T, nq]."""
    import mujoco

    data, cube = mujoco.MjData(model), model.geom("object").id
    arm = {model.geom(f"{a}_{part}").id: i for i, a in enumerate(("left", "right")) for part in ("upper", "lower", "hand")}
    out = np.zeros((len(qpos), 2), bool)
    for t, q in enumerate(np.asarray(qpos)):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        for c in data.contact[:data.ncon]:
            other = c.geom2 if c.geom1 == cube else c.geom1 if c.geom2 == cube else None
            if other in arm:
                out[t, arm[other]] = True
    return out


def shows(panel: str, touching, fell: bool) -> bool:
    both, each = (touching[:, 0] & touching[:, 1]).any(), touching.any(0)
    if panel == "together":
        return fell and both
    if panel == "in_turn":
        return fell and each.all() and not both
    if panel == "alone":
        return fell and each.sum() == 1
    if panel == "out_of_reach":
        return not fell and not each.any()
    return not fell and both  # push_back


def figure4(result: dict, episodes: dict, out: str | Path, panels=None) -> list[Path]:
    """Each panel of Figure 4 that this table's episodes show: the first episode that shows
    it, rendered (MP4, GIF and a PNG strip: ``figure4_PANEL``). A panel no episode shows is
    listed in ``result["figure4"]`` as None."""
    from matsm.envs import config_of
    from matsm.envs.render import frames, write_strip, write_video
    from matsm.envs.two_robot import build_model

    found, paths = {}, []
    for panel, (table, group, row, _) in FIGURE4.items():
        if table != result["table"] or (panels is not None and panel not in panels):
            continue
        scene = build_model(config_of("two_robot_coop" if table == "table2" else "two_robot_push_keep"))
        found[panel] = None
        for key, ep in episodes.items():
            g, r, e = key.split("/")
            if r == row and (group is None or g == group) and shows(panel, touches(scene, ep["qpos"]),
                                                                    result["groups"][g][r]["fell"][int(e)]):
                images = frames(scene, ep["qpos"], camera="top")
                paths += [*write_video(images, Path(out) / f"figure4_{panel}"),
                          write_strip(images, Path(out) / f"figure4_{panel}")]
                found[panel] = key
                break
    result["figure4"] = found
    return paths


def curve(result: dict, out: str | Path) -> Path:
    """Table 2 as the sample-efficiency claim: each row's mean return (95% interval) against
    MADDPG's env steps at each budget, and ours minus MADDPG, paired, beneath."""
    from matsm.plot import plt, save_figure

    steps = result["env_steps"]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 6.0), sharex=True, height_ratios=(2, 1))
    for row, color in (("maddpg", "C1"), ("mi", "C0")):
        pts = [(steps[g], rows[row]["stats"]) for g, rows in result["groups"].items() if row in rows]
        x, m, lo, hi = (np.array(v) for v in zip(*((x, s["mean"], *s["mean_ci"]) for x, s in pts)))
        top.errorbar(x, m, [m - lo, hi - m], fmt="o-", ms=3, capsize=3, color=color,
                     label={"maddpg": "MADDPG", "mi": "ours (MPC on the mutual-information model)"}[row])
    for g, n in PAPER_STEPS.items():  # the paper's points, where a budget is the paper's
        for row, color in (("maddpg", "C1"), ("mi", "C0")):
            if steps.get(g) == n:
                top.plot(n, PAPER["table2"][g][row][0], "x", color=color, ms=7)
    if "ceiling" in result:  # the same episodes in every group
        c = next(iter(result["groups"].values()))["ceiling"]["stats"]
        top.axhline(c["mean"], color="C2", ls="--", lw=1,
                    label=f"ceiling: MADDPG at {result['ceiling']['env_steps']:,} steps")
        top.axhspan(*c["mean_ci"], color="C2", alpha=0.15, lw=0)
    top.set_ylabel(f"return of agent 0 ({result['config']['episodes']} episodes)")
    top.legend(fontsize=8, title="x: the paper's", title_fontsize=8)
    vs = [(steps[g], rows["mi"]["stats"]["vs"]) for g, rows in result["groups"].items()
          if "vs" in rows.get("mi", {}).get("stats", {})]
    if vs:
        x, d, lo, hi = (np.array(v) for v in zip(*((x, v["diff"], *v["diff_ci"]) for x, v in vs)))
        bottom.errorbar(x, d, [d - lo, hi - d], fmt="o-", ms=3, capsize=3, color="C0")
    bottom.axhline(0.0, color="black", lw=0.8)
    if max(steps.values()) > 10 * min(steps.values()):
        bottom.set_xscale("log")
    bottom.set_ylabel("ours minus MADDPG\n(paired, 95% CI)")
    bottom.set_xlabel("MADDPG's env steps (ours: its replay data up to there)")
    return save_figure(fig, Path(out) / "table2_curve.png")


def write(result: dict, out: str | Path, episodes: dict | None = None) -> list[Path]:
    """The table (JSON, markdown, CSV); with ``episodes``, them (TABLE_episodes.npz) and Figure 4's
    panels; Table 2 of several budgets also as a curve (``curve``)."""
    from matsm.io import atomic_path

    paths = [curve(result, out)] if result["table"] == "table2" and len(result["groups"]) > 1 else []
    if episodes:
        paths += figure4(result, episodes, out)
        path = Path(out) / f"{result['table']}_episodes.npz"
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **{f"{k}/{part}": v for k, ep in episodes.items() for part, v in ep.items()})
        paths.append(path)
    return report.write(out, result["table"], result, markdown(result), rows(result)) + paths
