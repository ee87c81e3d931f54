"""Where the multi-step model wins: the gap between ours and the ceilings, decomposed.

Every policy of a results file is played on the same starts and keys, so each term is a
paired difference (``stats.paired``) of two of its columns, signed as a cost: positive where
the second column does worse than the first, in the score's own units.

* ``latent_space``: oracle_actions, then oracle_prior. What planning over the model's
  latents, rather than raw actions, costs with perfect dynamics.
* ``our_model``: oracle_prior, then ours. What ours' learned dynamics cost over its own
  latents.
* ``single_step_model``: oracle_actions, then single_step. What the single-step model's
  error costs over raw actions.
* ``ours_vs_single_step``: single_step, then ours. The comparison itself. Pair by pair it
  equals latent_space + our_model - single_step_model.

``page`` reads committed results (Table 1, box bumper, ``matsm evaluate``) and writes one page
(``matsm gap``). ``versus`` compares two evaluate runs on the same starts and keys (the same
env, seed and rollouts: another optimiser, or a recipe), column by column: each column's gain
in the second run (positive where it does better; columns the same episode for episode are
named, not compared), and the second run's ours against the first's single step. Runs that
warm up with different exploration policies (a recipe of other data) start their plans from
other states: not paired.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from matsm.experiments import report, stats

TERMS = {"latent_space": ("oracle_actions", "oracle_prior"), "our_model": ("oracle_prior", "ours"),
         "single_step_model": ("oracle_actions", "single_step"), "ours_vs_single_step": ("single_step", "ours")}
LEGEND = ("The gap decomposed (paired, as costs: positive where the second column does worse, in the score's "
          "units): latent_space = oracle_actions -> oracle_prior, our_model = oracle_prior -> ours, "
          "single_step_model = oracle_actions -> single_step, ours_vs_single_step = single_step -> ours.")


def decompose(values: dict[str, list], higher_is_better: bool) -> dict[str, stats.Paired]:
    """Each term of ``TERMS`` whose two columns are among ``values``.

    Args:
        values: column -> per-episode scores, paired by position.
        higher_is_better: the scores' direction; the terms are signed as costs either way.

    Returns:
        {term: its paired difference (``stats.Paired``), positive where the second column does worse}.
    """
    out = {}
    for term, (first, second) in TERMS.items():
        if first in values and second in values:
            a, b = values[first], values[second]
            out[term] = stats.paired(a, b) if higher_is_better else stats.paired(b, a)
    return out


def table(terms: dict, what: str = "cost") -> list[str]:
    """Markdown rows of a decomposition (records, or their JSON).

    Args:
        terms: {term: a ``stats.Paired``, or its JSON}.
        what: the difference column's header ("cost", or "gain" for ``versus``).

    Returns:
        The header, its rule and one row per term.
    """
    lines = [f"| term | {what} [95% CI] | MDE | paired t p | n |", "|---|---|---|---|---|"]
    for term, d in terms.items():
        d = d if isinstance(d, stats.Paired) else stats.Paired(**d)
        k = digits(d.mde)
        lines.append(f"| {term} | {d.diff:+.{k}f} [{d.diff_ci[0]:+.{k}f}, {d.diff_ci[1]:+.{k}f}] | {d.mde:.{k}f} | "
                     f"{d.p_t:.2g} | {d.n} |")
    return lines


def digits(mde: float) -> int:
    """Decimals that resolve a tenth of the smallest detectable difference (1 to 3).

    Args:
        mde: the minimal detectable difference (``stats.Paired.mde``); not positive (or NaN) gives 3.

    Returns:
        The number of decimals.
    """
    return int(np.clip(1 - np.floor(np.log10(mde)), 1, 3)) if mde > 0 else 3


def domains(result: dict, source: str) -> list[dict]:
    """A results file's decompositions: per domain (a Table 1 row of its headline prey, box
    bumper, an evaluate run) its name, score, direction and terms.

    Args:
        result: the results file's JSON, loaded: Table 1's, box bumper's or an evaluate run's.
        source: where it came from, recorded in each domain.

    Returns:
        One {"domain", "source", "score", "higher_is_better", "terms"} per domain.

    Raises:
        ValueError: when the result is not a Table 1, box bumper or evaluate result.
    """
    if "headline_prey" in result:  # Table 1: distance to the prey, lower is better
        prey = result["headline_prey"]
        return [{"domain": f"Table 1, {row.replace('_', ' ')} (prey: {prey})", "source": source,
                 "score": "distance to the prey outside the safe zone", "higher_is_better": False,
                 "terms": decompose({c: v["values"] for c, v in cells.items()}, False)}
                for row, cells in result["cells"][prey].items()]
    if "figure5" in result:  # box bumper: x reaches the goal, ours the disentangled model
        values = {("ours" if m == "disentangled" else m): r["per_start"]["executed"]
                  for m, r in result["models"].items()}
        return [{"domain": "box bumper (ours: the disentangled model)", "source": source,
                 "score": "x reaches the goal (share of starts)", "higher_is_better": True,
                 "terms": decompose({c: [float(x) for x in v] for c, v in values.items()}, True)}]
    if "ours_minus" in result:
        return [{"domain": label(result), "source": source, "score": "the first team's return",
                 "higher_is_better": True,
                 "terms": decompose({c: v["values"] for c, v in result["cells"].items()}, True)}]
    raise ValueError(f"{source}: not a Table 1, box bumper or evaluate result")


def label(result: dict) -> str:
    """An evaluate run's env, ours' config and the planner's departures from Adam without a residual.

    Args:
        result: an evaluate result (its ``env`` and ``config``).

    Returns:
        The domain's name.
    """
    cfg, pc = result["config"], result["config"]["planner"]
    return (f"{result['env']}, ours {cfg['ours']}" + (", CEM" if pc.get("optimizer") == "cem" else "")
            + (f", action residual {pc['action_residual']:g}" if pc.get("action_residual") else ""))


def read(path: str | Path) -> dict:
    """A results file's JSON.

    Args:
        path: the file.

    Returns:
        Its contents, loaded.

    Raises:
        ValueError: when the file is not JSON.
    """
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not JSON ({e})") from None


def versus(base: dict, other: dict, source: str) -> dict:
    """Two evaluate results on the same starts and keys: per column of both, the second's gain
    (paired, positive where it does better), and its ours against the first's single step.

    Args:
        base: the first evaluate result.
        other: the second: the same env, seed, rollouts, warm-up (and its exploration) and opponent.
        source: the comparison's name, in its domain and its errors.

    Returns:
        A domain (as ``domains``'), whose terms are the gains, with "unchanged": the columns equal episode for episode.

    Raises:
        ValueError: when either is not an evaluate result, or their episodes are not paired.
    """
    if "ours_minus" not in base or "ours_minus" not in other:
        raise ValueError(f"{source}: versus compares two evaluate results")
    same = ("seed", "rollouts", "warmup", "opponent")
    if base["env"] != other["env"] or any(base["config"][k] != other["config"][k] for k in same):
        raise ValueError(f"{source}: not the same env, {', '.join(same)}: their episodes are not paired")
    explores = base.get("explore"), other.get("explore")  # None: a result from before it was recorded
    if base["config"]["warmup"] and None not in explores and explores[0] != explores[1]:
        raise ValueError(f"{source}: their warm-ups explore differently (the data's exploration policy): "
                         "their episodes are not paired")
    a, b = ({c: v["values"] for c, v in r["cells"].items()} for r in (base, other))
    both = [c for c in a if c in b]
    gains = {c: stats.paired(b[c], a[c]) for c in both if a[c] != b[c]}
    if "single_step" in a:
        gains["ours_vs_single_step"] = stats.paired(b["ours"], a["single_step"])
    return {"domain": f"{other['env']}: {source}", "source": source, "score": "the first team's return",
            "higher_is_better": True, "terms": gains, "unchanged": [c for c in both if a[c] == b[c]]}


def page(paths: list[str | Path], pairs: Sequence[tuple[str, str]] = ()) -> dict:
    """Every domain of the results files at ``paths``, decomposed; and each (base, other) of
    ``pairs`` compared (``versus``).

    Args:
        paths: results files: Table 1's, box bumper's or evaluate runs'.
        pairs: (base, other) paths of two evaluate results each.

    Returns:
        {"domains": every file's ``domains``, "versus": each pair's ``versus``}.

    Raises:
        ValueError: when a file is not JSON or not such a result, or a pair is not two paired evaluate results.
    """
    out = []
    for path in paths:
        try:
            out += domains(read(path), str(path))
        except (KeyError, TypeError, AttributeError) as e:
            raise ValueError(f"{path}: not a Table 1, box bumper or evaluate result "
                             f"({type(e).__name__}: {e})") from None
    compared = []
    for first, second in pairs:
        try:
            compared.append(versus(read(first), read(second), f"{second} against {first}"))
        except (KeyError, TypeError, AttributeError) as e:
            raise ValueError(f"{second} against {first}: not two evaluate results ({type(e).__name__}: {e})") \
                from None
    return {"domains": out, "versus": compared}


def markdown(result: dict) -> str:
    """The page: the legend, then each domain's score and terms, then the pairs compared.

    Args:
        result: ``page``'s result.

    Returns:
        The markdown text.
    """
    lines = ["# Where the multi-step model wins: the gap decomposed", "", LEGEND, ""]
    for d in result["domains"]:
        lines += [f"## {d['domain']}", "", f"Score: {d['score']} ({'higher' if d['higher_is_better'] else 'lower'}"
                  f" is better); from `{d['source']}`.", "", *table(d["terms"]), ""]
    if result.get("versus"):
        lines += ["## Two runs on the same starts and keys", "", "Each column's gain in the second run (paired: "
                  "positive where it does better), and the second run's ours minus the first's single step.", ""]
        for d in result["versus"]:
            same = f" Unchanged, episode for episode: {', '.join(d['unchanged'])}." if d.get("unchanged") else ""
            lines += [f"### {d['domain']}", "", *table(d["terms"], "gain"), "", *([same.strip(), ""] if same else [])]
    return "\n".join(lines)


def write(result: dict, out: str | Path) -> list[Path]:
    """gap.{json,md,csv} in out.

    Args:
        result: ``page``'s result.
        out: the folder.

    Returns:
        The paths written.
    """
    rows = [["domain", "term", "cost", "lo", "hi", "mde", "p_paired_t", "n"]]
    for d in [*result["domains"], *result.get("versus", [])]:
        for term, p in d["terms"].items():
            rows.append([d["domain"], term, *(f"{x:.6g}" for x in (p.diff, *p.diff_ci, p.mde, p.p_t)), p.n])
    return report.write(out, "gap", result, markdown(result), rows)
