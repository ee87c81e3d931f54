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
  a - b, its mean with ``mean_interval`` (the hull of Student's t-interval and the
  studentized bootstrap's: the one candidate that covers normal, heavy-tailed, skewed and
  few-large-many-small differences from 30 pairs on, where the percentile bootstrap
  covers none below 100; BENCHMARKS.md), the paired t-test, Wilcoxon's signed-rank test,
  the sign test (episodes better and worse), and Welch's unpaired test (the paper's kind of
  comparison) for reference. Pairing removes the variance that the start explains, so it
  detects smaller differences from the same episodes.
* ``wilson(hits)``: the interval of a proportion (how often x reaches the goal).
* ``mde``: the minimal detectable difference, the true difference that a two-sided test at
  level 0.05 detects with 80% power, from the measured standard deviation (of the pairs'
  differences when paired); ``rollouts_for`` inverts it.
* ``verdict``: one rule for every claim "a - b lies on the claim's side of 0" (the side
  the paper states, never the sign of its number), from the paired interval: **holds**, it
  excludes 0 on that side and includes the paper's effect; **holds, smaller** (or
  **larger**), it excludes 0 and the paper's effect too; **fails**, it includes 0 and
  excludes the paper's effect; **reversed**, it excludes 0 on the other side;
  **undecided**, otherwise, and below ``MIN_PAIRS`` pairs.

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
# Fewer pairs decide nothing (``verdict``): below 30, no interval of a mean covers skewed
# differences at 95% (at 20, 0.87 on a Table 4-shaped mixture; benchmarks/interval_coverage.py).
MIN_PAIRS = 30

LARGEST = 1e12  # a score or value beyond it in size is no episode's (its square would overflow the sums)


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """The interquartile mean: the mean of the middle 50% (rliable's aggregate).

    Args:
        x: the values.
        axis: the axis it reduces.

    Returns:
        The IQM, ``axis`` reduced.
    """
    return stats.trim_mean(x, 0.25, axis=axis)


STATISTICS = {"mean": lambda x: np.mean(x, -1), "std": lambda x: np.std(x, -1, ddof=1), "iqm": iqm}


def bootstrap(values: np.ndarray, statistic, resamples: int = RESAMPLES, seed: int = SEED) -> tuple[float, float]:
    """The percentile bootstrap interval of ``statistic`` (of an array's last axis, batched): runs
    resampled with replacement within each stratum (rliable's stratified bootstrap) and the strata
    pooled for the statistic.

    Args:
        values: [runs] or [runs, strata].
        statistic: a function of an array's last axis, batched over the leading ones (one of ``STATISTICS``).
        resamples: how many.
        seed: of the resamples.

    Returns:
        (lo, hi), at ``LEVEL``.
    """
    x = np.asarray(values, float)
    x = x[:, None] if x.ndim == 1 else x
    runs, strata = x.shape
    idx = np.random.default_rng(seed).integers(0, runs, (resamples, runs, strata))
    draws = statistic(np.take_along_axis(x[None], idx, 1).reshape(resamples, -1))
    tail = (1 - LEVEL) / 2 * 100
    lo, hi = np.percentile(draws, [tail, 100 - tail])
    return float(lo), float(hi)


def mean_interval(d, resamples: int = RESAMPLES, seed: int = SEED) -> tuple[float, float]:
    """The interval of a mean that covers (of paired differences): the hull of Student's
    t-interval and the studentized bootstrap's (quantiles of (mean* - mean) / (s* / sqrt(n))
    over resamples; a resample of one repeated value counts as 0).

    Args:
        d: [n] the values (paired differences).
        resamples: how many, for the bootstrap.
        seed: of the resamples.

    Returns:
        (lo, hi), at ``LEVEL``; (mean, mean) where the values do not vary.
    """
    d = np.asarray(d, float)
    n, m, s = len(d), float(d.mean()), float(d.std(ddof=1))
    se = s / math.sqrt(n)
    if se == 0:
        return m, m
    half = float(stats.t.ppf(1 - (1 - LEVEL) / 2, n - 1)) * se
    draws = d[np.random.default_rng(seed).integers(0, n, (resamples, n))]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (draws.mean(1) - m) / (draws.std(1, ddof=1) / math.sqrt(n))
    tail = (1 - LEVEL) / 2 * 100
    lo, hi = np.percentile(np.nan_to_num(t, nan=0.0, posinf=0.0, neginf=0.0), [tail, 100 - tail])
    return min(m - half, m - float(hi) * se), max(m + half, m - float(lo) * se)


