"""The statistics module against known answers: interval coverage and test power by simulation."""

import math

import numpy as np
import pytest
from scipy import stats as sp

from matsm.experiments import stats


def test_bootstrap_intervals_cover_the_truth_about_95_percent_of_the_time():
    """Normal samples (the mean) and exponential ones (the IQM, whose truth is known in closed
    form), 30 values each: the 95% percentile intervals cover the truth in 90-98% of 1,000 trials.
    Their true coverage is about 0.936 (the mean's: P(|t_29| < 1.96 sqrt(29/30))) and 0.940 (the
    IQM's, measured over 12,000), and the Monte Carlo sd 0.008: both bounds lie 4 sd or more
    away (seeds 0-11 of the draws: 0.914 to 0.953; at 300 trials two of them failed)."""
    rng = np.random.default_rng(1)
    q1, q3 = -math.log(0.75), -math.log(0.25)
    iqm_exp = 2 * ((q1 + 1) * math.exp(-q1) - (q3 + 1) * math.exp(-q3))  # E[X | q1 < X < q3], X ~ Exp(1)
    cases = ((lambda: rng.normal(0.7, 0.3, 30), stats.STATISTICS["mean"], 0.7),
             (lambda: rng.exponential(1.0, 30), stats.iqm, iqm_exp))
    for draw, statistic, truth in cases:
        hits = []
        for seed in range(1000):
            lo, hi = stats.bootstrap(draw(), statistic, resamples=1000, seed=seed)
            hits.append(lo <= truth <= hi)
        assert 0.90 <= np.mean(hits) <= 0.98, np.mean(hits)


def test_stratified_bootstrap_resamples_within_strata():
    """Two strata of constant values, 0 and 10: every resample keeps half of each, so the
    pooled mean's interval is the point 5 (an unstratified bootstrap would spread it)."""
    x = np.stack([np.zeros(20), np.full(20, 10.0)], 1)
    assert stats.bootstrap(x, stats.STATISTICS["mean"]) == (5.0, 5.0)


def test_paired_tests_are_more_powerful_than_welch_on_correlated_samples_and_keep_their_level():
    """Episode i of two policies shares its start, which explains most of the variance (sd
    0.3 of 0.32): a difference of 0.1 over 40 pairs is found by the paired t-test and
    Wilcoxon's nearly always, by Welch's test rarely; with no difference each rejects at
    about its level."""
    rng = np.random.default_rng(2)

    def rates(effect, trials=300):
        hits = np.zeros(3)
        for _ in range(trials):
            start = rng.normal(1.0, 0.3, 40)
            a, b = start + rng.normal(effect, 0.1, 40), start + rng.normal(0.0, 0.1, 40)
            r = stats.paired(a, b)
            hits += np.array([r.p_t, r.p_wilcoxon, r.p_welch]) < 0.05
        return hits / trials
    t, wilcoxon, welch = rates(0.1)
    assert t > 0.95 and wilcoxon > 0.95 and welch < 0.45
    assert np.all(rates(0.0) < 0.09)


def test_minimal_detectable_difference_has_its_power_and_rollouts_for_inverts_it():
    """At a true difference equal to the MDE, the paired t-test rejects in about 80% of trials."""
    rng = np.random.default_rng(3)
    n, sd = 25, 0.2
    effect = stats.mde(sd, n)
    np.testing.assert_allclose(effect, (sp.t.ppf(0.975, n - 1) + sp.t.ppf(0.8, n - 1)) * sd / 5)
    power = np.mean([sp.ttest_1samp(rng.normal(effect, sd, n), 0.0).pvalue < 0.05 for _ in range(1000)])
    assert 0.75 <= power <= 0.85, power
    need = stats.rollouts_for(sd, effect)
    assert need == n or (need == n - 1 and stats.mde(sd, n - 1) <= effect)
    assert stats.mde(sd, stats.rollouts_for(0.3, 0.05)) <= 0.05 < stats.mde(0.3, stats.rollouts_for(0.3, 0.05) - 1)
    assert stats.rollouts_for(0.3, 0.0) is None and math.isnan(stats.mde(0.3, 1))


def test_describe_and_paired_leave_out_missing_values():
    values = [1.0, np.nan, 3.0, 2.0, 4.0]
    c = stats.describe(values)
    assert (c.n, c.missing) == (4, 1) and c.mean == 2.5
    np.testing.assert_allclose(c.std, np.std([1, 3, 2, 4], ddof=1))
    assert c.mean_ci[0] <= 2.5 <= c.mean_ci[1] and c.iqm_ci[0] <= c.iqm <= c.iqm_ci[1]
    r = stats.paired([1.0, 2.0, np.nan, 4.0], [0.5, np.nan, 1.0, 3.0])  # pairs 0 and 3 remain
    assert r.n == 2 and r.diff == pytest.approx(0.75)
    assert math.isnan(stats.describe([1.0]).std)
    with pytest.raises(ValueError):
        stats.paired([1.0, 2.0], [1.0])


