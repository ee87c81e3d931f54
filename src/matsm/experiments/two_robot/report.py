"""A table's claims and its files: JSON, markdown and CSV (``report.write``), with its figures."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from matsm.experiments import report, stats
from matsm.experiments.two_robot.artifacts import curve, figure4
from matsm.experiments.two_robot.config import PAPER
from matsm.experiments.two_robot.play import cell_stats

ABLATIONS = ("_no_opt", "_no_restarts")  # Table 4's rows of a kind without a part of the planner
PAPER_STEPS = 2000  # the paper's episodes; its returns, sums over steps, scale with the length


@dataclass(frozen=True)
class Claim(stats.Record):
    """A paired difference decided against the paper's (None: only its direction is claimed),
    in our episodes' units (``paper_scaled``: the paper's difference times our episode length
    over its 2,000 steps, the rule that decides ``verdict``) and in the paper's own
    (``verdict_unscaled``), with the headroom a ceiling row leaves MADDPG and ours' share of it."""

    diff: float
    diff_ci: stats.Interval
    mde: float
    paper: float | None
    verdict: str
    n: int = 0
    p_t: float = float("nan")  # the paired t-test's (for Holm's correction: ``matsm holds``)
    paper_scaled: float | None = None
    verdict_unscaled: str = "undecided"
    headroom: float | None = stats.omitted()
    share: float | None = stats.omitted()

    @classmethod
    def of(cls, d: stats.Paired, effect: float | None, room: stats.Headroom | None = None, scale: float = 1.0):
        """The claim of a paired difference, decided against the paper's effect scaled to our episodes
        (``verdict``) and as the paper has it (``verdict_unscaled``). Without the paper's effect, only
        the claim's direction (ours above) is decided.

        Args:
            d: the paired difference (ours minus MADDPG, or a full planner minus its ablation).
            effect: the paper's difference; None: none.
            room: the headroom a ceiling row leaves MADDPG and ours' share of it; None: no ceiling.
            scale: the tables' ``max_steps`` over the paper's 2,000 steps.

        Returns:
            The claim.
        """
        scaled = None if effect is None else effect * scale
        return cls(d.diff, d.diff_ci, d.mde, effect, stats.verdict(d, 1, scaled), d.n, d.p_t, scaled,
                   stats.verdict(d, 1, effect), **(vars(room) if room else {}))


def scored(result: dict) -> dict:
    """``result`` with each cell's statistics recomputed from its scores (``cell_stats``: every
    row against its group's MADDPG cell, episode e of both from the same start) and its claims:
    how a table is scored when played, and how a table written before today's statistics is
    rescored from its JSON (``matsm rescore``).

    Args:
        result: a table's result (``run``'s, or its JSON read back), each cell with its ``scores``.

    Returns:
        A new result: each cell with its ``stats``, and the table's ``claim``.
    """
    groups = {}
    for g, rows_ in result["groups"].items():
        base = rows_.get("maddpg")
        groups[g] = {r: {**cell, "stats": cell_stats(cell["scores"], None if r == "maddpg" or base is None
                                                      else base["scores"])} for r, cell in rows_.items()}
    out = {**result, "groups": groups}
    return out | {"claim": claim(out)}


def rescore(path: str | Path) -> dict:
    """A table's JSON (``write``'s) scored again (``scored``); a table written before the budgets'
    env steps were recorded gets them from its config's MADDPG run.

    Args:
        path: the table's JSON file.

    Returns:
        The table's result, scored.

    Raises:
        ValueError: when the file is not a two-robot table's JSON (unknown keys, a config, group or cell
            that does not fit).
    """
    from matsm.config import from_dict
    from matsm.experiments.two_robot.config import TABLES, TwoRobotTablesConfig, env_steps

    result = json.loads(Path(path).read_text())
    groups = result.get("groups") if isinstance(result, dict) else None
    if (not isinstance(groups, dict) or not groups or result.get("table") not in TABLES
            or not isinstance(result.get("config"), dict)
            or not all(isinstance(rows_, dict) and all(isinstance(c, dict) and isinstance(c.get("scores"), list)
                                                       for c in rows_.values()) for rows_ in groups.values())):
        raise ValueError(f"{path} is not a two-robot table's JSON (matsm reproduce {'/'.join(TABLES)} writes them)")
    unknown = set(result) - KEYS
    if unknown:
        raise ValueError(f"{path}: unknown keys {', '.join(sorted(unknown))} (a table's are {', '.join(sorted(KEYS))})")
    try:
        cfg = from_dict(TwoRobotTablesConfig, result["config"], where=f"{path}: config")
    except (ValueError, TypeError) as err:
        raise ValueError(str(err)) from None
    for g, rows_ in groups.items():
        check_group(path, g, rows_, cfg.max_steps)
    if result["table"] != "table3" and "env_steps" not in result:
        steps = env_steps(cfg)
        result["env_steps"] = {g: steps[g] for g in groups}
    try:
        return scored(result)
    except (KeyError, TypeError, ValueError) as err:  # a cell whose fields are not a table's
        raise ValueError(f"{path} is not a two-robot table's JSON ({type(err).__name__}: {err})") from None


