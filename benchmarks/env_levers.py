"""The levers of the simulator's throughput, measured side by side in one process.

Run: ``python benchmarks/env_levers.py [seconds]``. Rows: fixed-mode episodes/s of
the paper preset (64 realizations x 64 episodes, 2x64 MLP policy) on one core and on
every core, with JAX's default threefry keys and with the cheaper ``rbg`` generator;
each printed as a ratio against the one-core threefry baseline of the same run.
"""

import json
import sys

from _script import run_script

from uavmeta.algos.devices import host_devices

host_devices()

from uavmeta import load_config  # noqa: E402
from uavmeta.runner.bench import env_figures  # noqa: E402


def main(seconds: float = 6.0) -> None:
    cfg = load_config("paper")
    rows = {}
    for devices in (1, None):
        for prng in ("threefry2x32", "rbg"):
            r = env_figures(cfg, seconds=seconds, devices=devices, prng_impl=prng, rows=("fixed",))
            rows[f"{r['devices']} device(s), {prng}"] = r["jax_episodes_per_s"]
    base = rows["1 device(s), threefry2x32"]
    for name, rate in rows.items():
        print(f"{name:32s} {rate:10,.0f} episodes/s  {rate / base:5.2f}x")
    print(
        json.dumps(
            {"baseline_episodes_per_s": base, "ratios": {k: v / base for k, v in rows.items()}}
        )
    )


if __name__ == "__main__":
    run_script(lambda: main(float(sys.argv[1]) if len(sys.argv) > 1 else 6.0), "env_levers")
