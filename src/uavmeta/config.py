"""Typed, validated, immutable configuration.

A `Config` is a tree of frozen pydantic models, one section per part of the model and
of the learners. It is built once from a preset YAML file plus ``key=value`` overrides
(`load_config`; `Config.with_overrides` varies one from Python) and never mutated
afterwards: `model_copy(update=...)` validates what it replaces. Derived quantities are
computed by functions (for example `channel_constants`), never stored beside the values
they derive from.

Bad input raises `ConfigError`, whose message names the offending field (dotted
path), the value and what is allowed.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import typing
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_core import InitErrorDetails, PydanticCustomError

__all__ = [
    "ALGO_CONFIGS",
    "AlgoConfig",
    "ChannelConfig",
    "Config",
    "ConfigError",
    "DuplicateKeyError",
    "EVALUATION_STREAM",
    "EVAL_SEED_LIMIT",
    "FLOAT32_MAX",
    "FLOAT32_TINY",
    "FieldRow",
    "HeuristicConfig",
    "IPPOConfig",
    "IacConfig",
    "MAPPOConfig",
    "MAX_EPISODES",
    "MAX_EPISODES_PER_ITERATION",
    "MetaConfig",
    "NetworkConfig",
    "PPOConfig",
    "QmixConfig",
    "RunConfig",
    "SEED_LIMIT",
    "TaskConfig",
    "TrainConfig",
    "VdrlConfig",
    "WorldConfig",
    "algo_defaults",
    "apply_overrides",
    "as_overrides",
    "bundled_folder",
    "channel_constants",
    "check_seed_value",
    "config_fields",
    "config_from_dict",
    "config_from_file",
    "config_to_yaml",
    "first_boolean",
    "list_presets",
    "load_config",
    "load_yaml_unique",
    "preset_path",
    "read_config_tree",
]


class ConfigError(ValueError):
    """A configuration value, preset or override that cannot be used. ``field``: the
    dotted name of the first field the validation refused (None when the error is not
    about one field)."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


def _holds_numbers(annotation: Any) -> bool:
    """Whether a field's annotation is a number, or a number or None, or a tuple of them
    (not a boolean: pydantic would take ``True`` for the number 1)."""
    if annotation in (int, float):
        return True
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is Annotated:
        return _holds_numbers(args[0])
    return bool(args) and bool not in args and any(_holds_numbers(a) for a in args)


YAML_BOOLEANS = "YAML reads true/false, yes/no and on/off as booleans"


def first_boolean(value: Any) -> tuple[str, str] | None:
    """``(where, word)`` of the first boolean in `value`, a scalar or a list or tuple of
    them: where is ``""`` for the scalar itself or ``"[i]"``, word ``true`` or
    ``false``; None when there is none. Pydantic would take a boolean for 1 or 0."""
    values = value if isinstance(value, list | tuple) else (value,)
    for i, v in enumerate(values):
        if isinstance(v, bool):
            return ("" if v is value else f"[{i}]"), str(v).lower()
    return None


class _Section(BaseModel):
    model_config = ConfigDict(
        frozen=True, extra="forbid", use_attribute_docstrings=True, strict=False
    )

    def model_copy(self, *, update: dict[str, Any] | None = None, deep: bool = False):
        """A copy with the fields in `update` replaced, validated as a new section
        would be: `ConfigError` names the refused field and value (pydantic's own
        `model_copy` keeps updated values unchecked, so ``actor_lr=-0.5`` would train).
        A section in `update` may be a section or a dict of the fields to change (the
        others keep their values)."""
        if not update:
            return super().model_copy(deep=deep)
        # Only the fields given when this section was made: the rest are defaults, or
        # follow from the given ones (lam once credit is step), and must follow again.
        data = self._given_fields()
        for key, value in update.items():
            current = getattr(self, key, None)
            if isinstance(value, dict) and isinstance(current, _Section):
                value = {**current._given_fields(), **value}  # the others keep their values
            data[key] = value
        try:
            new = type(self).model_validate(data)
        except ValidationError as err:
            first = ".".join(str(x) for x in err.errors()[0]["loc"]) or None
            raise ConfigError(_format_validation_error(err), field=first) from None
        return super(_Section, new).model_copy(deep=True) if deep else new

    def _given_fields(self) -> dict[str, Any]:
        """The fields given when this section was made, with their values: the rest are
        defaults, or follow from the given ones."""
        return {name: getattr(self, name) for name in self.model_fields_set}

    @field_validator("*", mode="after")
    @classmethod
    def _float32_range(cls, value: Any) -> Any:
        # The simulator and the learners compute in float32: 1e39 s would be inf and
        # 5e-324 m/s zero there, and a run would give G = 0 without a word.
        values = value if isinstance(value, list | tuple) else (value,)
        for v in values:
            if isinstance(v, float) and math.isfinite(v) and v != 0.0:
                if not FLOAT32_TINY <= abs(v) <= FLOAT32_MAX:
                    raise ValueError(
                        f"{v!r} is outside float32's range, in which the simulator computes "
                        f"(a magnitude of {FLOAT32_TINY:.3g}..{FLOAT32_MAX:.3g}, or 0)"
                    )
        return value

    @field_validator("*", mode="before")
    @classmethod
    def _booleans_and_numbers_apart(cls, value: Any, info) -> Any:
        # `--set world.n_drones=yes` must be refused, not give one drone, and
        # `--set meta.first_order=1` refused, not taken for true.
        field = cls.model_fields.get(info.field_name)
        if field is None:
            return value
        if _holds_numbers(field.annotation) and (found := first_boolean(value)):
            raise ValueError(f"expected a number, got the boolean {found[1]} ({YAML_BOOLEANS})")
        if _holds_booleans(field.annotation) and not isinstance(value, bool | None):
            raise ValueError(f"expected true or false, got {value!r}")
        return value


