"""The main job's last word: one screen that says what ran, where each figure and table is,
and what the numbers mean at this budget, and the same as ``index.md`` in the run folder,
linking every figure and table. A newcomer who reads only it should know whether each part
worked and where to look next.

``Part`` is one experiment of the job: its name, one line of its headline numbers, its
verdict at this budget, and the files it wrote. The headline functions (``prediction``,
``table1``, ``box_bumper``, ``disentanglement``, ``table2``) turn each experiment's result
into a part.
"""

from __future__ import annotations

import math
import os
import textwrap
from dataclasses import dataclass
from pathlib import Path

from matsm.experiments import stats
from matsm.io import atomic_path

RESULTS = "docs/results.md"  # the claims decided at the medium budget, in the repository
COLUMNS = 100  # the screen's width


@dataclass(frozen=True)
class Part:
    name: str
    headline: str
    meaning: str
    files: tuple[Path, ...]


def ci(d) -> str:
    """A paired difference and its interval, signed, to 3 decimals.

    Args:
        d: the comparison (its ``diff`` and ``diff_ci``).

    Returns:
        The text.
    """
    return f"{d.diff:+.3f} [{d.diff_ci[0]:+.3f}, {d.diff_ci[1]:+.3f}]"


def decided(verdicts) -> str:
    """What a set of verdicts says: how many hold, fail, or were left undecided.

    Args:
        verdicts: words of ``stats.VERDICTS``.

    Returns:
        The count of each verdict present, in VERDICTS' order, e.g. "3 holds, 1 undecided".
    """
    verdicts = list(verdicts)
    counts = {v: verdicts.count(v) for v in stats.VERDICTS if v in verdicts}
    return ", ".join(f"{n} {v}" for v, n in counts.items())


def prediction(result: dict, files) -> Part:
    """The prediction experiment's part: both models' error at the first and last step, and which is lower.

    Args:
        result: ``prediction.prediction_error``'s result.
        files: the files it wrote.

    Returns:
        Its part.
    """
    errors = {name: s["mean"] for name, s in result["per_step"].items()}
    tsm, single = errors["tsm_encoder"], errors["single_step"]
    last = len(tsm)
    better = "the TSM" if tsm[-1] < single[-1] else "the single-step model"
    return Part("prediction", f"position error at step 1 / {last} open loop, held out: TSM {tsm[0]:.3f} / "
                f"{tsm[-1]:.3f}, single step {single[0]:.3f} / {single[-1]:.3f}",
                f"{better} predicts {last} steps better (the paper's first claim: the TSM)", tuple(files))


def table1(result: dict, files) -> Part:
    """Table 1's part: ours against single step and random per row, the verdicts, the MDE and the ceiling.

    Args:
        result: Table 1's result.
        files: the files it wrote.

    Returns:
        Its part.
    """
    prey = result["headline_prey"]
    rows = result["comparisons"][prey]
    lines = [f"{row.replace('_', ' ')}: ours - single step {ci(vs['single_step'])}, ours - random {ci(vs['random'])}"
             for row, vs in rows.items() if "single_step" in vs and "random" in vs]
    claims = result["claim"]
    baselines = dict.fromkeys(c for row in claims.values() for c in row)
    verdicts = "; ".join(f"ours below {c.replace('_', ' ')}: " + " / ".join(claims[row][c] for row in claims)
                         for c in baselines)
    mde = max(vs["single_step"].mde for vs in rows.values() if "single_step" in vs)
    room = [vs[c].headroom for vs in rows.values() for c in ("oracle_actions",) if c in vs]
    ceiling = f"; single step lies {max(room):+.3f} above the true-physics ceiling" if room else ""
    return Part("table 1", "; ".join(lines) + f" (prey: {prey}, lower is better)",
                f"{verdicts} (same side / different sides; the rule: {RESULTS}) with "
                f"{result['config']['rollouts']} rollouts a cell (smallest detectable difference {mde:.2f}; the "
                f"paper's effects: 0.20-0.83){ceiling}", tuple(files))


