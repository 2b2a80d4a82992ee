"""Typed config: presets, overrides, refusals that name field, value and what is allowed."""

from __future__ import annotations

import pydantic
import pytest

from uavmeta.config import (
    Config,
    ConfigError,
    apply_overrides,
    list_presets,
    load_config,
)


def test_presets_load_with_the_spec_values():
    assert {"paper", "physical"} <= set(list_presets())
    cfg = load_config("paper")
    w = cfg.world
    # SPEC section 1 defaults.
    assert (w.n_drones, w.n_clusters, w.users_per_cluster, w.max_steps) == (5, 10, 30, 8)
    assert (w.area_radius, w.service_radius, w.speed, w.mission_time) == (7500, 300, 30, 1200)
    assert (w.altitude_base, w.altitude_step) == (200.0, 20.0)
    assert cfg.channel.convention == "paper"
    assert (cfg.channel.los_a, cfg.channel.los_b) == (12.08, 0.11)
    assert (cfg.tasks.bits_min, cfg.tasks.bits_max) == (0.2e9, 2e9)  # YAML 2.0e8, 2.0e9
    assert cfg.tasks.mode == "fixed"
    phys = load_config("physical")
    assert phys.channel.convention == "physical"
    assert phys.world == w and phys.tasks == cfg.tasks


def test_preset_by_yaml_path(tmp_path):
    p = tmp_path / "mine.yaml"
    p.write_text("world:\n  n_drones: 2\n")
    cfg = load_config(str(p))
    assert cfg.world.n_drones == 2
    assert cfg.world.n_clusters == 10  # unspecified fields keep their defaults


def test_overrides_parse_yaml_scalars():
    cfg = load_config(
        "paper",
        [
            "world.n_drones=3",
            "tasks.bits_max=1e9",
            "tasks.mode=resample",
            "channel.convention=physical",
            "world.speed=25",
        ],
    )
    assert cfg.world.n_drones == 3 and isinstance(cfg.world.n_drones, int)
    assert cfg.tasks.bits_max == 1e9 and isinstance(cfg.tasks.bits_max, float)  # "1e9"
    assert cfg.tasks.mode == "resample"
    assert cfg.channel.convention == "physical"
    assert cfg.world.speed == 25.0


def test_apply_overrides_does_not_mutate_its_input():
    tree = {"world": {"n_drones": 5}}
    out = apply_overrides(tree, ["world.n_drones=2"])
    assert tree == {"world": {"n_drones": 5}} and out["world"]["n_drones"] == 2


def test_config_is_immutable():
    cfg = load_config("paper")
    with pytest.raises(pydantic.ValidationError):
        cfg.world.n_drones = 3
    assert cfg.world.n_drones == 5


@pytest.mark.parametrize(
    ("override", "field", "value", "allowed"),
    [
        ("world.n_drones=0", "world.n_drones", "0", "greater than or equal to 1"),
        ("world.max_steps=0", "world.max_steps", "0", "greater than or equal to 1"),
        ("world.speed=-3", "world.speed", "-3", "greater than 0"),
        ("world.mission_time=.nan", "world.mission_time", "nan", "finite"),
        ("world.service_radius=.inf", "world.service_radius", "inf", "finite"),
        ("tasks.p_max=1.5", "tasks.p_max", "1.5", "less than or equal to 1"),
        ("channel.convention=foo", "channel.convention", "foo", "'paper' or 'physical'"),
        ("tasks.mode=online", "tasks.mode", "online", "'fixed' or 'resample'"),
        ("world.n_drones=two", "world.n_drones", "two", "integer"),
        ("world.n_drones=2.5", "world.n_drones", "2.5", "integer"),
    ],
)
def test_bad_value_names_field_value_and_what_is_allowed(override, field, value, allowed):
    with pytest.raises(ConfigError) as err:
        load_config("paper", [override])
    msg = str(err.value)
    assert field in msg and value in msg and allowed in msg, msg


def test_unknown_field_and_section_are_refused():
    with pytest.raises(ConfigError, match=r"world\.n_drone: unknown field"):
        load_config("paper", ["world.n_drone=3"])
    with pytest.raises(ConfigError, match=r"wrld: unknown field"):
        load_config("paper", ["wrld.n_drones=3"])


@pytest.mark.parametrize(
    ("lo", "hi", "lo_v", "hi_v"),
    [
        ("p_min", "p_max", "0.9", "0.6"),
        ("peak_min", "peak_max", "0.8", "0.2"),
        ("spread_min", "spread_max", "0.5", "0.1"),
        ("bits_min", "bits_max", "3e9", "2e9"),
    ],
)
def test_cross_field_order_checks(lo, hi, lo_v, hi_v):
    with pytest.raises(ConfigError) as err:
        load_config("paper", [f"tasks.{lo}={lo_v}", f"tasks.{hi}={hi_v}"])
    msg = str(err.value)
    assert lo in msg and hi in msg and "must not exceed" in msg, msg
    # Equal bounds are fine (a degenerate but valid distribution).
    cfg = load_config("paper", [f"tasks.{lo}={hi_v}", f"tasks.{hi}={hi_v}"])
    assert getattr(cfg.tasks, lo) == getattr(cfg.tasks, hi)


@pytest.mark.parametrize("item", ["world.n_drones", "=3", "world..n_drones=3", ".x=1"])
def test_malformed_override_is_refused(item):
    with pytest.raises(ConfigError, match="expected section.field=value"):
        load_config("paper", [item])


def test_override_into_a_value_is_refused():
    with pytest.raises(ConfigError, match=r"world\.n_drones\.x: 'n_drones' is a value"):
        load_config("paper", ["world.n_drones.x=3"])


def test_unknown_preset_lists_the_allowed_ones(tmp_path):
    with pytest.raises(ConfigError, match="unknown preset 'nope'.*paper.*physical"):
        load_config("nope")
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(str(tmp_path / "missing.yaml"))
    bad = tmp_path / "bad.yaml"
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_config(str(bad))


def test_every_field_has_a_docstring():
    for section in (Config, *(f.annotation for f in Config.model_fields.values())):
        for name, field in section.model_fields.items():
            assert field.description, f"{section.__name__}.{name} has no docstring"


def test_preset_extends_another_field_by_field(tmp_path):
    cfg = load_config("paper_time_credit")
    base = load_config("paper")
    assert cfg.train.team_credit == "time" and cfg.network.step_feature
    assert cfg.world == base.world and cfg.train.gamma == base.train.gamma  # inherited
    loop = tmp_path / "loop.yaml"
    loop.write_text(f"extends: {loop}\n")
    with pytest.raises(ConfigError, match="extends itself"):
        load_config(str(loop))
    bad = tmp_path / "bad.yaml"
    bad.write_text("extends: [paper]\n")
    with pytest.raises(ConfigError, match="must be a preset name"):
        load_config(str(bad))
