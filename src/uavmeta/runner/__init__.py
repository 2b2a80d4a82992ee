"""Runner layer: runs on disk (config, metrics table, parameters, plots) and their summaries."""

from uavmeta.runner.metrics import (
    convergence_iteration,
    mean_ci95,
    metrics_table,
    moving_average,
    t_quantile_975,
)
from uavmeta.runner.runs import (
    Run,
    evaluate_run,
    in_other_world,
    load_run,
    save_run,
    train_run,
)

__all__ = [
    "Run",
    "convergence_iteration",
    "evaluate_run",
    "in_other_world",
    "load_run",
    "mean_ci95",
    "metrics_table",
    "moving_average",
    "save_run",
    "t_quantile_975",
    "train_run",
]