def test_one_verdict_rule_gives_each_outcome_from_the_claims_side():
    """Every outcome of the rule, for a claim of ours below (side -1) against the paper's
    -0.2, and the side taken from the claim, not from the sign of the paper's number."""
    def vs(lo, hi, n=30):
        return stats.Paired(n, diff_ci=(lo, hi))
    below = -1
    assert stats.verdict(vs(-0.3, -0.1, n=29), below, -0.2) == "undecided"  # too few pairs
    assert stats.verdict(vs(-0.3, -0.1), below, -0.2) == "holds"  # excludes 0, includes the paper's
    assert stats.verdict(vs(-0.15, -0.05), below, -0.2) == "holds, smaller"  # excludes 0 and the paper's
    assert stats.verdict(vs(-0.6, -0.3), below, -0.2) == "holds, larger"
    assert stats.verdict(vs(-0.05, 0.04), below, -0.2) == "fails"  # includes 0, excludes the paper's
    assert stats.verdict(vs(0.1, 0.3), below, -0.2) == "reversed"  # excludes 0 on the other side
    assert stats.verdict(vs(-0.25, 0.02), below, -0.2) == "undecided"
    assert stats.verdict(vs(math.nan, math.nan), below, -0.2) == "undecided"
    assert stats.verdict(vs(0.01, 0.3), 1) == "holds"  # a claim of direction only
    assert stats.verdict(vs(-0.05, 0.3), 1) == "undecided"
    assert stats.verdict(vs(-0.3, -0.05), 1) == "reversed"
    # Table 4 at 650k: full minus no optimisation claimed above 0, the paper's number -0.01
    assert stats.verdict(vs(0.05, 0.4), 1, -0.01) == "holds, larger"
    with pytest.raises(ValueError, match="side"):
        stats.verdict(vs(0.1, 0.2), -0.2)
    assert set(stats.VERDICTS) >= {"holds", "fails", "reversed", "undecided"}
    assert vars(stats.headroom(1.0, 0.8, 0.6)) == pytest.approx({"headroom": 0.4, "share": 0.5})


def test_paired_interval_covers_at_every_size_that_gets_a_verdict():
    """The interval that decides (``paired``'s, ``mean_interval``) holds the true mean of the
    differences in at least 93% of 600 samples (Monte Carlo sd 0.009 near 0.95; tolerance two
    sd, so at least 0.912) at n = MIN_PAIRS, 50 and 100, on normal, t(3), lognormal and a
    few-large-many-small mixture shaped like Table 4's (10% near 2.8, the rest near 0.08)."""
    rng = np.random.default_rng(4)
    shapes = {"normal": (lambda n: rng.normal(size=n), 0.0), "t3": (lambda n: rng.standard_t(3, n), 0.0),
              "lognormal": (lambda n: rng.lognormal(0.0, 1.0, n), math.exp(0.5)),
              "mixture": (lambda n: np.where(rng.random(n) < 0.1, rng.normal(2.8, 0.4, n), rng.normal(0.08, 0.05, n)),
                          0.1 * 2.8 + 0.9 * 0.08)}
    d = rng.normal(size=stats.MIN_PAIRS)
    assert stats.paired(d, np.zeros_like(d)).diff_ci == stats.mean_interval(d)  # the interval that decides
    for n in (stats.MIN_PAIRS, 50, 100):
        for name, (draw, truth) in shapes.items():
            hits = [lo <= truth <= hi for lo, hi in (stats.mean_interval(draw(n)) for _ in range(600))]
            assert np.mean(hits) >= 0.93 - 2 * 0.009, (name, n, np.mean(hits))


def test_paired_counts_the_episodes_each_way_and_tests_their_signs():
    r = stats.paired([1.0, 2.0, 3.0, 4.0, 0.0], [0.0, 1.0, 2.0, 4.0, 1.0])
    assert (r.better, r.worse) == (3, 1)
    assert r.p_sign == pytest.approx(sp.binomtest(3, 4).pvalue)


def test_wilson_interval_matches_its_formula_and_covers_proportions():
    lo, hi = stats.wilson([1] * 7 + [0] * 13)  # 7 of 20: statsmodels' proportion_confint(7, 20, method='wilson')
    np.testing.assert_allclose([lo, hi], [0.1812, 0.5671], atol=1e-4)
    assert stats.wilson([0] * 40)[0] == 0.0 and 0.05 < stats.wilson([0] * 40)[1] < 0.1
    rng = np.random.default_rng(4)
    hits = [lo <= 0.3 <= hi for lo, hi in (stats.wilson(rng.random(40) < 0.3) for _ in range(1000))]
    assert 0.92 <= np.mean(hits) <= 0.98


TABLES = ("table1.json", "box_bumper.json", "evaluate.json", "table2.json", "table3.json", "table4.json")


def test_every_committed_table_is_what_the_code_writes_from_its_values(tmp_path):
    """``matsm rescore`` of every committed table's JSON (Table 1, box bumper, evaluate, Tables
    2-4), its statistics, comparisons and claims spoiled first, writes back the committed
    JSON, markdown and CSV byte for byte: re-decided from the values with today's statistics,
    the committed files are what the code says of their episodes."""
    import json
    from pathlib import Path

    from matsm.cli import main

    root = Path(__file__).resolve().parents[1]
    paths = sorted(p for d in ("docs/results/*", "docs/two_robot_tables_*") for p in root.glob(f"{d}/*.json")
                   if p.name in TABLES)
    assert len(paths) >= 20
    for i, path in enumerate(paths):
        spoiled = json.loads(path.read_text())  # emptied in place: the keys' order is the file's
        for key in ("comparisons", "ours_minus", "reach_disentangled_vs_conditional", "ceilings", "gap", "claim"):
            if key in spoiled:
                spoiled[key] = {}
        (tmp_path / f"{i}").mkdir()
        (tmp_path / f"{i}" / path.name).write_text(json.dumps(spoiled))
        out = tmp_path / f"{i}" / "out"
        assert main(["rescore", str(tmp_path / f"{i}" / path.name), "--out", str(out)]) == 0, path
        for written in out.iterdir():
            if written.suffix in (".json", ".md", ".csv"):
                assert written.read_bytes() == (path.parent / written.name).read_bytes(), f"{written.name} of {path}"
