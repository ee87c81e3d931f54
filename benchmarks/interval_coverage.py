"""Coverage of the paired interval at the sizes that decide (issue 43): how often each
candidate 95% interval of a mean holds the true mean, by simulation.

Candidates, of n paired differences:
* ``percentile``: the project's interval today, ``stats.bootstrap`` of the mean (percentile,
  2,000 resamples, its fixed seed);
* ``t``: Student's t-interval, mean +- t_{0.975, n-1} s / sqrt(n);
* ``bootstrap_t``: the studentized bootstrap, quantiles of (mean* - mean) / (s* / sqrt(n));
* ``hull``: the smallest interval holding both ``t`` and ``bootstrap_t``.

Data: normal, t(3), lognormal(0, 1), and a mixture shaped like Table 4's differences (90%
small, N(0.08, 0.05); 10% large, N(2.8, 0.4)). With ``--sims`` 2,000 the Monte Carlo sd of a
coverage near 0.95 is 0.005.

    .venv/bin/python benchmarks/interval_coverage.py            # about 2 minutes on 2 cores
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import stats as sps

from matsm.experiments import stats


def draw(rng, kind: str, sims: int, n: int) -> tuple[np.ndarray, float]:
    """sims samples of n differences, and their true mean."""
    if kind == "normal":
        return rng.normal(size=(sims, n)), 0.0
    if kind == "t3":
        return rng.standard_t(3, size=(sims, n)), 0.0
    if kind == "lognormal":
        return rng.lognormal(0.0, 1.0, size=(sims, n)), float(np.exp(0.5))
    big = rng.random((sims, n)) < 0.1
    return np.where(big, rng.normal(2.8, 0.4, (sims, n)), rng.normal(0.08, 0.05, (sims, n))), 0.9 * 0.08 + 0.1 * 2.8


def intervals(rng, x: np.ndarray, resamples: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    sims, n = x.shape
    m, s = x.mean(1), x.std(1, ddof=1)
    half = sps.t.ppf(0.975, n - 1) * s / np.sqrt(n)
    out = {"t": (m - half, m + half)}
    pct = np.array([stats.bootstrap(row, stats.STATISTICS["mean"]) for row in x])
    out["percentile"] = (pct[:, 0], pct[:, 1])
    xb = x[:, rng.integers(0, n, (resamples, n))]  # [sims, resamples, n]
    mb, sb = xb.mean(-1), xb.std(-1, ddof=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        tb = np.nan_to_num((mb - m[:, None]) / (sb / np.sqrt(n)), nan=0.0, posinf=0.0, neginf=0.0)
    qlo, qhi = np.percentile(tb, [2.5, 97.5], axis=1)
    out["bootstrap_t"] = (m - qhi * s / np.sqrt(n), m - qlo * s / np.sqrt(n))
    out["hull"] = (np.minimum(out["t"][0], out["bootstrap_t"][0]), np.maximum(out["t"][1], out["bootstrap_t"][1]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sims", type=int, default=2000)
    ap.add_argument("--resamples", type=int, default=999)
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 15, 20, 30, 50, 100])
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    names = ("percentile", "t", "bootstrap_t", "hull")
    print(f"{'data':>10} {'n':>4} " + " ".join(f"{k:>12}" for k in names))
    for kind in ("normal", "t3", "lognormal", "mixture"):
        for n in args.sizes:
            x, mu = draw(rng, kind, args.sims, n)
            found = intervals(rng, x, args.resamples)
            cover = {k: float(np.mean((lo <= mu) & (mu <= hi))) for k, (lo, hi) in found.items()}
            print(f"{kind:>10} {n:>4} " + " ".join(f"{cover[k]:>12.3f}" for k in names))


if __name__ == "__main__":
    main()
