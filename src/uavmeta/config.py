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
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

__all__ = [
    "ChannelConfig",
    "Config",
    "ConfigError",
    "MetaConfig",
    "NetworkConfig",
    "RunConfig",
    "TaskConfig",
    "TrainConfig",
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


class NetworkConfig(_Section):
    """Actor, critic and mixer networks (SPEC section 5)."""

    actor_hidden: tuple[Annotated[int, Field(ge=1, le=4096)], ...] = (64, 64)
    """Hidden layer widths of each drone's policy MLP."""
    critic_hidden: tuple[Annotated[int, Field(ge=1, le=4096)], ...] = (64, 64)
    """Hidden layer widths of each drone's value MLP."""
    activation: Literal["tanh", "relu", "elu"] = "tanh"
    """Activation of the hidden layers."""
    init: Literal["lecun_normal", "glorot_uniform", "orthogonal"] = "lecun_normal"
    """Weight initialisation of every dense layer (biases start at 0). `orthogonal` costs
    about 10 s of XLA compile time per non-square layer on CPU."""
    actor_out_scale: float = Field(0.01, gt=0, allow_inf_nan=False)
    """Gain of the policy's output layer (small: a near-uniform initial policy)."""
    critic_out_scale: float = Field(1.0, gt=0, allow_inf_nan=False)
    """Gain of the value network's output layer."""
    step_feature: bool = False
    """Append ``k / K`` (flights made, normalised) to the SPEC state ``[one_hot(l), tau/T]``.
    k is part of the drone's own state (SPEC 4); without it the critics cannot tell a
    wasted step from a free one, and the team reward r_k of the other drones' k-th flights
    rewards burning steps on short hops (measured: G falls below random's)."""
    exclude_stay: bool = False
    """Drop the zero-length flight to the drone's own cluster from the policy's support.
    With the SPEC state ``[one_hot(l), tau/T]`` such a flight leaves the state unchanged, so
    no critic can see the step it wastes, and every actor-critic learner converges to
    stalling at one cluster until K runs out (measured: VD-RL's G falls to 0). The env's
    mask is unchanged; home stays allowed."""
    mixer_embed: int = Field(32, ge=1, le=1024)
    """QMIX: width of the mixing layer."""
    mixer_hyper_hidden: int = Field(64, ge=1, le=4096)
    """QMIX: hidden width of the hypernetworks that map the global state to mixing weights."""


class TrainConfig(_Section):
    """Training of VD-RL and its baselines (SPEC section 5)."""

    iterations: int = Field(2000, ge=1, le=10_000_000)
    """Number of updates; one iteration collects a batch of episodes and makes one update."""
    episodes_per_iteration: int = Field(1, ge=1, le=65536)
    """Episodes collected per update (1 in the paper); losses average over them."""
    gamma: float = Field(0.99, ge=0, le=1)
    """Discount factor of the TD errors and advantages."""
    actor_lr: float = Field(3e-4, gt=0, allow_inf_nan=False)
    """Initial step size alpha_a of the policy networks."""
    critic_lr: float = Field(3e-3, gt=0, allow_inf_nan=False)
    """Initial step size alpha_c of the value networks (and the QMIX mixer)."""
    lr_schedule: Literal["inverse", "constant"] = "inverse"
    """`inverse`: alpha_i = alpha_0 / (1 + i / lr_decay_iterations), which tends to 0 with a
    divergent sum (Proposition 1, condition 3); `constant`: alpha_i = alpha_0."""
    lr_decay_iterations: float = Field(1000.0, gt=0, allow_inf_nan=False)
    """Iterations over which the `inverse` schedule halves the step sizes."""
    optimizer: Literal["adam", "sgd"] = "adam"
    """Update rule applied to the gradients (Adam by default, as in the paper)."""
    entropy_coef: float = Field(0.0, ge=0, allow_inf_nan=False)
    """Weight of an entropy bonus on the actors (0: none, as in the paper)."""
    eval_episodes: int = Field(100, ge=1, le=1_000_000)
    """Fresh episodes per seed used by `uavmeta evaluate` unless --episodes is given."""
    critic_individual_weight: float = Field(0.0, ge=0, allow_inf_nan=False)
    """VD-RL: weight of the individual TD errors ``sum_{n,k} A~_{n,k}^2`` added to the
    critics' loss (0: eq. 11 alone, as in SPEC 5). The team TD error pins only the sum of
    the V_n, so each drone's share, and with it its individual advantage, is arbitrary;
    this term makes every V_n estimate the team return (docs/learning.md)."""
    team_credit: Literal["step", "time"] = "step"
    """VD-RL: what a drone's decision is credited with. `step` (SPEC 5): the team reward
    r_k of everyone's k-th flights plus TD bootstrapping by step index; `time`: the team
    reward earned after the decision in wall time (Monte Carlo, undiscounted), with the
    critics as baselines fitted to it. `time` ignores gamma, critic_individual_weight and
    home_value (docs/learning.md)."""
    home_value: Literal["zero", "learned"] = "zero"
    """VD-RL: a drone's value once home. `zero` (SPEC 5); `learned`: the critic's value of
    the home state (location O, no time left, step k), so that going home is not charged
    with the rewards r_k the other drones earn at later steps (docs/learning.md)."""


class RunConfig(_Section):
    """How a long command executes: chunking and checkpoints. Nothing here changes a
    result (a resumed run equals an uninterrupted one whatever these are), so a
    checkpoint can be resumed with other values."""

    chunk_iterations: int = Field(50, ge=1, le=1_000_000)
    """Iterations per jitted chunk: Python regains control (progress, NaN checks,
    checkpoints) after each chunk. Ctrl-C is answered at once whatever this is."""
    checkpoint_seconds: float = Field(30.0, ge=0, allow_inf_nan=False)
    """A checkpoint is written after the first chunk that ends at least this many seconds
    after the last checkpoint (0: after every chunk), so at most about this much work is
    lost to a crash or SIGKILL."""


class Config(_Section):
    """The whole configuration tree."""

    world: WorldConfig = WorldConfig()
    """Geometry of the world and the drones."""
    channel: ChannelConfig = ChannelConfig()
    """Air-to-ground channel."""
    tasks: TaskConfig = TaskConfig()
    """Task distribution and training mode."""
    network: NetworkConfig = NetworkConfig()
    """Actor, critic and mixer networks."""
    train: TrainConfig = TrainConfig()
    """Training of VD-RL and its baselines."""
    run: RunConfig = RunConfig()
    """Chunking and checkpoints of long commands (never changes results)."""
    meta: MetaConfig = Field(default_factory=lambda: MetaConfig())
    """Meta-training (MAML) and its baselines (docs/meta.md)."""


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


def _merge(base: dict, top: dict) -> dict:
    """`top` laid over `base`, section by section (a new dict; neither is changed)."""
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _preset_tree(preset: str, chain: tuple[str, ...] = ()) -> dict[str, Any]:
    """The raw tree of a preset; ``extends: NAME`` lays it over another preset."""
    path = preset_path(preset)
    if str(path) in chain:
        raise ConfigError(f"preset {str(path)!r}: extends itself (through {list(chain)})")
    try:
        tree = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"preset {str(path)!r}: not valid YAML ({err})") from None
    if not isinstance(tree, dict):
        raise ConfigError(f"preset {str(path)!r}: expected a mapping of sections")
    parent = tree.pop("extends", None)
    if parent is None:
        return tree
    if not isinstance(parent, str):
        raise ConfigError(f"preset {str(path)!r}: extends={parent!r} must be a preset name")
    return _merge(_preset_tree(parent, (*chain, str(path))), tree)


