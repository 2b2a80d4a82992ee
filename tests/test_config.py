"""Typed config: presets, overrides, refusals that name field, value and what is allowed."""

from __future__ import annotations

import json
import re

import pydantic
import pytest

from uavmeta.config import (
    ALGO_CONFIGS,
    Config,
    ConfigError,
    VdrlConfig,
    algo_defaults,
    apply_overrides,
    config_fields,
    config_from_dict,
    config_to_yaml,
    list_presets,
    load_config,
    read_config_tree,
)


def test_presets_load_with_the_spec_values():
    assert {"paper", "physical"} <= set(list_presets())
    cfg = load_config("paper")
    w = cfg.world
    # docs/model.md section 1 defaults.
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
    p.write_text("extends: papr\nworld:\n  n_drones: 2\n")
    with pytest.raises(ConfigError, match=r"mine.yaml': extends: unknown preset 'papr'"):
        load_config(str(p))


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


def test_model_copy_and_with_overrides_validate_what_they_replace():
    # pydantic's own model_copy keeps updated values unchecked: a notebook's
    # `model_copy(update={"actor_lr": -0.5})` trained with a negative step size.
    cfg = load_config("paper")
    with pytest.raises(ConfigError, match=r"actor_lr=-0.5: Input should be greater than 0"):
        cfg.train.model_copy(update={"actor_lr": -0.5})
    with pytest.raises(ConfigError, match=r"world.n_drones=-5") as err:
        cfg.model_copy(update={"world": {"n_drones": -5}})
    assert err.value.field == "world.n_drones"
    with pytest.raises(ConfigError, match="speed='fast'"):
        cfg.world.model_copy(update={"speed": "fast"})
    with pytest.raises(ConfigError, match="nope: unknown section"):
        cfg.model_copy(update={"nope": 1})
    # A section given as a dict becomes a section; the fields left out keep their values.
    slow = load_config("paper", ["world.speed=17", "train.actor_lr=0.002"])
    three = slow.model_copy(update={"world": {"n_drones": 3}})
    assert isinstance(three.world, type(cfg.world)) and three.world.n_drones == 3
    assert three.world.speed == 17.0 and slow.world.n_drones == 5  # not reset to 30
    assert slow.model_copy(update={"train": {"iterations": 7}}).train.actor_lr == 0.002
    # A learner's own section keeps its learner (it read as VD-RL's without its name).
    ippo = load_config("paper_ippo")
    assert ippo.model_copy(update={"algo": {"gamma": 0.9}}).algo.name == "ippo"
    # An option that follows from another follows again (lam has no effect with step).
    assert cfg.algo.model_copy(update={"credit": "step"}).lam is None
    assert cfg.model_copy() == cfg and cfg.model_copy(deep=True) == cfg
    # with_overrides: the --set strings, validated as load_config validates them.
    four = cfg.with_overrides(["world.n_drones=4"])
    assert four == load_config("paper", ["world.n_drones=4"]) and cfg.world.n_drones == 5
    with pytest.raises(ConfigError, match=r"world.n_drone: unknown field \(did you mean"):
        cfg.with_overrides(["world.n_drone=4"])
    with pytest.raises(ConfigError, match="train.actor_lr=-1"):
        cfg.with_overrides(["train.actor_lr=-1"])
    # Another learner starts from its own options, and a switch turns its options on
    # and off, as with load_config (trial 24).
    for switch in (["algo.name=ippo"], ["algo.credit=step"]):
        assert cfg.with_overrides(switch) == load_config("paper", switch)
    step = load_config("paper", ["algo.credit=step"])
    assert step.with_overrides(["algo.credit=wall_time"]) == cfg
    iac = load_config("paper_iac")
    assert iac.with_overrides(["algo.estimator=gae"]) == load_config(
        "paper_iac", ["algo.estimator=gae"]
    )
    ippo = load_config("paper", ["algo.name=ippo", "algo.clip=0.1"])
    assert (
        ippo.with_overrides([]) == ippo
        and ippo.with_overrides(["world.n_drones=3"]).algo == ippo.algo
    )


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


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("world.n_drone=3", "world.n_drone: unknown field (did you mean world.n_drones?)"),
        ("wrld.n_drones=3", "wrld: unknown section (did you mean world?)"),
        ("train.iteration=5", "train.iteration: unknown field (did you mean train.iterations?)"),
        # The right name in the wrong section, or with no section at all.
        ("world.actor_lr=0.1", "world.actor_lr: unknown field (did you mean train.actor_lr?)"),
        ("n_drones=3", "n_drones: unknown section (did you mean world.n_drones?)"),
        (
            "zzz=1",
            "zzz: unknown section "
            "(sections: world, channel, tasks, network, train, algo, run, meta)",
        ),
        ("world.qqqq=1", "world.qqqq: unknown field (uavmeta config fields lists them)"),
    ],
)
def test_unknown_field_and_section_suggest_the_nearest_name(override, message):
    with pytest.raises(ConfigError) as err:
        load_config("paper", [override])
    assert str(err.value) == message