def _holds_booleans(annotation: Any) -> bool:
    """Whether a field's annotation is a boolean, or a boolean or None."""
    return annotation is bool or (
        bool in typing.get_args(annotation)
        and all(a in (bool, type(None)) for a in typing.get_args(annotation))
    )


MAX_DRONES = 64
"""Most drones a world may have (N), in a config and in an instance file alike."""
MAX_CLUSTERS = 256
"""Most clusters a world may have (C)."""
MAX_STEPS = 64
"""Most flights a drone may make (K): arrays of every episode carry a K axis."""
FLOAT32_MAX = 3.4028234663852886e38
"""Largest finite float32 (`numpy.finfo(numpy.float32).max`)."""
FLOAT32_TINY = 1.1754943508222875e-38
"""Smallest normal float32 (`numpy.finfo(numpy.float32).tiny`): below it a value
loses precision, and below 1.4e-45 it is zero."""
MAX_EPISODES_PER_ITERATION = 65536
"""Most episodes a training iteration collects per seed (`train.episodes_per_iteration`)."""
MAX_EPISODES = 1_000_000
"""Most episodes an evaluation draws per seed (`train.eval_episodes`, ``--episodes``):
they are all held at once, and their random numbers come from one 32-bit counter."""
SEED_LIMIT = 2**32
"""Seeds are 0..2**32-1: a seed becomes a 32-bit PRNG key, so a larger one would wrap
around (2**32 would give seed 0's world) or overflow."""


def check_seed_value(seed, name: str = "seed") -> int:
    """`seed` as a Python int when it is an integer in 0..SEED_LIMIT-1, else
    `ValueError` naming `name` and the value (a float would be truncated, a larger or
    negative integer would wrap around to another seed's world)."""
    import numpy as np

    try:
        value = np.asarray(seed) if not isinstance(seed, int) else None
    except TypeError:  # a PRNG key, say: not a number at all
        value = None
    if value is not None and value.ndim == 0 and value.dtype.kind in "iu":
        seed = int(value)  # a 0-d integer array (numpy or JAX) names a seed too
    integral = isinstance(seed, int | np.integer) and not isinstance(seed, bool)
    if not integral or not 0 <= seed < SEED_LIMIT:
        raise ValueError(f"{name}: must be an integer in 0..2**32-1, got {seed!r}")
    return int(seed)


EVALUATION_STREAM = 10**6
"""Evaluation seed e draws its episodes from stream ``EVALUATION_STREAM + e`` of a
training seed's key (`uavmeta.algos.train.evaluation_keys`), past every training stream."""
EVAL_SEED_LIMIT = SEED_LIMIT - EVALUATION_STREAM
"""Evaluation seeds are 0..EVAL_SEED_LIMIT-1: their stream, a 32-bit integer, must not
overflow."""


class WorldConfig(_Section):
    """The geometry of the world and the drones (docs/model.md section 1)."""

    n_drones: int = Field(5, ge=1, le=MAX_DRONES)
    """N, number of drone base stations."""
    n_clusters: int = Field(10, ge=1, le=MAX_CLUSTERS)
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
    max_steps: int = Field(8, ge=1, le=MAX_STEPS)
    """K, maximum number of flights per drone (at most K-1 cluster visits)."""


class ChannelConfig(_Section):
    """The air-to-ground channel (docs/model.md section 2)."""

    convention: Literal["paper", "physical"] = "paper"
    """`paper`: kappa=20 and the printed sigmas; `physical`: kappa=10, sigmas read as variances."""
    carrier_hz: float = Field(2e9, gt=0, allow_inf_nan=False)
    """f_c, carrier frequency, Hz."""
    # Within +-300 dB the linear values (1e-33 .. 1e27) and their ratio stay finite
    # and positive in float64; beyond, 10**(x/10) overflows or underflows to 0.
    tx_power_dbm: float = Field(20.0, ge=-300.0, le=300.0, allow_inf_nan=False)
    """P, user transmit power, dBm (-300..300)."""
    noise_dbm_per_hz: float = Field(-170.0, ge=-300.0, le=300.0, allow_inf_nan=False)
    """N0, noise power spectral density, dBm/Hz (-300..300)."""
    bandwidth_hz: float = Field(1e6, gt=0, allow_inf_nan=False)
    """B, resource-block bandwidth, Hz."""
    los_a: float = Field(12.08, gt=0, allow_inf_nan=False)
    """a, environment constant of the LoS probability (default: dense urban)."""
    los_b: float = Field(0.11, gt=0, allow_inf_nan=False)
    """b, environment constant of the LoS probability (default: dense urban)."""
    mu_los_db: float = Field(1.6, allow_inf_nan=False)
    """Mean excess path loss of LoS links, dB."""
    mu_nlos_db: float = Field(23.0, allow_inf_nan=False)
    """Mean excess path loss of NLoS links, dB."""


class TaskConfig(_Section):
    """The task distribution p(Z) and the training mode (docs/model.md section 3)."""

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
    """Actor, critic and mixer networks (docs/learning.md).

    Every learner sees the drone state ``[one_hot(l, C+1), tau/T, k/K]``: location,
    time left and flights made (the mask depends on k, so the state shows it)."""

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
    mixer_embed: int = Field(32, ge=1, le=1024)
    """QMIX: width of the mixing layer."""
    mixer_hyper_hidden: int = Field(64, ge=1, le=4096)
    """QMIX: hidden width of the hypernetworks that map the global state to mixing weights."""


