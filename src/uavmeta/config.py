"""Typed, validated, immutable configuration.

A `Config` is a tree of frozen pydantic models, one section per layer of DESIGN.md.
It is built once from a preset YAML file plus ``key=value`` overrides and never
mutated afterwards; derived quantities are computed by functions (for example
`channel_constants`), never stored beside the values they derive from.

Bad input raises `ConfigError`, whose message names the offending field (dotted
path), the value and what is allowed.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

__all__ = [
    "ChannelConfig",
    "Config",
    "ConfigError",
    "TaskConfig",
    "WorldConfig",
    "apply_overrides",
    "channel_constants",
    "list_presets",
    "load_config",
    "preset_path",
]


class ConfigError(ValueError):
    """A configuration value, preset or override that cannot be used."""


class _Section(BaseModel):
    model_config = ConfigDict(
        frozen=True, extra="forbid", use_attribute_docstrings=True, strict=False
    )


class WorldConfig(_Section):
    """The geometry of the world and the drones (SPEC section 1)."""

    n_drones: int = Field(5, ge=1, le=64)
    """N, number of drone base stations."""
    n_clusters: int = Field(10, ge=1, le=256)
    """C, number of user clusters."""
    users_per_cluster: int = Field(30, ge=1, le=4096)
    """Users per cluster (U = C * users_per_cluster)."""
    area_radius: float = Field(7500.0, gt=0, allow_inf_nan=False)
    """Cluster centres are uniform in the disc of this radius around O, metres."""
    service_radius: float = Field(300.0, gt=0, allow_inf_nan=False)
    """d_r, radius of a cluster's service area, metres."""
    altitude_base: float = Field(200.0, gt=0, allow_inf_nan=False)
    """Altitude of drone 0, metres (H_n = altitude_base + altitude_step * n)."""
    altitude_step: float = Field(20.0, ge=0, allow_inf_nan=False)
    """Altitude increment between consecutive drones, metres."""
    speed: float = Field(30.0, gt=0, allow_inf_nan=False)
    """V, flight speed of every drone, m/s."""
    mission_time: float = Field(1200.0, gt=0, allow_inf_nan=False)
    """T, mission length, seconds: every drone must be home by then."""
    max_steps: int = Field(8, ge=1, le=64)
    """K, maximum number of flights per drone (at most K-1 cluster visits)."""


class ChannelConfig(_Section):
    """The air-to-ground channel (SPEC section 2)."""

    convention: Literal["paper", "physical"] = "paper"
    """`paper`: kappa=20 and the printed sigmas; `physical`: kappa=10, sigmas read as variances."""
    carrier_hz: float = Field(2e9, gt=0, allow_inf_nan=False)
    """f_c, carrier frequency, Hz."""
    tx_power_dbm: float = Field(20.0, allow_inf_nan=False)
    """P, user transmit power, dBm."""
    noise_dbm_per_hz: float = Field(-170.0, allow_inf_nan=False)
    """N0, noise power spectral density, dBm/Hz."""
    bandwidth_hz: float = Field(1e6, gt=0, allow_inf_nan=False)
    """B, resource-block bandwidth, Hz."""
    los_a: float = Field(12.08, gt=0, allow_inf_nan=False)
    """a, environment constant of the LoS probability (dense urban)."""
    los_b: float = Field(0.11, gt=0, allow_inf_nan=False)
    """b, environment constant of the LoS probability (dense urban)."""
    mu_los_db: float = Field(1.6, allow_inf_nan=False)
    """Mean excess path loss of LoS links, dB."""
    mu_nlos_db: float = Field(23.0, allow_inf_nan=False)
    """Mean excess path loss of NLoS links, dB."""


class TaskConfig(_Section):
    """The task distribution p(Z) and the training mode (SPEC section 3)."""

    p_min: float = Field(0.5, ge=0, le=1)
    """Lower bound of a cluster's activity probability p_c."""
    p_max: float = Field(1.0, ge=0, le=1)
    """Upper bound of a cluster's activity probability p_c."""
    peak_min: float = Field(0.0, ge=0, le=1)
    """Lower bound of the peak time m_c, as a fraction of T."""
    peak_max: float = Field(1.0, ge=0, le=1)
    """Upper bound of the peak time m_c, as a fraction of T."""
    spread_min: float = Field(0.05, gt=0, allow_inf_nan=False)
    """Lower bound of the spread s_c, as a fraction of T."""
    spread_max: float = Field(0.3, gt=0, allow_inf_nan=False)
    """Upper bound of the spread s_c, as a fraction of T."""
    bits_min: float = Field(0.2e9, gt=0, allow_inf_nan=False)
    """b_min, smallest request size, bits."""
    bits_max: float = Field(2e9, gt=0, allow_inf_nan=False)
    """b_max, largest request size, bits."""
    mode: Literal["fixed", "resample"] = "fixed"
    """`fixed`: every episode of a task replays one realization; `resample`: a fresh one each."""

    @model_validator(mode="after")
    def _ordered(self) -> TaskConfig:
        for lo, hi in (
            ("p_min", "p_max"),
            ("peak_min", "peak_max"),
            ("spread_min", "spread_max"),
            ("bits_min", "bits_max"),
        ):
            if getattr(self, lo) > getattr(self, hi):
                raise ValueError(
                    f"{lo}={getattr(self, lo)!r} must not exceed {hi}={getattr(self, hi)!r}"
                )
        return self