def test_unknown_field_in_a_preset_file_suggests_the_nearest_name(tmp_path):
    p = tmp_path / "mine.yaml"
    p.write_text("world:\n  n_drones: 2\n  speeed: 3\nchanel:\n  los_a: 1\n")
    with pytest.raises(ConfigError) as err:
        load_config(str(p))
    msg = str(err.value)
    assert "world.speeed: unknown field (did you mean world.speed?)" in msg
    assert "chanel: unknown section (did you mean channel?)" in msg
    assert "\n" not in msg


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


def test_a_package_without_its_presets_says_so(monkeypatch):
    # A copy of src/ without configs/ listed no presets: "allowed: " and nothing after.
    from uavmeta import config

    monkeypatch.setattr(config, "_preset_dirs", lambda: [])
    with pytest.raises(ConfigError, match=r"'paper': this uavmeta has no bundled presets"):
        load_config("paper")


def test_every_field_has_a_docstring():
    sections = [f.annotation for n, f in Config.model_fields.items() if n != "algo"]
    for section in (Config, *sections, *ALGO_CONFIGS.values()):
        for name, field in section.model_fields.items():
            assert field.description, f"{section.__name__}.{name} has no docstring"


def test_preset_extends_another_field_by_field(tmp_path):
    cfg = load_config("paper_as_written")
    base = load_config("paper")
    assert cfg.algo.credit == "step" and base.algo.credit == "wall_time"
    assert cfg.world == base.world and cfg.train == base.train  # inherited
    loop = tmp_path / "loop.yaml"
    loop.write_text(f"extends: {loop}\n")
    with pytest.raises(ConfigError, match="extends itself"):
        load_config(str(loop))
    bad = tmp_path / "bad.yaml"
    bad.write_text("extends: [paper]\n")
    with pytest.raises(ConfigError, match="must be a preset name"):
        load_config(str(bad))


def test_a_relative_extends_is_read_beside_the_file_that_names_it(tmp_path, monkeypatch):
    folder = tmp_path / "presets"
    (folder / "sub").mkdir(parents=True)
    (folder / "base.yaml").write_text("extends: paper\nworld:\n  n_drones: 2\n")
    (folder / "sub" / "mine.yaml").write_text("extends: ../base.yaml\ntrain:\n  actor_lr: 0.002\n")
    monkeypatch.chdir(tmp_path)  # neither file is in the working directory
    cfg = load_config(str(folder / "sub" / "mine.yaml"))
    assert cfg.world.n_drones == 2 and cfg.train.actor_lr == 0.002
    (folder / "a.yaml").write_text("extends: ./b.yaml\n")
    (folder / "b.yaml").write_text("extends: presets/a.yaml\n")  # from presets/: missing
    with pytest.raises(ConfigError, match=r"b.yaml': extends: file '.*presets/presets/a.yaml'"):
        load_config("presets/a.yaml")
    (folder / "b.yaml").write_text("extends: a.yaml\n")
    with pytest.raises(ConfigError, match="extends itself"):
        load_config("presets/a.yaml")