class TrainConfig(_Section):
    """Training of every learner: what all of them share (docs/learning.md). The
    algorithm and its own options are the ``algo`` section."""

    iterations: int = Field(2000, ge=1, le=10_000_000)
    """Number of updates; one iteration collects a batch of episodes and makes one update."""
    episodes_per_iteration: int = Field(1, ge=1, le=MAX_EPISODES_PER_ITERATION)
    """Episodes collected per update (1 in the paper); losses average over them."""
    actor_lr: float = Field(1e-2, gt=0, allow_inf_nan=False)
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
    eval_episodes: int = Field(100, ge=1, le=MAX_EPISODES)
    """Fresh episodes per seed used by `uavmeta evaluate` unless --episodes is given."""


# ------------------------------------------------------------------ algorithm options


def _refuse(field: str, value: Any, message: str) -> ValidationError:
    """A validation error located at `field` of the section being validated (the
    section's own path is prefixed by pydantic), so the message reads ``algo.lam: ...``."""
    return ValidationError.from_exception_data(
        "algo",
        [
            InitErrorDetails(
                type=PydanticCustomError("value_error", message), loc=(field,), input=value
            )
        ],
    )


class _AlgoSection(_Section):
    """Options of one algorithm. `_only_with` maps an option to the (field, value) it
    needs: elsewhere the option has no effect, so giving it is refused, and leaving it
    out makes it null."""

    _only_with: ClassVar[dict[str, tuple[str, str]]] = {}

    @model_validator(mode="before")
    @classmethod
    def _applicable(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        out = dict(data)
        for option, (switch, needed) in cls._only_with.items():
            current = out.get(switch, cls.model_fields[switch].default)
            if current == needed:
                if option in out and out[option] is None:
                    raise _refuse(option, None, f"needs a value with {switch}={needed!r}")
                continue
            if out.get(option) is not None:
                raise _refuse(
                    option,
                    out[option],
                    f"{out[option]!r} has no effect with {switch}={current!r} "
                    f"(only with {switch}={needed!r}); remove it",
                )
            out[option] = None
        return out

    def _given_fields(self) -> dict[str, Any]:
        # An option that `_applicable` made null (no effect with its switch) follows
        # from the switch: given again, it would be refused once the switch changes.
        # The name always: a section of defaults (`algo_defaults`) given again as a
        # dict without one would be read as VD-RL's.
        given = {**super()._given_fields(), "name": self.name}
        return {k: v for k, v in given.items() if not (k in self._only_with and v is None)}


class VdrlConfig(_AlgoSection):
    """VD-RL, the paper's algorithm (docs/learning.md). By default each decision of a
    drone is credited with the team service that lands in wall time while it is in force,
    and its advantage is GAE(lambda) over the drone's own decisions."""

    name: Literal["vdrl"] = "vdrl"
    """The algorithm."""
    credit: Literal["wall_time", "step"] = "wall_time"
    """`wall_time`: decision k of drone n earns the team service of every arrival between
    this decision and its next one; `step`: the paper's eq. 8-12 as printed (step-indexed
    team reward r_k, one-step team TD error for the critics)."""
    gamma: float = Field(1.0, ge=0, le=1)
    """Discount factor per decision of the TD errors."""
    lam: float | None = Field(0.95, ge=0, le=1)
    """GAE lambda (credit wall_time only): 0 is the one-step TD advantage, 1 Monte Carlo."""
    actor_advantage: Literal["individual", "team_share"] | None = "individual"
    """credit step only: `individual` is the paper's A~_{n,k} = r_k + gamma V_n' - V_n;
    `team_share` gives every drone A_k / N (an ablation, docs/learning.md)."""

    _only_with: ClassVar[dict[str, tuple[str, str]]] = {
        "lam": ("credit", "wall_time"),
        "actor_advantage": ("credit", "step"),
    }


class IacConfig(_AlgoSection):
    """Independent actor-critic, the paper's baseline (docs/learning.md): each drone
    learns from its own service mu_{n,k}."""

    name: Literal["iac"] = "iac"
    """The algorithm."""
    shared_network: bool = True
    """true: one actor and one critic for all drones, the drone id appended to the state
    (the paper); false: separate networks per drone."""
    estimator: Literal["td", "gae"] = "td"
    """`td`: one-step TD error, critic on its square (the paper); `gae`: VD-RL's estimator,
    GAE(lambda) advantages and the critic regressing the lambda-return."""
    gamma: float = Field(1.0, ge=0, le=1)
    """Discount factor per decision of the TD errors."""
    lam: float | None = Field(0.95, ge=0, le=1)
    """GAE lambda (estimator gae only)."""

    _only_with: ClassVar[dict[str, tuple[str, str]]] = {"lam": ("estimator", "gae")}


class QmixConfig(_AlgoSection):
    """QMIX baseline (docs/learning.md): per-drone critics mixed by a monotonic
    hypernetwork, every actor on the team TD error divided by N."""

    name: Literal["qmix"] = "qmix"
    """The algorithm."""
    gamma: float = Field(1.0, ge=0, le=1)
    """Discount factor per decision of the team TD error."""


class HeuristicConfig(_AlgoSection):
    """A baseline that does not learn (docs/learning.md): `random` feasible actions,
    `greedy` nearest unvisited cluster, `stay_home`."""

    name: Literal["random", "greedy", "stay_home"]
    """The algorithm."""


class PPOConfig(_AlgoSection):
    """Options of the PPO learners, IPPO and MAPPO (docs/ppo.md). A member of the
    ``algo:`` section, chosen by ``algo.name``; the options every learner shares (step
    sizes, schedule, optimiser, entropy bonus, episodes per iteration) stay in ``train:``.
    """

    gamma: float = Field(1.0, ge=0, le=1)
    """Discount per decision of the TD errors and GAE (1: a drone's first return is G)."""
    lam: float = Field(0.95, ge=0, le=1)
    """lambda of GAE over each drone's own decisions (0: one-step TD, 1: Monte Carlo)."""
    clip: float = Field(0.2, gt=0, lt=1)
    """epsilon of the clipped surrogate: the ratio pi/pi_old is clipped to [1-eps, 1+eps]."""
    epochs: int = Field(4, ge=1, le=1000)
    """Passes over one iteration's experience."""
    minibatches: int = Field(4, ge=1, le=65536)
    """Minibatches per epoch; each holds about 1/minibatches of every drone's decisions
    (at most one per decision slot, so fewer when E*K is smaller)."""
    value_clip: float | None = Field(None, gt=0, allow_inf_nan=False)
    """Clip range of the value change per iteration in the critic loss (None: unclipped)."""
    advantage_normalisation: Literal["batch", "minibatch", "none"] = "batch"
    """Shift and scale the advantages to mean 0, standard deviation 1 over the valid
    decisions of the whole iteration (`batch`), of each minibatch (`minibatch`), or not
    at all (`none`)."""


class IPPOConfig(PPOConfig):
    """IPPO: per-drone actors and per-drone critics on the drone's own state."""

    name: Literal["ippo"] = "ippo"
    """The algorithm (the discriminator of the ``algo:`` section)."""


class MAPPOConfig(PPOConfig):
    """MAPPO: per-drone actors and one centralised critic on the global state."""

    name: Literal["mappo"] = "mappo"
    """The algorithm (the discriminator of the ``algo:`` section)."""


AlgoConfig = VdrlConfig | IacConfig | QmixConfig | IPPOConfig | MAPPOConfig | HeuristicConfig
"""The options of one algorithm, told apart by ``name``."""

ALGO_CONFIGS: dict[str, type[_AlgoSection]] = {
    "vdrl": VdrlConfig,
    "iac": IacConfig,
    "qmix": QmixConfig,
    "ippo": IPPOConfig,
    "mappo": MAPPOConfig,
    "random": HeuristicConfig,
    "greedy": HeuristicConfig,
    "stay_home": HeuristicConfig,
}
"""Algorithm name -> its options section (one entry per algorithm)."""


def algo_defaults(name: str) -> AlgoConfig:
    """The default options of algorithm `name` (ConfigError if unknown)."""
    if name not in ALGO_CONFIGS:
        raise ConfigError(
            f"algo.name={name!r}: unknown algorithm; allowed: {', '.join(ALGO_CONFIGS)}"
        )
    return ALGO_CONFIGS[name](name=name)


def _algo_section(value: Any) -> Any:
    """Validate a raw ``algo`` mapping as the options class its ``name`` selects (vdrl
    when absent); options of another algorithm are refused by name."""
    if not isinstance(value, dict):
        return value
    name = value.get("name", "vdrl")
    cls = ALGO_CONFIGS.get(name) if isinstance(name, str) else None
    if cls is None:
        raise _refuse(
            "name", name, f"{name!r} is not an algorithm; allowed: {', '.join(ALGO_CONFIGS)}"
        )
    for key in value:
        if key not in cls.model_fields:
            owners = [n for n, c in ALGO_CONFIGS.items() if key in c.model_fields]
            where = (
                f"an option of {', '.join(owners)}, not of {name}" if owners else "unknown field"
            )
            own = ", ".join(f for f in cls.model_fields if f != "name") or "none"
            raise _refuse(key, value[key], f"{where} ({name}'s options: {own})")
    return cls.model_validate({**value, "name": name})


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
    """Training settings shared by every learner."""
    algo: AlgoConfig = VdrlConfig()
    """The algorithm and its own options (``algo.name`` selects which)."""
    run: RunConfig = RunConfig()
    """Chunking and checkpoints of long commands (never changes results)."""
    meta: MetaConfig = Field(default_factory=lambda: MetaConfig())
    """Meta-training (MAML) and its baselines (docs/meta.md)."""

    @field_validator("algo", mode="wrap")
    @classmethod
    def _algo_by_name(cls, value: Any, handler) -> Any:
        return handler(_algo_section(value))

    def with_overrides(self, overrides: list[str] | tuple[str, ...]) -> Config:
        """This config with ``section.field=value`` overrides applied (the strings of
        ``--set``), validated as `load_config` validates: `ConfigError` names the field.
        The way to vary a config from Python; the config itself is never changed."""
        # The fields that were given (the preset's and overrides' tree, as `load_config`
        # read it): algo.name=ippo then starts from IPPO's options, and algo.credit=step
        # drops lam, as they do there. The learner's name stays, even where given by
        # default.
        tree = self.model_dump(exclude_unset=True)
        algo = self.algo.model_dump(include=set(self.algo._given_fields()))
        tree["algo"] = {**algo, "name": self.algo.name}
        return config_from_dict(apply_overrides(tree, overrides))


def channel_constants(channel: ChannelConfig) -> dict[str, float]:
    """Constants derived from the channel convention (docs/model.md section 2.5).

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


def bundled_folder(name: str) -> Path | None:
    """The folder `name` (``configs``, ``docs``, ``examples``) that ships with the
    package: inside the installed package (a wheel carries it as ``uavmeta/NAME``), else
    the checkout's (an editable install), never both (a stray folder beside an installed
    package would otherwise add files). None where there is none."""
    packaged = resources.files("uavmeta") / name
    if packaged.is_dir():
        return Path(str(packaged))
    checkout = Path(__file__).resolve().parents[2] / name
    return checkout if checkout.is_dir() else None


def _preset_dirs() -> list[Path]:
    """Where preset YAML files live (`bundled_folder` ``configs``)."""
    folder = bundled_folder("configs")
    return [folder] if folder is not None else []


def list_presets() -> list[str]:
    """Names of the bundled presets, sorted."""
    names = {p.stem for d in _preset_dirs() for p in d.glob("*.yaml")}
    return sorted(names)


def preset_path(name: str, relative_to: Path | None = None) -> Path:
    """Path of a preset given by name (``paper``) or as a path to a YAML file.

    A relative file path is taken from `relative_to` (a folder) where one is given,
    as an ``extends:`` is read from the folder of the file that holds it; from the
    working directory otherwise.
    """
    if not name or "\0" in name:
        raise ConfigError(f"preset: {name!r} is not a preset name or a file name")
    candidate = Path(name)
    if candidate.suffix in (".yaml", ".yml"):
        if relative_to is not None and not candidate.is_absolute():
            candidate = relative_to / candidate
        if candidate.is_dir():
            raise ConfigError(f"preset: {str(candidate)!r} is a directory, not a YAML file")
        if not candidate.is_file():
            raise ConfigError(f"preset: file {str(candidate)!r} does not exist")
        return candidate
    for d in _preset_dirs():
        p = d / f"{name}.yaml"
        if p.is_file():
            return p
    if not list_presets():  # a package copied without its configs/ folder
        raise ConfigError(
            f"preset: unknown preset {name!r}: this uavmeta has no bundled presets (no "
            "configs/ folder inside the package or beside its src/; reinstall it from "
            "its wheel, or with pip install -e . in a checkout), so only a .yaml path works"
        )
    raise ConfigError(
        f"preset: unknown preset {name!r}; allowed: {', '.join(list_presets())} or a .yaml path"
    )


# ------------------------------------------------------------------ listing the fields


@dataclass(frozen=True)
class FieldRow:
    """One configuration field, as `config_fields` lists it.

    name: dotted path as ``--set`` takes it (``world.n_drones``); type: ``int``,
    ``float``, ``bool``, ``str`` or ``list[int]``; allowed: the values it accepts in
    words (``1 <= x <= 64``, ``one of: paper, physical``); default: the default value
    (plain JSON types); doc: the field's docstring, whitespace collapsed to one paragraph.
    """

    name: str
    type: str
    allowed: str
    default: Any
    doc: str


def _number_bounds(metadata) -> str:
    """``1 <= x <= 64``, ``x > 0, finite``, ... from annotated-types constraints; ''."""
    lower = upper = None  # (operator as read left to right, bound)
    finite = False
    for m in metadata:
        for attr, side, op in (
            ("ge", "lo", "<="),
            ("gt", "lo", "<"),
            ("le", "hi", "<="),
            ("lt", "hi", "<"),
        ):
            bound = getattr(m, attr, None)
            if bound is not None and side == "lo":
                lower = (op, bound)
            elif bound is not None:
                upper = (op, bound)
        finite = finite or getattr(m, "allow_inf_nan", None) is False
    if lower and upper:  # both bounds: finite goes without saying
        return f"{lower[1]!r} {lower[0]} x {upper[0]} {upper[1]!r}"
    if lower:
        text = f"x {lower[0].replace('<', '>')} {lower[1]!r}"
    elif upper:
        text = f"x {upper[0]} {upper[1]!r}"
    else:
        return "finite" if finite else ""
    return text + (", finite" if finite else "")


def _describe(annotation, metadata) -> tuple[str, str]:
    """(type, allowed) of a field annotation and its constraints, in words."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if type(None) in args and len(args) == 2:  # `X | None`: an option used in some combinations
        inner = next(a for a in args if a is not type(None))
        type_name, allowed = _describe(inner, metadata)
        return type_name, f"{allowed}; null where it does not apply" if allowed else "or null"
    if origin is Literal:
        choices = typing.get_args(annotation)
        return "str", "one of: " + ", ".join(str(c) for c in choices)
    if origin is Annotated:
        inner, *extra = typing.get_args(annotation)
        meta = [m for e in extra for m in getattr(e, "metadata", [e])]
        return _describe(inner, [*metadata, *meta])
    if origin is tuple:
        args = typing.get_args(annotation)
        item_type, item_allowed = _describe(args[0], [])
        text = "a list" + (f", each {item_allowed}" if item_allowed else "")
        return f"list[{item_type}]", text
    if annotation is bool:
        return "bool", "true or false"
    if annotation in (int, float):
        return annotation.__name__, _number_bounds(metadata)
    return getattr(annotation, "__name__", str(annotation)), ""


