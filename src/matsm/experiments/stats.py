"""The statistics of every table: a cell's estimates with bootstrap intervals, the paired
comparison of two policies played on the same starts and keys, power, and verdicts.

Results are typed (``Estimate``, ``Sample``, ``Paired``, ``Headroom``, frozen dataclasses):
attributes in code, and in JSON the plain objects of their fields (``jsonable``).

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
from dataclasses import dataclass, field, fields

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


@dataclass(frozen=True)
class Record:
    """A typed result. Its JSON (``json``) is the object of its fields in order, intervals as
    lists, nested records as theirs (a ``merged`` one's fields in its place); an ``omitted``
    field is left out while it is None."""

    def json(self) -> dict:
        out: dict = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.metadata.get("omit"):
                continue
            v = v.json() if isinstance(v, Record) else list(v) if isinstance(v, tuple) else v
            out |= v if f.metadata.get("merge") else {f.name: v}
        return out


def omitted():
    """A field that a record has only sometimes (absent from its JSON while None)."""
    return field(default=None, metadata={"omit": True})


def merged():
    """A record's field whose fields its JSON holds in its place."""
    return field(metadata={"merge": True})


def jsonable(obj):
    """``json.dumps``'s ``default``: a record as its JSON."""
    if isinstance(obj, Record):
        return obj.json()
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


Interval = tuple[float, float]
NO_INTERVAL = (math.nan, math.nan)


@dataclass(frozen=True)
class Estimate(Record):
    """A cell: n values that are not NaN, ``missing`` NaNs, mean, sample sd and IQM, each with
    its bootstrap interval."""

    n: int
    missing: int
    mean: float
    mean_ci: Interval
    std: float
    std_ci: Interval
    iqm: float
    iqm_ci: Interval


@dataclass(frozen=True)
class Sample(Estimate):
    """An ``Estimate`` with its values (a cell that later comparisons pair)."""

    values: list


def describe(values) -> Estimate:
    """A cell's ``Estimate``. Fewer than two values give NaNs."""
    x = finite(values)
    ok = len(x) > 1
    est: dict = {}
    for name, f in STATISTICS.items():
        est[name] = float(f(x)) if ok else math.nan
        est[f"{name}_ci"] = bootstrap(x, f) if ok else NO_INTERVAL
    return Estimate(n=int(len(x)), missing=int(np.size(values) - len(x)), **est)


def sample(values) -> Sample:
    """``describe`` of the values, and the values."""
    values = np.asarray(values, float)
    return Sample(**vars(describe(values)), values=values.tolist())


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


@dataclass(frozen=True)
class Paired(Record):
    """a - b over n pairs: the mean difference with its interval, its sd, the paired t-test's
    and Wilcoxon's p, the pairs' MDE, and Welch's p and MDE of the same values unpaired."""

    n: int
    diff: float = math.nan
    diff_ci: Interval = NO_INTERVAL
    sd: float = math.nan
    p_t: float = math.nan
    p_wilcoxon: float = math.nan
    mde: float = math.nan
    p_welch: float = math.nan
    mde_welch: float = math.nan


def paired(a, b) -> Paired:
    """a - b for two policies on the same episodes (pairs where either is NaN are dropped)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape:
        raise ValueError(f"paired samples need equal shapes, got {a.shape} and {b.shape}")
    keep = ~(np.isnan(a) | np.isnan(b))
    a, b = a[keep], b[keep]
    d = a - b
    n = len(d)
    if n < 2:
        return Paired(n)
    sd = float(np.std(d, ddof=1))
    tests: dict[str, float] = {}
    if sd > 0:
        tests |= {"p_t": float(stats.ttest_rel(a, b).pvalue), "p_wilcoxon": float(stats.wilcoxon(d).pvalue)}
    if np.std(a) + np.std(b) > 0:
        tests["p_welch"] = float(stats.ttest_ind(a, b, equal_var=False).pvalue)
    return Paired(n, float(d.mean()), bootstrap(d, STATISTICS["mean"]), sd, mde=mde(sd, n),
                  mde_welch=mde(math.hypot(np.std(a, ddof=1), np.std(b, ddof=1)), n), **tests)


def verdict(d: Paired, effect: float, sign_only: bool = False) -> str:
    """Of a paired comparison ``d`` (``paired``'s): 'holds' if the interval of a - b excludes
    0 on the side of the paper's ``effect``, 'fails' if it excludes the paper's effect (the
    truth is smaller or of the other sign), 'undecided' otherwise, and with fewer than
    MIN_PAIRS pairs (a bootstrap of a few values is too narrow). With ``sign_only`` (a claim
    of direction, with no size in the paper) it fails only when the interval excludes 0 on
    the other side."""
    lo, hi = d.diff_ci
    if d.n < MIN_PAIRS or math.isnan(lo) or math.isnan(hi):
        return "undecided"
    if (effect < 0 and hi < 0) or (effect > 0 and lo > 0):
        return "holds"
    if (effect < 0 and lo > 0) or (effect > 0 and hi < 0) or not (sign_only or lo <= effect <= hi):
        return "fails"
    return "undecided"


@dataclass(frozen=True)
class Headroom(Record):
    """What a ceiling leaves: baseline - ceiling, and the share of it that ours closes."""

    headroom: float
    share: float


@dataclass(frozen=True)
class Ceiling(Paired):
    """A comparison with a ceiling (``Paired``), and the ``Headroom`` that the ceiling leaves."""

    headroom: float = math.nan
    share: float = math.nan

    @classmethod
    def of(cls, d: Paired, room: Headroom, **more) -> Ceiling:
        return cls(**vars(d), **vars(room), **more)


def headroom(baseline: float, ours: float, ceiling: float) -> Headroom:
    """What a ceiling leaves: baseline - ceiling, and the share of it that ours closes
    ((baseline - ours) / (baseline - ceiling); 1 reaches the ceiling, < 0 is worse than
    the baseline). Lower is better for the metric."""
    room = baseline - ceiling
    return Headroom(float(room), float((baseline - ours) / room) if room != 0 else math.nan)
