"""The learners' settings shared by the reproduction and the benchmarks.

`LEARNER_STEP_SIZES`: each learner's pair of initial step sizes picked by the same
sweep (benchmarks/lr_sweep.py); `ABLATION_ROWS` and `ABLATION_STEPS`: the split of the
VD-RL - IAC gap into its causes (benchmarks/ablation.py, docs/learning.md), trained with
the common step sizes `ABLATION_STEP_SIZES` on the same seeds (paired differences).
"""

from __future__ import annotations

__all__ = [
    "ABLATION_CHAIN",
    "ABLATION_ROWS",
    "ABLATION_STEPS",
    "ABLATION_STEP_SIZES",
    "LEARNER_STEP_SIZES",
    "learner_overrides",
]

LEARNER_STEP_SIZES: dict[str, list[str]] = {
    "vdrl": ["train.actor_lr=1e-2", "train.critic_lr=3e-3"],
    "iac": ["train.actor_lr=3e-3", "train.critic_lr=3e-3"],
    "qmix": ["train.actor_lr=1e-2", "train.critic_lr=3e-3"],
    "ippo": ["train.actor_lr=1e-3", "train.critic_lr=3e-3"],
    "mappo": ["train.actor_lr=3e-4", "train.critic_lr=1e-3"],
}
"""Algorithm -> its step-size overrides of the `paper` preset (the sweep's best pair);
an algorithm not named here runs with the preset's."""


def learner_overrides(algo: str) -> list[str]:
    """``algo.name=ALGO`` and the algorithm's step sizes (`LEARNER_STEP_SIZES`)."""
    return [f"algo.name={algo}", *LEARNER_STEP_SIZES.get(algo, [])]


ABLATION_ROWS: dict[str, tuple[str, list[str]]] = {
    "A": ("IAC as the paper (shared network, one-step TD, own credit)", ["algo.name=iac"]),
    "B": ("IAC, separate networks", ["algo.name=iac", "algo.shared_network=false"]),
    "C": (
        "IAC, separate networks, GAE(0.95)",
        ["algo.name=iac", "algo.shared_network=false", "algo.estimator=gae"],
    ),
    "D": ("VD-RL default (separate, GAE(0.95), wall-time team credit)", ["algo.name=vdrl"]),
    "E": ("VD-RL, wall-time credit, one-step TD (lam = 0)", ["algo.name=vdrl", "algo.lam=0"]),
    "F": ("VD-RL, wall-time credit, Monte Carlo (lam = 1)", ["algo.name=vdrl", "algo.lam=1"]),
    "G": (
        "VD-RL, step credit (eq. 8-11), shared team advantage A_k/N",
        ["algo.name=vdrl", "algo.credit=step", "algo.actor_advantage=team_share"],
    ),
    "H": (
        "VD-RL as written (paper_as_written: step credit, per-drone A~)",
        ["algo.name=vdrl", "algo.credit=step"],
    ),
}
"""Row -> (description, overrides of the `paper` preset)."""

ABLATION_STEP_SIZES = ["train.actor_lr=3e-3", "train.critic_lr=3e-3"]
"""Step sizes of every ablation row: IAC's pick of the sweep, within 0.011 of VD-RL's
best there, so the gap is not inflated by IAC's step size."""

ABLATION_STEPS = [
    ("architecture: shared -> separate networks", "B", "A"),
    ("estimator: one-step TD -> GAE(0.95), own credit", "C", "B"),
    ("credit: own -> team (wall time), GAE", "D", "C"),
    ("total: VD-RL default - IAC as the paper", "D", "A"),
    ("credit: own -> team (wall time), one-step TD", "E", "B"),
    ("estimator: one-step TD -> GAE(0.95), team wall-time credit", "D", "E"),
    ("estimator: GAE(0.95) -> Monte Carlo, team wall-time credit", "F", "D"),
    ("credit: step-indexed team A_k/N -> wall-time team, one-step TD", "E", "G"),
    ("credit and estimator: step-indexed team A_k/N, one-step TD -> the default", "D", "G"),
    ("actor advantage: A_k/N -> per-drone A~ (the paper as written)", "H", "G"),
    ("VD-RL default - the paper as written", "D", "H"),
]
"""(what changes, row after, row before): paired differences after - before."""

ABLATION_CHAIN = ("A", "B", "C", "D")
"""The main chain, one change at a time from IAC as the paper runs it to the default
VD-RL: the rows the reproduction trains (its steps sum to the total gap)."""