def _algo_owners() -> dict[type, list[str]]:
    """Options class -> the algorithm names that use it, in `ALGO_CONFIGS` order."""
    owners: dict[type, list[str]] = {}
    for algo_name, cls in ALGO_CONFIGS.items():
        owners.setdefault(cls, []).append(algo_name)
    return owners


def _leaf_fields(model: type[BaseModel] | None = None, prefix: str = ""):
    """(dotted name, field info, owners) of every leaf field under `model`, in declaration
    order. The ``algo`` section lists the options of every algorithm (``owners`` names
    the algorithms a field belongs to; None outside ``algo``), ``algo.name`` once."""
    model = Config if model is None else model
    for name, info in model.model_fields.items():
        ann = info.annotation
        if name == "algo" and model is Config:
            yield f"{prefix}algo.name", info, None
            for cls, names in _algo_owners().items():
                for field, finfo in cls.model_fields.items():
                    if field != "name":
                        yield f"{prefix}algo.{field}", finfo, names
        elif isinstance(ann, type) and issubclass(ann, BaseModel):
            yield from _leaf_fields(ann, f"{prefix}{name}.")
        else:
            yield f"{prefix}{name}", info, None


def config_fields() -> list[FieldRow]:
    """Every field of `Config`, section by section in declaration order: its dotted name,
    type, allowed values, default and docstring (see `FieldRow`)."""
    rows = []
    for name, info, owners in _leaf_fields():
        if name == "algo.name":
            rows.append(
                FieldRow(
                    name,
                    "str",
                    f"one of: {', '.join(ALGO_CONFIGS)}",
                    Config().algo.name,
                    "The algorithm; its options are the algo.* fields marked with its name "
                    "(uavmeta train --algo sets it).",
                )
            )
            continue
        type_name, allowed = _describe(info.annotation, info.metadata)
        default = info.get_default(call_default_factory=True)
        if isinstance(default, tuple):
            default = list(default)
        doc = " ".join((info.description or "").split())
        if owners is not None:
            doc = f"[{', '.join(owners)}] {doc}"
        rows.append(FieldRow(name, type_name, allowed, default, doc))
    return rows