def _leaves(tree: dict, prefix: str = "") -> dict:
    """Dotted name -> value of a nested dict."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_leaves(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def test_the_package_defaults_are_the_paper_preset():
    # One set of defaults: Config() (what a preset without extends: starts from, and
    # what `uavmeta config fields` prints) trains what `--preset paper` trains.
    assert _leaves(Config().model_dump(mode="json")) == _leaves(
        load_config("paper").model_dump(mode="json")
    )


def test_config_fields_lists_every_field_with_its_default_and_doc():
    rows = config_fields()
    defaults = _leaves(Config().model_dump(mode="json"))
    # Outside `algo`, every field in declaration order; `algo` lists every algorithm's
    # options, each marked with the algorithms it belongs to, the default's among them.
    own = [r for r in rows if not r.name.startswith("algo.")]
    assert [r.name for r in own] == [n for n in defaults if not n.startswith("algo.")]
    default_algo = Config().algo.name
    vdrl_rows = [r for r in rows if r.name == "algo.name" or r.doc.startswith(f"[{default_algo}]")]
    assert [r.name for r in vdrl_rows] == [n for n in defaults if n.startswith("algo.")]
    algo_rows = [r for r in rows if r.name.startswith("algo.") and r.name != "algo.name"]
    assert {r.doc.split("]")[0] for r in algo_rows} >= {"[vdrl", "[iac", "[qmix"}
    for r in own + vdrl_rows:
        # options that do not apply to the default combination resolve to null
        assert defaults[r.name] in (r.default, None), r.name
        assert r.doc and "\n" not in r.doc, r.name
        # Every default passes back through --set as its JSON text.
        if r.type != "list[int]" and defaults[r.name] is not None:
            load_config("paper", [f"{r.name}={json.dumps(r.default)}"])
    for r in rows:
        assert r.type in ("int", "float", "bool", "str", "list[int]"), (r.name, r.type)


def test_config_fields_states_ranges_and_choices():
    rows = {r.name: r for r in config_fields()}
    assert rows["world.n_drones"].allowed == "1 <= x <= 64"
    assert rows["world.speed"].allowed == "x > 0, finite"
    assert rows["world.altitude_step"].allowed == "x >= 0, finite"
    assert rows["tasks.p_min"].allowed == "0 <= x <= 1"
    assert rows["channel.mu_los_db"].allowed == "finite"
    # beyond +-300 dB the linear power overflows or underflows (a traceback once)
    assert rows["channel.tx_power_dbm"].allowed == "-300.0 <= x <= 300.0"
    assert rows["channel.convention"].allowed == "one of: paper, physical"
    assert rows["algo.shared_network"].type == "bool"
    assert rows["network.actor_hidden"].allowed == "a list, each 1 <= x <= 4096"
    assert rows["world.n_drones"].doc == "N, number of drone base stations."


@pytest.mark.parametrize(
    ("field", "bad"),
    [
        ("world.n_drones", "65"),  # just above "1 <= x <= 64"
        ("world.n_drones", "0"),
        ("world.speed", "0"),  # "x > 0"
        ("tasks.p_min", "1.01"),
        ("channel.mu_los_db", ".inf"),  # "finite"
        ("channel.tx_power_dbm", "301"),
        ("channel.noise_dbm_per_hz", "-301"),
        ("channel.convention", "both"),
    ],
)
def test_the_listed_ranges_are_the_ones_enforced(field, bad):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_config("paper", [f"{field}={bad}"])


def test_resolved_yaml_loads_back_to_the_same_config(tmp_path):
    cfg = load_config("paper_as_written", ["world.n_drones=3", "network.actor_hidden=[8]"])
    p = tmp_path / "resolved.yaml"
    p.write_text(config_to_yaml(cfg))
    assert load_config(str(p)) == cfg
    assert config_to_yaml(cfg).startswith("world:\n  n_drones: 3\n")


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        (b"world: [1, 2\n", "not valid YAML"),
        (b"world:\n  n_drones: 2\n   speed: 3\n", "not valid YAML"),
        (b"\xff\xfe\x00binary", "not a text file"),
        (b"world: {1: 2}\n", "keys must be names"),
        (b"world: 3\n", "world=3"),
    ],
)
def test_malformed_preset_files_give_one_line(tmp_path, content, needle):
    p = tmp_path / "bad.yaml"
    p.write_bytes(content)
    with pytest.raises(ConfigError) as err:
        load_config(str(p))
    msg = str(err.value)
    assert needle in msg and "\n" not in msg, msg


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("extends: paper\nworld:\n  n_drones: 2\nworld:\n  n_drones: 3\n", "'world' on line 4"),
        ("extends: paper\nextends: minimal\n", "'extends' on line 2 (first on line 1)"),
        ("world:\n  n_drones: 2\n  n_drones: 4\n", "'n_drones' on line 3 (first on line 2)"),
        ("world: {n_drones: 2, n_drones: 4}\n", "duplicate key 'n_drones' on line 1"),
    ],
)
def test_a_key_given_twice_in_a_preset_file_is_refused(tmp_path, content, needle):
    # PyYAML keeps the last of two equal keys; the first would be lost without a word.
    p = tmp_path / "twice.yaml"
    p.write_text(content)
    with pytest.raises(ConfigError) as err:
        load_config(str(p))
    msg = str(err.value)
    assert "duplicate key" in msg and needle in msg, msg
    assert "\n" not in msg and str(p) in msg


def test_yaml_merge_keys_may_still_be_overridden(tmp_path):
    p = tmp_path / "merge.yaml"
    p.write_text("base: &b {n_drones: 2, n_clusters: 4}\nworld:\n  <<: *b\n  n_drones: 3\n")
    tree = read_config_tree(p)
    assert tree["world"] == {"n_drones": 3, "n_clusters": 4}


def test_preset_that_is_a_directory_is_refused(tmp_path):
    d = tmp_path / "dir.yaml"
    d.mkdir()
    with pytest.raises(ConfigError, match="is a directory"):
        load_config(str(d))


# ------------------------------------------------------------------ algorithm options


def test_paper_presets_hold_the_default_vdrl_and_the_paper_as_written():
    paper = load_config("paper").algo
    assert paper == VdrlConfig() == algo_defaults("vdrl")
    assert (paper.credit, paper.gamma, paper.lam, paper.actor_advantage) == (
        "wall_time",
        1.0,
        0.95,
        None,  # an option of step credit only
    )
    written = load_config("paper_as_written").algo
    assert (written.credit, written.lam, written.actor_advantage) == ("step", None, "individual")
    assert "paper_time_credit" not in list_presets()
    assert Config().algo == paper  # no preset: the same defaults


@pytest.mark.parametrize("name", ["iac", "qmix", "ippo", "mappo"])
def test_each_learners_preset_is_paper_at_its_pick_of_the_step_size_sweep(name):
    import json
    from pathlib import Path

    sweep = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "lr_sweep.json"
    best = json.loads(sweep.read_text())["best"][name]
    own = load_config(f"paper_{name}")
    assert own.algo == algo_defaults(name)
    assert (own.train.actor_lr, own.train.critic_lr) == (best["actor_lr"], best["critic_lr"])
    steps = f"train.actor_lr={best['actor_lr']!r}", f"train.critic_lr={best['critic_lr']!r}"
    assert own == load_config("paper", [f"algo.name={name}", *steps])  # nothing else differs
    from uavmeta.reproduce.studies import learner_overrides

    assert own == load_config("paper", learner_overrides(name))  # what reproduce trains


@pytest.mark.parametrize("name", list(ALGO_CONFIGS))
def test_algo_name_selects_that_algorithms_defaults(name):
    cfg = load_config("paper", [f"algo.name={name}"])
    assert cfg.algo == algo_defaults(name) and cfg.algo.name == name


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["algo.credit=step"],
        ["algo.credit=step", "algo.actor_advantage=team_share"],
        ["algo.name=iac", "algo.estimator=gae", "algo.shared_network=false"],
        ["algo.name=qmix", "algo.gamma=0.9"],
        ["algo.name=greedy"],
    ],
)
def test_resolved_algo_section_loads_back_equal(overrides):
    cfg = load_config("paper", overrides)
    assert config_from_dict(cfg.model_dump(mode="json")) == cfg


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            ["algo.credit=step", "algo.lam=0.5"],
            "algo.lam: 0.5 has no effect with credit='step' (only with credit='wall_time'); "
            "remove it",
        ),
        (
            ["algo.actor_advantage=team_share"],
            "algo.actor_advantage: 'team_share' has no effect with credit='wall_time' "
            "(only with credit='step'); remove it",
        ),
        (
            ["algo.name=iac", "algo.lam=0.9"],
            "algo.lam: 0.9 has no effect with estimator='td' (only with estimator='gae'); "
            "remove it",
        ),
        (
            ["algo.name=iac", "algo.credit=step"],
            "algo.credit: an option of vdrl, not of iac "
            "(iac's options: shared_network, estimator, gamma, lam)",
        ),
        (
            ["algo.name=random", "algo.gamma=0.9"],
            "algo.gamma: an option of vdrl, iac, qmix, ippo, mappo, not of random "
            "(random's options: none)",
        ),
        (
            ["algo.name=qmix", "algo.lam=0.9"],
            "algo.lam: an option of vdrl, iac, ippo, mappo, not of qmix (qmix's options: gamma)",
        ),
        (
            ["algo.name=ppo2"],
            "algo.name: 'ppo2' is not an algorithm; allowed: "
            "vdrl, iac, qmix, ippo, mappo, random, greedy, stay_home",
        ),
        (["algo.lam=null"], "algo.lam: needs a value with credit='wall_time'"),
        (["algo.gamma=1.5"], "algo.gamma=1.5: Input should be less than or equal to 1"),
        (["algo.credit=time"], "algo.credit='time': Input should be 'wall_time' or 'step'"),
        (["algo.zzz=1"], "algo.zzz: unknown field (vdrl's options: credit, gamma, lam, "),
        (["train.team_credit=time"], "train.team_credit: unknown field"),
        (["network.step_feature=true"], "network.step_feature: unknown field"),
    ],
)
def test_options_without_effect_are_refused_by_name(overrides, message):
    with pytest.raises(ConfigError) as err:
        load_config("paper", overrides)
    msg = str(err.value)
    assert msg.startswith(message), msg
    assert "\n" not in msg


def test_options_without_effect_are_refused_in_python_too():
    with pytest.raises(pydantic.ValidationError, match="lam"):
        VdrlConfig(credit="step", lam=0.5)
    assert VdrlConfig(credit="step").lam is None  # not applicable: null, not a default


def test_a_preset_of_another_algorithm_refuses_vdrl_options(tmp_path):
    p = tmp_path / "iac.yaml"
    p.write_text("extends: paper_as_written\nalgo:\n  name: iac\n")
    # named with the preset that set the option (paper_as_written sets credit: step)
    match = r"^preset 'paper_as_written': algo\.credit: an option of vdrl, not of iac"
    with pytest.raises(ConfigError, match=match):
        load_config(str(p))


def test_a_config_file_that_is_damaged_is_named_with_its_problem(tmp_path):
    from uavmeta.config import ConfigError, config_from_file, config_to_yaml, read_config_tree

    path = tmp_path / "config.yaml"
    cfg = load_config("paper")
    path.write_text(config_to_yaml(cfg))
    assert config_from_file(path) == cfg
    for text, problem in (
        ("world: [", "not valid YAML"),
        ("- 1\n- 2\n", "expected a mapping of sections"),
        ("world:\n  n_drones: 0\n", "world.n_drones"),
    ):
        path.write_text(text)
        with pytest.raises(ConfigError, match=f"config.yaml': .*{problem}"):
            config_from_file(path)
    path.write_text("")
    assert read_config_tree(path) == {}
    with pytest.raises(ConfigError, match="no such file"):
        read_config_tree(tmp_path / "none.yaml")


@pytest.mark.parametrize(
    "override",
    ["world.n_drones=yes", "world.max_steps=on", "train.actor_lr=true", "algo.lam=false",
     "network.actor_hidden=[true,64]"],
)  # fmt: skip
def test_a_boolean_is_refused_where_a_number_is_expected(override):
    from uavmeta.config import ConfigError

    field = override.split("=")[0]
    with pytest.raises(ConfigError, match=rf"{field}: expected a number, got the boolean"):
        load_config("paper", [override])


def test_booleans_stay_valid_for_boolean_fields():
    assert load_config("paper", ["meta.first_order=true"]).meta.first_order is True


@pytest.mark.parametrize(
    "override", ["meta.first_order=1", "meta.first_order=0", "meta.first_order=x"]
)
def test_a_number_or_word_is_refused_where_a_boolean_is_expected(override):
    # the mirror of the rule above: pydantic would take 1 for true and 0 for false
    from uavmeta.config import ConfigError

    with pytest.raises(ConfigError, match=r"meta.first_order: expected true or false, got"):
        load_config("paper", [override])


def test_one_string_of_overrides_is_one_override_and_other_types_are_named():
    from uavmeta.config import as_overrides

    assert load_config("paper", "world.n_drones=3").world.n_drones == 3
    assert as_overrides(("a.b=1", "c.d=2")) == ("a.b=1", "c.d=2")
    with pytest.raises(TypeError, match="overrides: expected a list of 'section.field=value'"):
        load_config("paper", 3)
    with pytest.raises(TypeError, match="overrides: expected a list"):
        load_config("paper", ["world.n_drones=3", None])


def test_an_empty_preset_file_is_refused_not_read_as_the_defaults(tmp_path):
    empty = tmp_path / "mine.yaml"
    empty.write_text("# to do\n")
    with pytest.raises(ConfigError, match="mine.yaml': empty; a preset names what it changes"):
        load_config(str(empty))


def test_an_installed_package_reads_its_own_presets_only(tmp_path, monkeypatch):
    # In a wheel the presets are inside the package; a configs/ folder that happens to
    # lie beside it (three levels up) must not add presets.
    import uavmeta.config as config_module

    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "mine.yaml").write_text("world: {}\n")
    monkeypatch.setattr(config_module.resources, "files", lambda _: tmp_path)
    assert config_module._preset_dirs() == [tmp_path / "configs"]
    assert config_module.list_presets() == ["mine"]


def test_yaml_floats_without_a_dot_are_floats_in_every_file_we_read():
    # PyYAML (YAML 1.1) reads 1e-3 as the string '1e-3'; a grid axis of step sizes
    # written so would mix strings and floats. Quoted text stays text.
    from uavmeta.config import load_yaml_unique

    doc = load_yaml_unique("lr: [1e-3, 3.0e-3, 1e+30, 1E5, -2e-1, 0.01, 10, '1e3', 1e]\n")
    assert doc["lr"] == [1e-3, 3e-3, 1e30, 1e5, -0.2, 0.01, 10, "1e3", "1e"]
    assert [type(v) for v in doc["lr"][:5]] == [float] * 5


def test_a_refused_value_names_the_preset_file_that_set_it(tmp_path):
    # In a chain of extends: files the user must not have to grep for the bad value.
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "child.yaml").write_text("extends: paper\nworld:\n  n_drones: 70\n")
    (tmp_path / "big.yaml").write_text("extends: sub/child.yaml\nworld:\n  n_clusters: 4\n")
    (tmp_path / "typo.yaml").write_text("extends: big.yaml\nworld:\n  n_drone: 3\n")
    child = str(tmp_path / "sub" / "child.yaml")
    with pytest.raises(ConfigError) as err:
        load_config(str(tmp_path / "big.yaml"))
    assert str(err.value) == (
        f"preset {child!r}: world.n_drones=70: Input should be less than or equal to 64"
    )
    with pytest.raises(ConfigError, match=r"^preset '.*typo.yaml': world.n_drone: unknown"):
        load_config(str(tmp_path / "typo.yaml"), ["world.n_drones=3"])
    # a value an override set is the override's: no file named
    with pytest.raises(ConfigError, match=r"^world.n_drones=80: Input should be less"):
        load_config(str(tmp_path / "big.yaml"), ["world.n_drones=80"])
    # a mapping where the preset it extends has a number was blamed on that preset
    # ("preset 'paper': world.n_drones={'a': 1}", trial 41)
    (tmp_path / "map.yaml").write_text("extends: paper\nworld:\n  n_drones: {a: 1}\n")
    with pytest.raises(ConfigError) as err:
        load_config(str(tmp_path / "map.yaml"))
    assert str(err.value).startswith(f"preset {str(tmp_path / 'map.yaml')!r}: world.n_drones=")


def test_an_unknown_or_self_nested_section_is_named_with_the_preset_that_has_it(tmp_path):
    (tmp_path / "unknown.yaml").write_text("foo:\n  bar: 1\n")
    (tmp_path / "nested.yaml").write_text("world:\n  world:\n    n_drones: 3\n")
    (tmp_path / "child.yaml").write_text("extends: unknown.yaml\nworld:\n  n_drones: 2\n")
    for name, says in [
        ("unknown", "foo: unknown section"),
        ("nested", "world.world: unknown field"),
        ("child", "foo: unknown section"),  # down the chain: the file that has it
    ]:
        origin = "nested" if name == "nested" else "unknown"
        path = str(tmp_path / f"{origin}.yaml")
        with pytest.raises(ConfigError, match=rf"^preset {re.escape(repr(path))}: {says}"):
            load_config(str(tmp_path / f"{name}.yaml"))


def test_load_config_takes_a_path_object_and_names_a_preset_of_another_type():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "configs" / "paper.yaml"
    assert load_config(path) == load_config(str(path))
    with pytest.raises(
        ConfigError, match="preset: expected a preset name or a YAML path, got int 5"
    ):
        load_config(5)


@pytest.mark.parametrize(
    "override",
    [
        "world.mission_time=1e39",
        "world.speed=5e-324",
        "tasks.bits_max=1e39",
        "train.actor_lr=1e-40",
    ],
)
def test_a_value_float32_cannot_hold_is_refused_by_name(override):
    # Finite in float64, but inf or 0 in the simulator's float32: G 0 without a word.
    field, value = override.split("=")
    with pytest.raises(ConfigError, match=rf"^{field}: {re.escape(repr(float(value)))} is outside"):
        load_config("paper", [override])
    assert load_config("paper", ["world.area_radius=1e30"]).world.area_radius == 1e30