def load_config(preset: str = "paper", overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """Build a validated `Config` from a preset name (or YAML path) and overrides.

    A preset may start with ``extends: OTHER``: its sections are then laid over
    OTHER's, field by field.
    """
    return config_from_dict(apply_overrides(_preset_tree(preset), overrides))


# ----------------------------------------------------------------------- meta-training


class MetaConfig(_Section):
    """Meta-training of VD-RL by MAML (the paper's Algorithm 2; docs/meta.md)."""

    tasks: int = Field(8, ge=1, le=4096)
    """J, tasks sampled from p(Z) per meta-iteration (vmapped)."""
    meta_iterations: int = Field(300, ge=1, le=10_000_000)
    """Number of outer (meta) updates of the initialisation."""
    inner_steps: int = Field(1, ge=1, le=16)
    """Inner VD-RL steps per task, each on a fresh experience (1 in the paper)."""
    alpha_a: float = Field(0.1, gt=0, allow_inf_nan=False)
    """Inner SGD step size of the actors (the paper's alpha_a)."""
    alpha_c: float = Field(0.01, gt=0, allow_inf_nan=False)
    """Inner SGD step size of the critics (the paper's alpha_c)."""
    beta: float = Field(1e-3, gt=0, allow_inf_nan=False)
    """Outer step size (the paper's beta)."""
    outer_optimizer: Literal["adam", "sgd"] = "adam"
    """Update rule of the outer step (Adam by default)."""
    first_order: bool = False
    """Drop the second-derivative term of the meta-gradient (first-order MAML)."""
    correction: Literal["none", "score"] = "none"
    """How the meta-gradient treats the inner experience's dependence on the initial
    parameters: `none` (plain MAML-RL, the experience is data) or `score` (adds the
    score-function term of the post-adaptation utility, E-MAML style; docs/meta.md)."""


Config.model_rebuild()