def config_to_yaml(cfg: Config) -> str:
    """The resolved config as YAML, in declaration order; loading it back as a preset
    (``--preset FILE.yaml``) gives an equal `Config`."""
    return yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)


# ------------------------------------------------------------------ error messages


def _names_under(loc: tuple) -> list[str]:
    """Valid field (or section) names at the level `loc[:-1]` of the config tree."""
    model: Any = Config
    for part in loc[:-1]:
        info = model.model_fields.get(part) if isinstance(part, str) else None
        ann = getattr(info, "annotation", None)
        if not (isinstance(ann, type) and issubclass(ann, BaseModel)):
            return []
        model = ann
    return list(model.model_fields)


def _suggestion(loc: tuple) -> str:
    """`` (did you mean world.n_drones?)`` for an unknown key at `loc`, or ''."""
    key = str(loc[-1])
    dotted = ".".join(str(x) for x in loc)
    all_fields = list(dict.fromkeys(name for name, _, _ in _leaf_fields()))
    # The right field name in the wrong section (`world.gamma`) or with no section.
    elsewhere = [f for f in all_fields if f.rsplit(".", 1)[-1] == key and f != dotted]
    if len(elsewhere) == 1:
        return f" (did you mean {elsewhere[0]}?)"
    if len(loc) == 1 and difflib.get_close_matches(key, ["extends"], n=1, cutoff=0.75):
        return " (did you mean extends:?)"  # read before the sections, not one of them
    siblings = _names_under(loc)
    close = difflib.get_close_matches(key, siblings, n=1, cutoff=0.6)
    if close:
        return f" (did you mean {'.'.join([*map(str, loc[:-1]), close[0]])}?)"
    close = difflib.get_close_matches(dotted, all_fields, n=1, cutoff=0.75)
    if close:
        return f" (did you mean {close[0]}?)"
    if siblings and len(loc) == 1:
        return f" (sections: {', '.join(siblings)})"
    return " (uavmeta config fields lists them)"


