"""What the convergence rule reports for a curve that has nothing left to learn: G flat
at 0.8 from the first iteration, with independent noise per iteration, as a stochastic
policy's episodes give. Noiseless, the rule answers 50 (its window); with noise, later.

Run: ``python benchmarks/convergence_noise.py [--curves 200] [--iterations 2000]``.

For each noise level (standard deviation of G per iteration) it prints the median and
mean convergence iteration over `--curves` curves, a curve that does not converge
counting as I (docs/model.md section 5.12), and how many did not converge. The last line
is JSON. For scale: VD-RL's G on the paper's world varies by about 0.09-0.11 per
iteration while its policy explores (entropy near 2 nats) and 0.003-0.012 once it is
nearly deterministic.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from _script import run_script

from uavmeta.runner.metrics import convergence_counted

NOISE = (0.0, 0.01, 0.03, 0.05, 0.08, 0.1)


def rows(curves: int, iterations: int, seed: int = 0) -> list[dict]:
    """One row per noise level of `NOISE`."""
    rng = np.random.default_rng(seed)
    out = []
    for sd in NOISE:
        g = np.clip(0.8 + rng.normal(0.0, sd, (curves, iterations)), 0.0, 1.0)
        counted, converged = convergence_counted(list(g))
        counted = np.asarray(counted, dtype=float)
        out.append(
            {
                "noise_sd": sd,
                "median": float(np.median(counted)),
                "mean": float(counted.mean()),
                "not_converged": int(curves - np.sum(converged)),
            }
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--curves", type=int, default=200)
    parser.add_argument("--iterations", type=int, default=2000)
    args = parser.parse_args()
    if args.curves < 1 or args.iterations < 1:
        parser.error(f"--curves and --iterations: at least 1, got {args.curves}, {args.iterations}")
    table = rows(args.curves, args.iterations)
    print(f"G = 0.8 + noise, {args.curves} curves of {args.iterations} iterations")
    print(f"{'noise sd':>9} {'median':>7} {'mean':>7} {'not converged':>14}")
    for r in table:
        print(
            f"{r['noise_sd']:>9.2f} {r['median']:>7.0f} {r['mean']:>7.0f} "
            f"{r['not_converged']:>10}/{args.curves}"
        )
    print(json.dumps({"rows": table, "curves": args.curves, "iterations": args.iterations}))


if __name__ == "__main__":
    run_script(main, "convergence_noise")