def finite(values) -> np.ndarray:
    """The values that are not NaN (an episode without a metric, e.g. a prey never outside the zone).

    Args:
        values: an array of any shape.

    Returns:
        A flat array of them.
    """
    x = np.asarray(values, float)
    return x[~np.isnan(x)]


@dataclass(frozen=True)
class Record:
    """A typed result. Its JSON (``json``) is the object of its fields in order, intervals as
    lists, nested records as theirs (a ``merged`` one's fields in its place); an ``omitted``
    field is left out while it is None."""

    def json(self) -> dict:
        """The record as a JSON object (the class says how).

        Returns:
            Its fields by name.
        """
        out: dict = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.metadata.get("omit"):
                continue
            v = v.json() if isinstance(v, Record) else list(v) if isinstance(v, tuple) else v
            out |= v if f.metadata.get("merge") else {f.name: v}
        return out


def omitted():
    """A field that a record has only sometimes (absent from its JSON while None).

    Returns:
        The dataclass field, None by default.
    """
    return field(default=None, metadata={"omit": True})


def merged():
    """A record's field whose fields its JSON holds in its place.

    Returns:
        The dataclass field.
    """
    return field(metadata={"merge": True})


def jsonable(obj):
    """``json.dumps``'s ``default``: a record as its JSON.

    Args:
        obj: what ``json`` cannot encode itself.

    Returns:
        The record's JSON object.
    """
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
    """A cell's ``Estimate``. Fewer than two values give NaNs.

    Args:
        values: the cell's values, NaN for an episode without a metric (left out, counted as ``missing``).

    Returns:
        The ``Estimate``.
    """
    x = finite(values)
    ok = len(x) > 1
    est: dict = {}
    for name, f in STATISTICS.items():
        est[name] = float(f(x)) if ok else math.nan
        est[f"{name}_ci"] = bootstrap(x, f) if ok else NO_INTERVAL
    return Estimate(n=int(len(x)), missing=int(np.size(values) - len(x)), **est)


def sample(values) -> Sample:
    """``describe`` of the values, and the values.

    Args:
        values: the cell's values, NaN for an episode without a metric.

    Returns:
        The ``Sample``, every value kept in it (NaNs too).
    """
    values = np.asarray(values, float)
    return Sample(**vars(describe(values)), values=values.tolist())