KEYS = {"table", "config", "groups", "models", "figure4", "env_steps", "claim"}  # a table's JSON's
CELL_KEYS = {"returns", "lengths", "fell", "gauges", "scores", "stats", "fell_share", "mean_length", "gauges_summary"}


def check_group(path, g: str, rows_: dict, max_steps: int) -> None:
    """A group's rows, as ``rescore`` takes them: paired (one score per episode, as many in every
    row), finite and bounded scores that are each episode's return of the scored agent, lengths
    of 1 to max_steps steps, an episode shorter than that only where the cube fell; the MADDPG
    row every claim is against; no unknown fields.

    Args:
        path: the table's JSON file, named in errors.
        g: the group's name.
        rows_: its rows, {row: cell}.
        max_steps: the tables' episode length (their config's).

    Raises:
        ValueError: when the group is not as above.
    """
    where = f"{path}: group {g}"
    if "maddpg" not in rows_:
        raise ValueError(f"{where} has no maddpg row, which its claims are against")
    for r, c in rows_.items():
        if set(c) - CELL_KEYS:
            raise ValueError(f"{where}, {r}: unknown fields {', '.join(sorted(set(c) - CELL_KEYS))}")
        scores = c["scores"]
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                   and abs(x) < stats.LARGEST for x in scores):
            raise ValueError(f"{where}, {r}: every score must be a finite number below {stats.LARGEST:g} in size")
        n = len(scores)
        if any(len(c.get(k, [])) != n for k in ("returns", "lengths", "fell")):
            raise ValueError(f"{where}, {r}: returns, lengths and fell must hold one entry per score ({n})")
        if any(s not in ret for s, ret in zip(scores, c["returns"])):
            raise ValueError(f"{where}, {r}: a score is not its episode's return of any agent")
        if any(not 1 <= n_ <= max_steps or (n_ < max_steps and not fell) for n_, fell in zip(c["lengths"], c["fell"])):
            raise ValueError(f"{where}, {r}: lengths must lie in [1, {max_steps}], shorter only where the cube fell")
    sizes = {len(c["scores"]) for c in rows_.values()}
    if len(sizes) > 1 or min(sizes) < 2:
        raise ValueError(f"{where}'s rows must hold the same number (2 or more) of scores, one per episode")


def claim(result: dict) -> dict:
    """Per group and row of ours: the verdict (``stats.verdict``) of its paired difference from
    MADDPG's cell against the paper's (its two cells' means), or, where the paper has no such
    cell (a curve's other budgets), of its direction (ours at least MADDPG's). With a ceiling
    row: the headroom it leaves MADDPG (the ceiling's mean minus MADDPG's) and ours' share.
    In Table 4 also each ablation's claim, "KIND - KIND_no_opt": the full planner minus the
    same model without that part, paired, against the paper's difference of the two.

    Args:
        result: a table's result, each cell with its ``stats`` (``scored``'s).

    Returns:
        {group: {row, or "KIND - KIND_ABLATION": Claim}}.
    """
    out: dict[str, dict] = {}
    scale = result.get("config", {}).get("max_steps", PAPER_STEPS) / PAPER_STEPS
    for g, rows_ in result["groups"].items():
        paper = PAPER[result["table"]].get(g, {})
        for r, cell in rows_.items():
            if r in ("maddpg", "ceiling") or cell["stats"].vs is None:
                continue
            known = r in paper and "maddpg" in paper
            room = None
            if "ceiling" in rows_:  # higher returns are better: stats.headroom's costs are their negatives
                m = {k: rows_[k]["stats"].mean for k in ("maddpg", "ceiling")}
                room = stats.headroom(-m["maddpg"], -cell["stats"].mean, -m["ceiling"])
            effect = paper[r][0] - paper["maddpg"][0] if known else None
            out.setdefault(g, {})[r] = Claim.of(cell["stats"].vs, effect, room, scale)
        for r in rows_:
            full = next((r.removesuffix(a) for a in ABLATIONS if r.endswith(a)), None)
            if full in rows_ and full in paper and r in paper:
                d = stats.paired(rows_[full]["scores"], rows_[r]["scores"])
                out.setdefault(g, {})[f"{full} - {r}"] = Claim.of(d, paper[full][0] - paper[r][0], scale=scale)
    return out


def fmt(s) -> str:
    """A cell's mean ± std, to two decimals.

    Args:
        s: the cell's statistics.

    Returns:
        The text.
    """
    return f"{s.mean:.2f} ± {s.std:.2f}"