def _short_repr(value: Any, limit: int = 60) -> str:
    """`repr` on one line, cut to about `limit` characters."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _dotted(loc) -> str:
    """A validation error's location as ``section.field``; a key that holds a newline or
    another unprintable character (``--set $'a\\nb=1'``, a quoted YAML key) is written as
    its repr, so that the message stays one line."""
    return ".".join(str(x) if str(x).isprintable() else repr(str(x)) for x in loc)


def _format_validation_error(err: ValidationError) -> str:
    """One line naming each offending field (dotted), its value and what is allowed."""
    parts = []
    for e in err.errors():
        loc = _dotted(e["loc"]) or "config"
        msg = " ".join(str(e["msg"]).split())
        if e["type"] == "extra_forbidden":
            kind = "section" if len(e["loc"]) == 1 else "field"
            parts.append(f"{loc}: unknown {kind}{_suggestion(e['loc'])}")
        elif e["type"] == "invalid_key":
            parts.append(f"{loc}: keys must be names (strings), got {_short_repr(e['input'])}")
        elif e["type"] == "value_error":  # cross-field check: the message names the fields
            parts.append(f"{loc}: {msg.removeprefix('Value error, ')}")
        else:
            parts.append(f"{loc}={_short_repr(e.get('input'))}: {msg}")
    return "; ".join(parts)


def _set_dotted(tree: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node = tree
    for p in parts[:-1]:
        child = node.setdefault(p, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{_dotted(parts)}: {p!r} is a value, not a section")
        node = child
    node[parts[-1]] = value


def as_overrides(overrides) -> tuple[str, ...]:
    """`overrides` as a tuple of ``section.field=value`` strings; a single string is one
    override (iterating it would give one override per character). TypeError naming
    ``overrides`` for anything but a string or an iterable of strings."""
    if isinstance(overrides, str):
        return (overrides,)
    try:
        items = tuple(overrides)
    except TypeError:
        items = None
    if items is None or not all(isinstance(o, str) for o in items):
        raise TypeError(
            f"overrides: expected a list of 'section.field=value' strings, got {overrides!r}"
        )
    return items


def override_section(item: str) -> str:
    """The section an override ``section.field=value`` sets (``world``), for commands
    that allow only some sections."""
    return item.split("=", 1)[0].split(".", 1)[0].strip()


def apply_overrides(tree: dict[str, Any], overrides: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """Return a copy of a raw config tree with ``section.field=value`` overrides applied
    (`overrides` as `as_overrides` reads it: one string is one override).

    Values are parsed as YAML scalars (``3`` is an int, ``1e9`` a float, ``paper`` a
    string). Raises `ConfigError` for a malformed override.
    """
    import copy

    out = copy.deepcopy(tree)
    for item in as_overrides(overrides):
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
        # the raw key: load_config finds the preset file that holds it
        first = ".".join(str(x) for x in err.errors()[0]["loc"]) or None
        raise ConfigError(_format_validation_error(err), field=first) from None
    except RecursionError:  # a YAML alias that contains itself
        raise ConfigError("config: nested too deeply (a YAML alias refers to itself?)") from None


class DuplicateKeyError(yaml.constructor.ConstructorError):
    """A key given twice in one YAML mapping (`_UniqueKeyLoader`)."""

    def __init__(self, key, line: int, first: int):
        super().__init__(problem=f"duplicate key {key!r}")
        self.key, self.line, self.first = key, line, first

    def describe(self) -> str:
        """``duplicate key 'seeds' on line 3 (first on line 2); give each key once``."""
        return (
            f"duplicate key {self.key!r} on line {self.line} (first on line {self.first}); "
            "give each key once"
        )


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a key given twice in one mapping: PyYAML keeps the
    last, so a second ``world:`` section or ``extends:`` line would silently win."""

    def construct_mapping(self, node, deep=False):
        """The mapping of `node`; `DuplicateKeyError` (1-based lines) for a repeated key."""
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # `<<: *alias` may be overridden by the keys beside it
                key = self.construct_object(key_node, deep=True)
                try:
                    if key in seen:
                        raise DuplicateKeyError(key, key_node.start_mark.line + 1, seen[key] + 1)
                    seen[key] = key_node.start_mark.line
                except TypeError:  # an unhashable key: the base class says so
                    continue
        return super().construct_mapping(node, deep)