def box_bumper(result: dict, files) -> Part:
    """The box bumper's part: x's predicted and executed reach per model, and the claims.

    Args:
        result: ``box_bumper.run``'s result.
        files: the files it wrote.

    Returns:
        Its part.
    """
    reach = ", ".join(f"{m} {r['predicted']:.0%} / {r['executed']:.0%}" for m, r in result["models"].items())
    c = result["claim"]
    return Part("box bumper", f"x's reach, predicted / executed: {reach}",
                f"conditional over-optimistic: {'yes' if c['conditional_over_optimistic'] else 'no'}; x reaches "
                f"the goal more often on the disentangled model: {c['disentangled_reaches_more']} "
                f"({result['config']['starts']} starts)", tuple(files))


def disentanglement(result: dict, files) -> Part:
    """The disentanglement part: each run's cross terms.

    Args:
        result: ``disentanglement.evaluate_runs``' result.
        files: the files it wrote.

    Returns:
        Its part.
    """
    cross = ", ".join(f"{Path(m['run']).name} {m['cross_U']:.3f} / {m['cross_W']:.3f}" for m in result["models"])
    return Part("disentanglement", f"cross terms U / W: {cross}",
                "0 where each agent's latent moves only its own actions (Proposition 1); the conditional model's "
                "x has none by construction, the mutual-information model's fall as it disentangles", tuple(files))


def table2(result: dict, files) -> Part:
    """Table 2's part: each paired cell's ours minus MADDPG, and how many claims were decided how.

    Args:
        result: Table 2's result.
        files: the files it wrote.

    Returns:
        Its part.
    """
    claims = [(g, r, c) for g, rows in result.get("claim", {}).items() for r, c in rows.items()]
    lines = [f"{g}: {r} - MADDPG {c.diff:+.2f} [{c.diff_ci[0]:+.2f}, {c.diff_ci[1]:+.2f}]" for g, r, c in claims
             if not math.isnan(c.diff)]
    episodes = result["config"]["episodes"]
    return Part("table 2", "; ".join(lines) or "no paired cells",
                f"{decided(c.verdict for _, _, c in claims)} with {episodes} episodes a cell: at this budget the "
                "table shows that the two-robot pipeline runs, not who wins", tuple(files))


def screen(out: Path, parts: list[Part]) -> str:
    """The last screen of the main job.

    Args:
        out: the run folder.
        parts: the job's parts, in order.

    Returns:
        The text, wrapped to ``COLUMNS``.
    """
    width = max(len(p.name) for p in parts) + 2
    lines = [f"matsm demo: the paper's pipeline end to end on a small budget, in {out}", ""]
    for p in parts:
        lines += textwrap.wrap(p.headline, COLUMNS, initial_indent=f"{p.name:<{width}}", subsequent_indent=" " * width)
        lines += textwrap.wrap(p.meaning, COLUMNS, initial_indent=" " * width + "-> ",
                               subsequent_indent=" " * (width + 3))
    lines += [""] + textwrap.wrap(f"Every figure and table: {out / 'index.md'}. At this budget a verdict is a smoke "
                                  "test: the claims decided with enough rollouts, at the medium budget, are in "
                                  f"{RESULTS} (What holds).", COLUMNS)
    return "\n".join(lines)


def index(out: Path, parts: list[Part]) -> Path:
    """``out/index.md``: each part's headline and meaning, and links to its files.

    Args:
        out: the run folder.
        parts: the job's parts, in order.

    Returns:
        The path written.
    """
    lines = ["# matsm demo", "", "The paper's pipeline end to end on a small budget. At this budget a verdict is a "
             f"smoke test; the claims decided at the medium budget are in the repository's `{RESULTS}`.", ""]
    for p in parts:
        lines += [f"## {p.name}", "", p.headline + ".", "", p.meaning + ".", ""]
        for f in p.files:
            rel = Path(os.path.relpath(f, out)).as_posix()
            lines.append(f"- ![{rel}]({rel})" if rel.endswith(".png") else f"- [{rel}]({rel})")
        lines.append("")
    path = out / "index.md"
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines))
    return path