def markdown(result: dict) -> str:
    """The table as markdown: its config, a line per cell (ours and the paper's, the paired difference
    from MADDPG, p values, falls, length, gauges), the claims, and the models' decodings of held-out windows.

    Args:
        result: the scored table (``scored``'s).

    Returns:
        The markdown.
    """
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
            pw = "-" if s.welch_p is None or math.isnan(s.welch_p) else f"{s.welch_p:.3g}"
            ps = "-" if s.student_p is None or math.isnan(s.student_p) else f"{s.student_p:.3g}"
            d = s.vs
            vs = f"{d.diff:+.2f} [{d.diff_ci[0]:+.2f}, {d.diff_ci[1]:+.2f}]" if d else "-"
            paper_cell = "-" if p is None else f"{p[0]:.2f} ± {p[1]:.2f}"
            lines.append(f"| {g} | {r} | {fmt(s)} | {paper_cell} | {vs} | {pw} | {ps} | "
                         f"{cell['fell_share']:.2f} | {cell['mean_length']:.0f} | {gauge} |")
    if result.get("claim"):
        lines += ["", "Claims: ours minus MADDPG (in Table 4 also each full planner minus its ablation), paired "
                  "[95% CI], against the paper's difference (its direction where the paper has no such cell)"
                  + (f"; the ceiling is MADDPG's {result['ceiling']['policy']} "
                  f"policy ({result['ceiling']['env_steps']:,} env steps)" if "ceiling" in result else "")
                  + f". Each claimed above 0 ({stats.RULE}), against the paper's difference scaled to our "
                  f"episodes: times {c['max_steps']} / {PAPER_STEPS} steps (its returns are sums over steps); "
                  "the verdict against the paper's own number is named where it differs.", ""]
        for g, rows_ in result["claim"].items():
            for r, c in rows_.items():
                paper_d = "its direction" if c.paper is None else f"{c.paper:+.2f}, scaled {c.paper_scaled:+.2f}"
                other = "" if c.verdict_unscaled == c.verdict else f" (against the paper's own: {c.verdict_unscaled})"
                room = "" if c.headroom is None else (
                    f"; headroom (ceiling minus MADDPG) {c.headroom:+.2f}, ours' share "
                    + ("-" if math.isnan(c.share) else f"{c.share:.0%}"))
                lines.append(f"- {g}, {r}: {c.diff:+.2f} [{c.diff_ci[0]:+.2f}, {c.diff_ci[1]:+.2f}] "
                             f"(MDE {c.mde:.2f}; paper {paper_d}): **{c.verdict}**{other}{room}")
    if any(result.get("models", {}).values()):
        lines += ["", "Decodings of held-out windows (mean distance over a segment, m; the object truly moved "
                  "the last column): the encoder's latent, the prior's mean, prior samples", "",
                  "| model | posterior: object / hands | z = 0 | prior samples | object moved |",
                  "|---|---|---|---|---|"]
        for name, e in result["models"].items():
            if e:
                lines.append(f"| {name} | " + " | ".join(f"{e[k]['object']:.3f} / {e[k]['hands']:.3f}"
                                                         for k in ("posterior", "zero", "prior"))
                             + f" | {e['object_moved']:.3f} |")
    return "\n".join(lines) + "\n"


def rows(result: dict) -> list[list]:
    """The table as CSV rows: a header, then a row per cell.

    Args:
        result: the scored table (``scored``'s).

    Returns:
        The rows, lists of values.
    """
    out = [["table", "group", "row", "mean", "std", "n", "welch_p", "student_p", "fell_share", "mean_length"]]
    for g, cells_ in result["groups"].items():
        for r, cell in cells_.items():
            s = cell["stats"]
            out.append([result["table"], g, r, s.mean, s.std, s.n, "" if s.welch_p is None else s.welch_p,
                        "" if s.student_p is None else s.student_p, cell["fell_share"], cell["mean_length"]])
    return out


def write(result: dict, out: str | Path, episodes: dict | None = None) -> list[Path]:
    """The table (JSON, markdown, CSV); with ``episodes``, them (TABLE_episodes.npz) and Figure 4's
    panels; Table 2 of several budgets also as a curve (``curve``).

    Args:
        result: the scored table (``scored``'s); Figure 4's panels are recorded in it.
        out: the folder the files go to.
        episodes: the table's episodes (``run``'s); None: neither they nor Figure 4.

    Returns:
        Every path written.
    """
    from matsm.io import atomic_path

    paths = [curve(result, out)] if result["table"] == "table2" and len(result["groups"]) > 1 else []
    if episodes:
        paths += figure4(result, episodes, out)
        path = Path(out) / f"{result['table']}_episodes.npz"
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **{f"{k}/{part}": v for k, ep in episodes.items() for part, v in ep.items()})
        paths.append(path)
    return report.write(out, result["table"], result, markdown(result), rows(result)) + paths
