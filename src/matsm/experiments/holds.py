"""What holds: the family of the paper's claims that README's What holds decides, each by the
one rule (``stats.verdict``) from its committed results file, and the family corrected for
multiplicity by Holm's step-down procedure on the claims' paired t-test p-values: a claim
decided (holds, holds smaller or larger, reversed) whose Holm-adjusted p is 0.05 or more is
undecided after the correction. ``matsm holds`` writes ``holds.{json,md,csv}``; it plays
nothing."""

from __future__ import annotations

import json
from pathlib import Path

from matsm.experiments import report, stats

DECIDED = ("holds", "holds, smaller", "holds, larger", "reversed")


def table1(path: str) -> list[dict]:
    """Table 1's claims: per row and baseline, ours below it.

    Args:
        path: Table 1's results JSON.

    Returns:
        One {"claim", "verdict", "p", "n"} per row and baseline; p and n of the headline prey's paired comparison.
    """
    r = json.loads(Path(path).read_text())
    prey = r["headline_prey"]
    return [{"claim": f"Table 1, {row.replace('_', ' ')}: ours below {c.replace('_', ' ')}",
             "verdict": r["claim"][row][c], "p": r["comparisons"][prey][row][c]["p_t"],
             "n": r["comparisons"][prey][row][c]["n"]} for row in r["claim"] for c in r["claim"][row]]


def two_robot(path: str, label: str, keep=lambda group, row: True) -> list[dict]:
    """The claims of a two-robot table (Table 2, 3 or 4): one per group and row.

    Args:
        path: the table's results JSON.
        label: the claims' name, before each one's group and row.
        keep: ``keep(group, row)``: whether that claim belongs to the family (every one by default).

    Returns:
        One {"claim", "verdict", "p", "n"} per claim kept.
    """
    r = json.loads(Path(path).read_text())
    return [{"claim": f"{label}, {g}, {row}", "verdict": c["verdict"], "p": c["p_t"], "n": c["n"]}
            for g, rows in r["claim"].items() for row, c in rows.items() if keep(g, row)]


def box_bumper(path: str) -> list[dict]:
    """The box bumper's claim: x reaches the goal more often on the disentangled model.

    Args:
        path: the box bumper's results JSON.

    Returns:
        One {"claim", "verdict", "p", "n"}, of the paired executed reach.
    """
    r = json.loads(Path(path).read_text())
    d = r["reach_disentangled_vs_conditional"]
    return [{"claim": "Box bumper: x reaches the goal more often on the disentangled model",
             "verdict": r["claim"]["disentangled_reaches_more"], "p": d["p_t"], "n": d["n"]}]


def family(root: str | Path = ".") -> list[dict]:
    """README What holds' claims, from the committed results under ``root``.

    Args:
        root: the repository's root (the results lie under its docs/).

    Returns:
        Every claim: {"claim", "verdict", "p", "n"}.
    """
    at = Path(root)
    return [*table1(str(at / "docs/results/table1_medium_planner/table1.json")),
            *two_robot(str(at / "docs/results/table2_medium_curve/table2.json"), "Table 2 (ours above MADDPG)"),
            *two_robot(str(at / "docs/two_robot_tables_medium_rc/table2.json"), "Table 2 (ours above MADDPG)",
                       lambda g, row: g == "long"),
            *two_robot(str(at / "docs/two_robot_tables_medium_rc/table3.json"), "Table 3 (ours above MADDPG)"),
            *two_robot(str(at / "docs/two_robot_tables_medium_rc/table4.json"), "Table 4 (the full planner above)",
                       lambda g, row: g == "short" and " - " in row),
            *two_robot(str(at / "docs/two_robot_tables_medium_rc_long100/table4.json"),
                       "Table 4 (the full planner above)", lambda g, row: " - " in row),
            *box_bumper(str(at / "docs/results/box_bumper_steps/box_bumper.json"))]


def holm(p: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the order given: the i-th smallest of k is
    max over j <= i of min(1, (k - j + 1) p_(j)).

    Args:
        p: the family's p-values, in any order.

    Returns:
        The adjusted p-values, in the order of ``p``.
    """
    k, order = len(p), sorted(range(len(p)), key=lambda i: p[i])
    out, running = [1.0] * k, 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (k - rank) * p[i]))
        out[i] = running
    return out


def run(root: str | Path = ".") -> dict:
    """The family's claims, each decided and then corrected by Holm's procedure; plays nothing.

    Args:
        root: the repository's root (the results lie under its docs/).

    Returns:
        {"claims": each with "p_holm" (a NaN p counts as 1) and "after_holm", "k": how many}.
    """
    claims = family(root)
    for c, adj in zip(claims, holm([c["p"] if c["p"] == c["p"] else 1.0 for c in claims])):
        c["p_holm"] = adj
        c["after_holm"] = c["verdict"] if c["verdict"] not in DECIDED or adj < stats.ALPHA else "undecided"
    return {"claims": claims, "k": len(claims)}


def markdown(result: dict) -> str:
    """The page: every claim's n, verdict, p, Holm-adjusted p and verdict after Holm.

    Args:
        result: ``run``'s result.

    Returns:
        The markdown text.
    """
    lines = ["# What holds, corrected for multiplicity", "",
             f"Every claim of README's What holds ({result['k']}), decided by the one rule ({stats.RULE}); then "
             "Holm's step-down correction over the family on the paired t-test's p: a decided claim whose adjusted "
             "p is 0.05 or more is undecided after it.", "",
             "| claim | n | verdict | paired t p | Holm-adjusted p | after Holm |", "|---|---|---|---|---|---|"]
    for c in result["claims"]:
        lines.append(f"| {c['claim']} | {c['n']} | {c['verdict']} | {c['p']:.2g} | {c['p_holm']:.2g} | "
                     f"{c['after_holm']} |")
    return "\n".join(lines) + "\n"


def write(result: dict, out: str | Path) -> list[Path]:
    """holds.{json,md,csv} in out.

    Args:
        result: ``run``'s result.
        out: the folder.

    Returns:
        The paths written.
    """
    rows = [["claim", "n", "verdict", "p_t", "p_holm", "after_holm"]]
    rows += [[c["claim"], c["n"], c["verdict"], f"{c['p']:.6g}", f"{c['p_holm']:.6g}", c["after_holm"]]
             for c in result["claims"]]
    return report.write(out, "holds", result, markdown(result), rows)