def wilson(hits) -> list[float]:
    """Wilson's 95% score interval of a proportion, from 0/1 values (unlike the bootstrap it
    does not collapse to a point when every value is 0 or every value is 1).

    Args:
        hits: 0/1 values (NaNs left out).

    Returns:
        [lo, hi] at ``LEVEL``; NaNs where no value is finite.
    """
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
    t_power) sd / sqrt(n), on n - 1 degrees of freedom.

    Args:
        sd: the values' standard deviation (the pairs' differences' when paired); for two unpaired samples
            sqrt(sd_a^2 + sd_b^2).
        n: how many values (pairs; for two unpaired samples the per-group n).
        power: of the test.
        alpha: its level.

    Returns:
        The difference; NaN below two values or without an sd.
    """
    if n < 2 or not sd >= 0:
        return math.nan
    df = n - 1
    return float((stats.t.ppf(1 - alpha / 2, df) + stats.t.ppf(power, df)) * sd / math.sqrt(n))


def rollouts_for(sd: float, effect: float, power: float = POWER, alpha: float = ALPHA) -> int | None:
    """The fewest values whose ``mde`` is at most |effect| (None for no effect or no sd).

    Args:
        sd: the values' standard deviation (the pairs' differences' when paired).
        effect: the difference to detect.
        power: of the test.
        alpha: its level.

    Returns:
        How many; None for no effect or no sd.
    """
    if not abs(effect) > 0 or not sd >= 0:
        return None
    n = max(2, math.ceil(((stats.norm.ppf(1 - alpha / 2) + stats.norm.ppf(power)) * sd / abs(effect)) ** 2))
    while mde(sd, n, power, alpha) > abs(effect):
        n += 1
    return n


@dataclass(frozen=True)
class Paired(Record):
    """a - b over n pairs: the mean difference with its interval (``mean_interval``), its sd,
    the paired t-test's and Wilcoxon's p, the pairs' MDE, Welch's p and MDE of the same values
    unpaired, and the sign test: pairs with a above b (``better``), below (``worse``), and its p."""

    n: int
    diff: float = math.nan
    diff_ci: Interval = NO_INTERVAL
    sd: float = math.nan
    p_t: float = math.nan
    p_wilcoxon: float = math.nan
    mde: float = math.nan
    p_welch: float = math.nan
    mde_welch: float = math.nan
    better: int = 0
    worse: int = 0
    p_sign: float = math.nan


def paired(a, b) -> Paired:
    """a - b for two policies on the same episodes (pairs where either is NaN are dropped).

    Args:
        a: the values of one policy, an episode's NaN where it has none.
        b: the other's, on the same episodes (the same shape).

    Returns:
        The ``Paired`` of a - b; below two pairs only its n.

    Raises:
        ValueError: when a and b differ in shape.
    """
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
    better, worse = int(np.sum(d > 0)), int(np.sum(d < 0))
    if better + worse:
        tests["p_sign"] = float(stats.binomtest(better, better + worse).pvalue)
    return Paired(n, float(d.mean()), mean_interval(d), sd, mde=mde(sd, n),
                  mde_welch=mde(math.hypot(np.std(a, ddof=1), np.std(b, ddof=1)), n), better=better, worse=worse,
                  **tests)


VERDICTS = ("holds", "holds, smaller", "holds, larger", "fails", "reversed", "undecided")
RULE = ("holds: the interval excludes 0 on the claim's side and includes the paper's effect; holds, smaller or "
        "larger: it excludes both; fails: it includes 0 and excludes the paper's effect; reversed: it excludes 0 on "
        f"the other side; undecided: otherwise, or fewer than {MIN_PAIRS} pairs")


def verdict(d: Paired, side: int, effect: float | None = None) -> str:
    """The one rule (``VERDICTS``) for a claim that a - b lies on ``side`` of 0, against the paper's
    ``effect``: from the paired interval of ``d``, with at least ``MIN_PAIRS`` pairs.

    Args:
        d: the paired comparison of a - b.
        side: +1 (above) or -1 (below): the claim as the paper states it.
        effect: the paper's a - b, or None where the paper claims only the direction.

    Returns:
        One of ``VERDICTS``.

    Raises:
        ValueError: when side is not +1 or -1.
    """
    if side not in (-1, 1):
        raise ValueError(f"side must be +1 or -1, got {side}")
    lo, hi = (side * x for x in d.diff_ci)  # the claim's side made positive
    lo, hi = min(lo, hi), max(lo, hi)
    if d.n < MIN_PAIRS or math.isnan(lo) or math.isnan(hi):
        return "undecided"
    paper = None if effect is None else side * effect
    if hi < 0:
        return "reversed"
    if lo > 0:
        if paper is None or lo <= paper <= hi:
            return "holds"
        return "holds, smaller" if hi < paper else "holds, larger"
    return "fails" if paper is not None and not lo <= paper <= hi else "undecided"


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
        """A comparison with a ceiling from its ``Paired`` and ``Headroom``.

        Args:
            d: the comparison with the ceiling.
            room: the headroom it leaves (``headroom``).
            **more: the fields of a subclass (Table 1's ``rollouts_to_detect_headroom``).

        Returns:
            The record.
        """
        return cls(**vars(d), **vars(room), **more)


def headroom(baseline: float, ours: float, ceiling: float) -> Headroom:
    """What a ceiling leaves: baseline - ceiling, and the share of it that ours closes
    ((baseline - ours) / (baseline - ceiling); 1 reaches the ceiling, < 0 is worse than
    the baseline). Lower is better for the metric.

    Args:
        baseline: the baseline's mean.
        ours: ours' mean.
        ceiling: the ceiling's mean.

    Returns:
        The ``Headroom``, its share NaN where the ceiling equals the baseline.
    """
    room = baseline - ceiling
    return Headroom(float(room), float((baseline - ours) / room) if room != 0 else math.nan)
