"""Algorithms layer: networks, experience, VD-RL and its baselines (pure functions)."""
