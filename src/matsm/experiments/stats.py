"""The statistics of every table: a cell's estimates with bootstrap intervals, the paired
comparison of two policies played on the same starts and keys, power, and verdicts.

* ``describe(values)``: mean, sample standard deviation and interquartile mean (IQM, the
  mean of the middle 50%, robust to a few outlying episodes), each with a 95% percentile
  bootstrap interval. The bootstrap is rliable's (Agarwal et al. 2021) stratified one:
  with several strata (the columns of a ``[runs, tasks]`` array) runs are resampled within
  each stratum. We implement its 20 lines here rather than depend on ``rliable``, which
  brings ``arch``, ``pandas`` and ``seaborn`` for them; ``tests/test_stats.py`` checks
  the intervals' coverage by simulation.
* ``paired(a, b)``: a and b played on the same starts and keys (Table 1's columns, box
  bumper's models), so episode i of each shares its start and its noise. The difference
  a - b, its mean with a bootstrap interval over pairs, the paired t-test, Wilcoxon's
  signed-rank test, and Welch's unpaired test (the paper's kind of comparison) for
  reference. Pairing removes the variance that the start explains, so it detects smaller
  differences from the same episodes.
* ``wilson(hits)``: the interval of a proportion (how often x reaches the goal).
* ``mde``: the minimal detectable difference, the true difference that a two-sided test at
  level 0.05 detects with 80% power, from the measured standard deviation (of the pairs'
  differences when paired); ``rollouts_for`` inverts it.
* ``verdict``: a claim "a - b has the paper's sign" holds when the paired interval excludes
  0 on that side, fails when it excludes the paper's effect (the truth is nearer 0, or on
  the other side), and is otherwise undecided.

Every function is deterministic: its resamples come from a fixed seed.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

LEVEL = 0.95  # of every interval
ALPHA = 0.05  # of every test
POWER = 0.8  # of the minimal detectable difference
RESAMPLES = 2000
SEED = 0
MIN_PAIRS = 10  # fewer pairs decide nothing (``verdict``)


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """The interquartile mean: the mean of the middle 50% (rliable's aggregate)."""
    return stats.trim_mean(x, 0.25, axis=axis)


STATISTICS = {"mean": lambda x: np.mean(x, -1), "std": lambda x: np.std(x, -1, ddof=1), "iqm": iqm}


def bootstrap(values: np.ndarray, statistic, resamples: int = RESAMPLES, seed: int = SEED) -> tuple[float, float]:
    """The percentile bootstrap interval of ``statistic`` (of an array's last axis, batched):
    values [runs] or [runs, strata], runs resampled with replacement within each stratum
    (rliable's stratified bootstrap) and the strata pooled for the statistic."""
    x = np.asarray(values, float)
    x = x[:, None] if x.ndim == 1 else x
    runs, strata = x.shape
    idx = np.random.default_rng(seed).integers(0, runs, (resamples, runs, strata))
    draws = statistic(np.take_along_axis(x[None], idx, 1).reshape(resamples, -1))
    tail = (1 - LEVEL) / 2 * 100
    lo, hi = np.percentile(draws, [tail, 100 - tail])
    return float(lo), float(hi)


def finite(values) -> np.ndarray:
    """The values that are not NaN (an episode without a metric, e.g. a prey never outside the zone)."""
    x = np.asarray(values, float)
    return x[~np.isnan(x)]


def describe(values) -> dict:
    """A cell: n (values that are not NaN), missing (NaN), mean, std and iqm, each with its
    interval (``*_ci``). Fewer than two values give NaNs."""
    x = finite(values)
    out = {"n": int(len(x)), "missing": int(np.size(values) - len(x))}
    for name, f in STATISTICS.items():
        ok = len(x) > 1
        out[name] = float(f(x)) if ok else math.nan
        out[f"{name}_ci"] = list(bootstrap(x, f)) if ok else [math.nan, math.nan]
    return out


def sample(values) -> dict:
    """``describe`` of the values, and the values (a cell that later comparisons pair)."""
    values = np.asarray(values, float)
    return describe(values) | {"values": values.tolist()}


def wilson(hits) -> list[float]:
    """Wilson's 95% score interval of a proportion, from 0/1 values (unlike the bootstrap it
    does not collapse to a point when every value is 0 or every value is 1)."""
    x = finite(hits)
    n = len(x)
    if n == 0:
        return [math.nan, math.nan]
    p, z = x.mean(), stats.norm.ppf(1 - (1 - LEVEL) / 2)
    centre, half = (p + z * z / (2 * n)), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return [float((centre - half) / (1 + z * z / n)), float((centre + half) / (1 + z * z / n))]


def mde(sd: float, n: int, power: float = POWER, alpha: float = ALPHA) -> float:
    """The minimal detectable difference of a two-sided one-sample (or paired) t-test at
    level ``alpha`` with ``power``, for n values of standard deviation sd: (t_{1-alpha/2} +
    t_power) sd / sqrt(n), on n - 1 degrees of freedom. For two unpaired samples pass
    sd = sqrt(sd_a^2 + sd_b^2) and the per-group n."""
    if n < 2 or not sd >= 0:
        return math.nan
    df = n - 1
    return float((stats.t.ppf(1 - alpha / 2, df) + stats.t.ppf(power, df)) * sd / math.sqrt(n))


def rollouts_for(sd: float, effect: float, power: float = POWER, alpha: float = ALPHA) -> int | None:
    """The fewest values whose ``mde`` is at most |effect| (None for no effect or no sd)."""
    if not abs(effect) > 0 or not sd >= 0:
        return None
    n = max(2, math.ceil(((stats.norm.ppf(1 - alpha / 2) + stats.norm.ppf(power)) * sd / abs(effect)) ** 2))
    while mde(sd, n, power, alpha) > abs(effect):
        n += 1
    return n


def paired(a, b) -> dict:
    """a - b for two policies on the same episodes (pairs where either is NaN are dropped):
    n, the mean difference with its interval, its sd, the paired t-test's and Wilcoxon's p,
    the MDE of the pairs, and Welch's p on the same values unpaired (with its own MDE)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape:
        raise ValueError(f"paired samples need equal shapes, got {a.shape} and {b.shape}")
    keep = ~(np.isnan(a) | np.isnan(b))
    a, b = a[keep], b[keep]
    d = a - b
    n = len(d)
    out = {"n": n, "diff": math.nan, "diff_ci": [math.nan, math.nan], "sd": math.nan, "p_t": math.nan,
           "p_wilcoxon": math.nan, "mde": math.nan, "p_welch": math.nan, "mde_welch": math.nan}
    if n < 2:
        return out
    sd = float(np.std(d, ddof=1))
    out.update(diff=float(d.mean()), diff_ci=list(bootstrap(d, STATISTICS["mean"])), sd=sd, mde=mde(sd, n),
               mde_welch=mde(math.hypot(np.std(a, ddof=1), np.std(b, ddof=1)), n))
    if sd > 0:
        out["p_t"] = float(stats.ttest_rel(a, b).pvalue)
        out["p_wilcoxon"] = float(stats.wilcoxon(d).pvalue)
    if np.std(a) + np.std(b) > 0:
        out["p_welch"] = float(stats.ttest_ind(a, b, equal_var=False).pvalue)
    return out


def verdict(d: dict, effect: float, sign_only: bool = False) -> str:
    """Of a paired comparison ``d`` (``paired``'s): 'holds' if the interval of a - b excludes
    0 on the side of the paper's ``effect``, 'fails' if it excludes the paper's effect (the
    truth is smaller or of the other sign), 'undecided' otherwise, and with fewer than
    MIN_PAIRS pairs (a bootstrap of a few values is too narrow). With ``sign_only`` (a claim
    of direction, with no size in the paper) it fails only when the interval excludes 0 on
    the other side."""
    lo, hi = d["diff_ci"]
    if d["n"] < MIN_PAIRS or math.isnan(lo) or math.isnan(hi):
        return "undecided"
    if (effect < 0 and hi < 0) or (effect > 0 and lo > 0):
        return "holds"
    if (effect < 0 and lo > 0) or (effect > 0 and hi < 0) or not (sign_only or lo <= effect <= hi):
        return "fails"
    return "undecided"


def headroom(baseline: float, ours: float, ceiling: float) -> dict:
    """What a ceiling leaves: baseline - ceiling, and the share of it that ours closes
    ((baseline - ours) / (baseline - ceiling); 1 reaches the ceiling, < 0 is worse than
    the baseline). Lower is better for the metric."""
    room = baseline - ceiling
    return {"headroom": float(room), "share": float((baseline - ours) / room) if room != 0 else math.nan}