class Config(_Section):
    """The whole configuration tree."""

    world: WorldConfig = WorldConfig()
    """Geometry of the world and the drones."""
    channel: ChannelConfig = ChannelConfig()
    """Air-to-ground channel."""
    tasks: TaskConfig = TaskConfig()
    """Task distribution and training mode."""


def channel_constants(channel: ChannelConfig) -> dict[str, float]:
    """Constants derived from the channel convention (SPEC section 2).

    Returns a dict with ``kappa`` (the divisor of the path loss in dB in the SNR
    exponent), ``sigma_los_db`` and ``sigma_nlos_db`` (standard deviations of the
    excess path loss, dB), ``tx_power_w`` (W) and ``noise_w_per_hz`` (W/Hz).
    """
    if channel.convention == "paper":
        kappa, s_los, s_nlos = 20.0, 8.41, 33.78
    else:
        kappa, s_los, s_nlos = 10.0, 2.9, 5.81
    return {
        "kappa": kappa,
        "sigma_los_db": s_los,
        "sigma_nlos_db": s_nlos,
        "tx_power_w": 10.0 ** ((channel.tx_power_dbm - 30.0) / 10.0),
        "noise_w_per_hz": 10.0 ** ((channel.noise_dbm_per_hz - 30.0) / 10.0),
    }


# ----------------------------------------------------------------------------- presets


def _preset_dirs() -> list[Path]:
    """Where preset YAML files live: inside the installed package, else the checkout."""
    dirs = []
    packaged = resources.files("uavmeta") / "configs"
    if packaged.is_dir():
        dirs.append(Path(str(packaged)))
    checkout = Path(__file__).resolve().parents[2] / "configs"
    if checkout.is_dir():
        dirs.append(checkout)
    return dirs


def list_presets() -> list[str]:
    """Names of the bundled presets, sorted."""
    names = {p.stem for d in _preset_dirs() for p in d.glob("*.yaml")}
    return sorted(names)


def preset_path(name: str) -> Path:
    """Path of a preset given by name (``paper``) or as a path to a YAML file."""
    candidate = Path(name)
    if candidate.suffix in (".yaml", ".yml"):
        if not candidate.is_file():
            raise ConfigError(f"preset: file {name!r} does not exist")
        return candidate
    for d in _preset_dirs():
        p = d / f"{name}.yaml"
        if p.is_file():
            return p
    raise ConfigError(
        f"preset: unknown preset {name!r}; allowed: {', '.join(list_presets())} or a .yaml path"
    )


def _format_validation_error(err: ValidationError) -> str:
    parts = []
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"]) or "config"
        if e["type"] == "extra_forbidden":
            parts.append(f"{loc}: unknown field")
        elif e["type"] == "value_error":  # cross-field check: the message names the fields
            parts.append(f"{loc}: {e['msg'].removeprefix('Value error, ')}")
        else:
            parts.append(f"{loc}={e.get('input')!r}: {e['msg']}")
    return "; ".join(parts)


def _set_dotted(tree: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node = tree
    for p in parts[:-1]:
        child = node.setdefault(p, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{key}: {p!r} is a value, not a section")
        node = child
    node[parts[-1]] = value


def apply_overrides(tree: dict[str, Any], overrides: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """Return a copy of a raw config tree with ``section.field=value`` overrides applied.

    Values are parsed as YAML scalars (``3`` is an int, ``1e9`` a float, ``paper`` a
    string). Raises `ConfigError` for a malformed override.
    """
    import copy

    out = copy.deepcopy(tree)
    for item in overrides:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not p for p in key.split(".")):
            raise ConfigError(f"--set {item!r}: expected section.field=value")
        try:
            value = yaml.safe_load(raw) if raw.strip() else raw
        except yaml.YAMLError:
            value = raw
        _set_dotted(out, key, value)
    return out


def _yaml_floats(tree: Any) -> Any:
    # YAML 1.1 reads `1e9` (no dot) as a string; accept it as the float users mean.
    if isinstance(tree, dict):
        return {k: _yaml_floats(v) for k, v in tree.items()}
    if isinstance(tree, str):
        try:
            f = float(tree)
        except ValueError:
            return tree
        return f if math.isfinite(f) and any(ch in tree for ch in "eE.") else tree
    return tree


def config_from_dict(tree: dict[str, Any]) -> Config:
    """Validate a raw nested dict into a `Config`; raises `ConfigError` naming the field."""
    try:
        return Config.model_validate(_yaml_floats(tree))
    except ValidationError as err:
        raise ConfigError(_format_validation_error(err)) from None


def load_config(preset: str = "paper", overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """Build a validated `Config` from a preset name (or YAML path) and overrides."""
    path = preset_path(preset)
    try:
        tree = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"preset {str(path)!r}: not valid YAML ({err})") from None
    if not isinstance(tree, dict):
        raise ConfigError(f"preset {str(path)!r}: expected a mapping of sections")
    return config_from_dict(apply_overrides(tree, overrides))