# YAML 1.1, PyYAML's, reads a float written without a dot or without the exponent's
# sign (`1e-3`, `1e30`, `1.0e30`) as a string; YAML 1.2 and every user mean a float.
_UniqueKeyLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def load_yaml_unique(text: str) -> Any:
    """`yaml.safe_load` of `text`, but a key given twice in one mapping raises
    `DuplicateKeyError` (with ``key``, ``line`` and ``first``, 1-based) instead of the
    last one silently winning. Other problems raise `yaml.YAMLError` as usual."""
    return yaml.load(text, Loader=_UniqueKeyLoader)


def read_config_tree(path: str | Path, run_dir: bool = False) -> dict[str, Any]:
    """The raw tree of a config file, such as a run directory's ``config.yaml``.

    An empty file gives ``{}``, except with `run_dir` (the file is a run directory's
    ``config.yaml``, which the package writes with every field: an empty one is damaged,
    not the defaults). `ConfigError` naming the file when it cannot be read, is
    not valid YAML (with the line), gives a key twice in one mapping (two ``world:``
    sections, say; naming the key and both lines) or does not hold a mapping of sections.
    """
    path = Path(path)
    try:
        tree = load_yaml_unique(path.read_text(encoding="utf-8"))
    except DuplicateKeyError as err:
        raise ConfigError(
            f"{str(path)!r}: {err.describe()}, the later one would silently replace it"
        ) from None
    except FileNotFoundError:
        raise ConfigError(f"{str(path)!r}: no such file") from None
    except OSError as err:
        raise ConfigError(f"{str(path)!r}: cannot read ({err.strerror})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{str(path)!r}: not a text file (not UTF-8)") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"{str(path)!r}: not valid YAML ({_yaml_problem(err)})") from None
    if tree is None and run_dir:
        raise ConfigError(
            f"{str(path)!r}: empty; a run's config.yaml holds every field of the config it "
            "ran with (the file is damaged)"
        )
    if tree is None:
        return {}
    if not isinstance(tree, dict):
        raise ConfigError(f"{str(path)!r}: expected a mapping of sections")
    return tree


def config_from_file(path: str | Path, run_dir: bool = False) -> Config:
    """`config_from_dict` of `read_config_tree(path, run_dir)`; `ConfigError` naming the
    file."""
    tree = read_config_tree(path, run_dir)
    try:
        return config_from_dict(tree)
    except ConfigError as err:
        raise ConfigError(f"{str(path)!r}: {err}") from None


def _merge(base: dict, top: dict) -> dict:
    """`top` laid over `base`, section by section (a new dict; neither is changed)."""
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _yaml_problem(err: yaml.YAMLError) -> str:
    """A YAML error on one line: what is wrong and where (``line 3, column 5``)."""
    problem = getattr(err, "problem", None) or getattr(err, "context", None) or str(err)
    mark = getattr(err, "problem_mark", None) or getattr(err, "context_mark", None)
    where = f", line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return " ".join(str(problem).split()) + where


def _leaf_keys(tree: dict, prefix: str = "", depth: int = 0) -> list[str]:
    """The dotted names of the values (not sections) of a raw tree, three levels deep
    at most (a config's sections hold fields; a YAML alias that contains itself stops
    there and is refused by the validation)."""
    keys = []
    for key, value in tree.items():
        name = f"{prefix}{key}"
        nested = isinstance(value, dict) and depth < 3
        keys += _leaf_keys(value, f"{name}.", depth + 1) if nested else [name]
    return keys


