"""How often the package's 95% intervals cover the true value, on simulated data whose
truth is known: the figures that `uavmeta.stats.ratio_of_means_ci95` and
`uavmeta.meta.adapt.task_interval` cite.

Run: ``python benchmarks/interval_coverage.py [--draws 2000] [--seed 0]``.

1. A ratio of means over n paired units, as "meta-trained converges in 50% of random
   initialisation's iterations" states: b ~ Gamma(2, 275) iterations (mean 550,
   skewed), a = 0.5 b times a log-normal factor of mean 1, so the true ratio of the
   means is 0.5. Fieller's interval (the package's) against the BCa bootstrap of the
   pairs (`scipy.stats.bootstrap`, 2,000 resamples; what the package used before), at
   n = 3, 5, 10 and 20. BCa is slow: it gets a tenth of the draws.
2. The mean of an adaptation study's T x S curves, T = 20 unseen tasks x S = 10 seeds:
   each curve's value is a task effect (normal, sd 0.03) plus a seed effect (normal, sd
   0.03). The t-interval over the 200 curves pooled (the package before) against the
   t-interval over the 20 task means (`task_interval`, the package now).

Each row prints the share of draws whose interval holds the truth; for Fieller, among
the draws that gave an interval, and the share that gave none (an unbounded set, said as
"no interval"). The last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import warnings

import numpy as np
from _script import run_script
from scipy.stats import DegenerateDataWarning, bootstrap

from uavmeta.meta.adapt import task_interval
from uavmeta.stats import mean_ci95, ratio_of_means_ci95

TRUE_RATIO = 0.5


def _pairs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    b = rng.gamma(2.0, 275.0, n)
    a = TRUE_RATIO * b * rng.lognormal(0.0, 0.6, n) / math.exp(0.18)  # E[factor] = 1
    return a, b


def _bca(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    with np.errstate(divide="ignore", invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", DegenerateDataWarning)
        ci = bootstrap(
            (a, b),
            lambda u, v, axis=-1: np.mean(u, axis=axis) / np.mean(v, axis=axis),
            paired=True,
            vectorized=True,
            n_resamples=2000,
            method="BCa",
            rng=np.random.default_rng(0),
        ).confidence_interval
    return float(ci.low), float(ci.high)


def ratio_rows(draws: int, seed: int) -> list[dict]:
    """Coverage of the ratio's intervals at each n, over `draws` (Fieller) and
    `draws` // 10 (BCa) simulated studies."""
    rows = []
    for n in (3, 5, 10, 20):
        rng = np.random.default_rng([seed, n])
        fieller = unbounded = 0
        for _ in range(draws):
            _, lo, hi = ratio_of_means_ci95(*_pairs(rng, n))
            if math.isnan(lo):
                unbounded += 1
            else:
                fieller += lo <= TRUE_RATIO <= hi
        bca = 0
        for _ in range(draws // 10):
            lo, hi = _bca(*_pairs(rng, n))
            bca += lo <= TRUE_RATIO <= hi
        rows.append(
            {
                "n": n,
                "fieller": fieller / (draws - unbounded) if unbounded < draws else math.nan,
                "fieller_no_interval": unbounded / draws,
                "bca": bca / (draws // 10),
            }
        )
    return rows


def task_rows(draws: int, seed: int, tasks: int = 20, seeds: int = 10) -> dict:
    """Coverage of the pooled and the per-task t-intervals of an adaptation study's mean
    (true mean 0), over `draws` simulated studies."""
    rng = np.random.default_rng([seed, 99])
    pooled = by_task = 0
    for _ in range(draws):
        values = rng.normal(0.0, 0.03, (tasks, 1)) + rng.normal(0.0, 0.03, (tasks, seeds))
        _, lo, hi = mean_ci95(values.ravel())
        pooled += lo <= 0.0 <= hi
        _, lo, hi = task_interval(values.ravel(), tasks)
        by_task += lo <= 0.0 <= hi
    return {"tasks": tasks, "seeds": seeds, "pooled": pooled / draws, "by_task": by_task / draws}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--draws", type=int, default=2000, help="simulated studies per row")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.draws < 10:
        parser.error(f"--draws: at least 10, got {args.draws}")
    ratios = ratio_rows(args.draws, args.seed)
    print("ratio of means, true 0.5: share of 95% intervals that hold it")
    print(f"{'n':>4} {'Fieller':>8} {'no int.':>8} {'BCa':>8}")
    for r in ratios:
        none = r["fieller_no_interval"]
        print(f"{r['n']:>4} {r['fieller']:>8.3f} {none:>8.3f} {r['bca']:>8.3f}")
    tasks = task_rows(args.draws, args.seed)
    print(
        f"mean of {tasks['tasks']} tasks x {tasks['seeds']} seeds: pooled curves "
        f"{tasks['pooled']:.3f}, over the tasks {tasks['by_task']:.3f}"
    )
    print(json.dumps({"ratio": ratios, "study_mean": tasks, "draws": args.draws}))


if __name__ == "__main__":
    run_script(main, "interval_coverage")
