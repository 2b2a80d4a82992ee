"""The figures `uavmeta reproduce` knows, by name (no heavy imports: the CLI checks
FIGURE against these before loading anything)."""

from __future__ import annotations

__all__ = ["FIGURE_LABELS", "META_FIGURES"]

FIGURE_LABELS: dict[str, str] = {
    "service-over-time": "VDRL4",
    "value-decomposition": "VDRL1",
    "value-within-iterations": "VDRL2",
    "convergence": "VDRL3",
    "trajectories": "meta1",
    "meta-convergence": "meta2",
    "iterations-vs-drones": "meta3",
    "service-vs-drones": "meta4",
}
"""Figure name -> the paper's figure label, in the order `reproduce all` makes them."""

META_FIGURES: tuple[str, ...] = (
    "trajectories",
    "meta-convergence",
    "iterations-vs-drones",
    "service-vs-drones",
)
"""The figures built from meta-learning parts (meta-training, pre-training, adaptation).
No part of theirs serves the other figures or the ablation, so with ``jobs=2`` one
process computes these and a second one the rest, with no part computed twice."""