def _preset_tree(
    preset: str,
    chain: tuple[str, ...] = (),
    relative_to: Path | None = None,
    sources: dict[str, str] | None = None,
) -> dict[str, Any]:
    """The raw tree of a preset; ``extends: NAME`` lays it over another preset (a
    relative ``extends: FILE.yaml`` is found beside the file that names it). `sources`,
    when given, gets for each dotted field the file whose value wins."""
    path = preset_path(preset, relative_to)
    if str(path.resolve()) in chain:
        raise ConfigError(f"preset {str(path)!r}: extends itself (through {list(chain)})")
    try:
        tree = read_config_tree(path)
    except ConfigError as err:
        raise ConfigError(f"preset {err}") from None
    if not tree:  # a wrong path to a placeholder, say: not a silent default config
        raise ConfigError(
            f"preset {str(path)!r}: empty; a preset names what it changes, after "
            "`extends: paper` for the paper's world (docs/extending.md)"
        )
    parent = tree.pop("extends", None)
    if sources is not None:  # this file first: its values win over the ones it extends
        bundled = Path(preset).suffix not in (".yaml", ".yml")  # a name, as the user gave it
        named = preset if bundled else str(path)
        for key in _leaf_keys(tree):
            sources.setdefault(key, named)
    if parent is None:
        return tree
    if not isinstance(parent, str):
        raise ConfigError(f"preset {str(path)!r}: extends={parent!r} must be a preset name")
    try:
        preset_path(parent, path.parent)
    except ConfigError as err:  # name the file whose `extends:` is wrong
        why = str(err).removeprefix("preset: ")
        raise ConfigError(f"preset {str(path)!r}: extends: {why}") from None
    base = _preset_tree(parent, (*chain, str(path.resolve())), path.parent, sources)
    return _merge(base, tree)


def load_config(
    preset: str | os.PathLike = "paper", overrides: list[str] | tuple[str, ...] = ()
) -> Config:
    """Build a validated `Config` from a preset name (or YAML path) and overrides.

    A preset may start with ``extends: OTHER``: its sections are then laid over
    OTHER's, field by field (OTHER a preset name, or a YAML file found from the folder
    of the file that extends it). A value that is refused is named with the preset file
    that set it (``preset 'sub/child.yaml': world.n_drones=70: ...``) unless an override
    set it.
    """
    if isinstance(preset, os.PathLike):
        preset = os.fspath(preset)
    if not isinstance(preset, str):
        raise ConfigError(
            f"preset: expected a preset name or a YAML path, got {type(preset).__name__} {preset!r}"
        )
    sources: dict[str, str] = {}
    tree = _preset_tree(preset, sources=sources)
    set_here = {item.partition("=")[0].strip() for item in as_overrides(overrides)}
    try:
        return config_from_dict(apply_overrides(tree, overrides))
    except ConfigError as err:
        if err.field is None or err.field in set_here:
            raise
        # An unknown section or a section nested in itself is named by its prefix
        # (`foo`, `world.world`); the file is the one that set a value under it. The
        # sources run from the preset given to the ones it extends, so the first that
        # set the field or a key under it wrote the value refused: a mapping where the
        # parent has a number was blamed on the parent (trial 41).
        under = f"{err.field}."
        named = (v for k, v in sources.items() if k == err.field or k.startswith(under))
        source = next(named, None)
        if source is None:
            raise
        raise ConfigError(f"preset {source!r}: {err}", field=err.field) from None


# ----------------------------------------------------------------------- meta-training


class MetaConfig(_Section):
    """Meta-training of VD-RL by MAML (the paper's Algorithm 2; docs/meta.md)."""

    tasks: int = Field(8, ge=1, le=4096)
    """J, tasks sampled from p(Z) per meta-iteration (vmapped)."""
    meta_iterations: int = Field(2000, ge=1, le=10_000_000)
    """Number of outer (meta) updates of the initialisation."""
    inner_steps: int = Field(1, ge=1, le=16)
    """Inner VD-RL steps per task, each on a fresh experience (1 in the paper)."""
    alpha_a: float = Field(0.1, gt=0, allow_inf_nan=False)
    """Inner SGD step size of the actors (the paper's alpha_a)."""
    alpha_c: float = Field(0.01, gt=0, allow_inf_nan=False)
    """Inner SGD step size of the critics (the paper's alpha_c)."""
    beta: float = Field(3e-3, gt=0, allow_inf_nan=False)
    """Outer step size (the paper's beta)."""
    outer_optimizer: Literal["adam", "sgd"] = "adam"
    """Update rule of the outer step (Adam by default)."""
    first_order: bool = False
    """Drop the second-derivative term of the meta-gradient (first-order MAML)."""
    correction: Literal["none", "score"] = "none"
    """How the meta-gradient treats the inner experience's dependence on the initial
    parameters: `none` (plain MAML-RL, the experience is data) or `score` (adds the
    score-function term of the post-adaptation utility, E-MAML style; docs/meta.md).
    A new meta-training run (`uavmeta meta-train`, `uavmeta.meta.runs.meta_train_run`)
    starts `score` only with tasks >= 2, since a task's baseline is the mean G of the
    other tasks (one task alone would have none)."""
    entropy_coef: float | None = Field(None, ge=0, le=10, allow_inf_nan=False)
    """Entropy bonus of the VD-RL losses while the initialisation is learned (the inner
    and outer losses of meta-training, and pre-training's updates); None: the same as
    `train.entropy_coef`. The adaptation always uses `train.entropy_coef`, so a bonus
    set here keeps the initialisation stochastic without changing the VD-RL that adapts
    it (docs/meta.md)."""


Config.model_rebuild()
