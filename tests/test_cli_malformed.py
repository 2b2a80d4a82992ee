"""Property-based: malformed instance files, preset files and --set overrides are refused
cleanly by the CLI: exit 2, exactly one ``error:`` line on stderr, no traceback, nothing
on stdout and nothing written.

Each strategy builds inputs that are invalid by construction (a required key removed, a
value out of its range, a broken file), so every example must be refused.
"""

from __future__ import annotations

import json
import math
import string
import tempfile
from pathlib import Path

import jax
import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from uavmeta.cli import app
from uavmeta.config import Config, ConfigError, config_fields, load_config
from uavmeta.scenario.instance import InstanceError, load_instance, parse_instance

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
RUNNER = CliRunner()
# Fields of the sections every config has (the algo.* options depend on algo.name).
FIELDS = {r.name: r for r in config_fields() if not r.name.startswith("algo.")}
SECTIONS = sorted({name.split(".")[0] for name in FIELDS})


def _good_instance() -> dict:
    """A valid instance document: 2 drones, 2 clusters, 2 users, plans."""
    return {
        "T": 1200.0,
        "K": 4,
        "V": 30.0,
        "d_r": 300.0,
        "origin": [0.0, 0.0],
        "clusters": [[1000.0, 0.0], [0.0, -2000.0]],
        "altitudes": [200.0, 220.0],
        "users": [
            {"cluster": 0, "xy": [1100.0, 50.0], "active": True, "t": 812.5, "b": 1.2e9,
             "rate": [2.0e7, 1.9e7]},
            {"cluster": 1, "xy": [0.0, -2100.0], "active": False, "t": 1300.0, "b": 3e8,
             "rate": [1.5e7, 1.4e7]},
        ],
        "plans": [[0, 1], []],
    }  # fmt: skip


def _assert_refused(res, written_before: list[str], folder: Path) -> None:
    """Exit 2, one `error:` line, no traceback, empty stdout, `folder` unchanged."""
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert res.exit_code == 2, (res.exit_code, res.output)
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert "Traceback" not in res.output
    assert res.stdout == ""
    assert sorted(p.name for p in folder.rglob("*")) == written_before


# ----------------------------------------------------------------------- instance files

NOT_A_NUMBER = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=5),
    st.lists(st.integers(), max_size=2),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)
NOT_POSITIVE = st.one_of(
    NOT_A_NUMBER,
    st.floats(max_value=0.0),  # includes -inf; NaN below
    st.integers(max_value=0),
    st.just(math.nan),
    st.just(math.inf),
    st.integers(min_value=10**309, max_value=10**400),  # an int no float can hold
)
NOT_NON_NEGATIVE = st.one_of(
    NOT_A_NUMBER,
    st.floats(max_value=-1e-9),
    st.integers(max_value=-1),
    st.just(math.nan),
    st.just(math.inf),
)
NOT_A_POINT = st.one_of(
    NOT_A_NUMBER.filter(lambda v: not isinstance(v, list)),
    st.lists(st.floats(allow_nan=False, allow_infinity=False), max_size=5).filter(
        lambda v: len(v) != 2
    ),
    st.tuples(st.sampled_from([math.nan, math.inf, -math.inf, "1", None]), st.floats()).map(list),
)
NOT_A_K = st.one_of(
    NOT_A_NUMBER,
    st.integers(max_value=0),
    st.floats().filter(lambda v: not (math.isfinite(v) and v.is_integer() and v >= 1)),
)


def _cluster_index_bad(n_clusters: int):
    return st.one_of(
        st.integers(min_value=n_clusters),
        st.integers(max_value=-1),
        st.floats(),
        st.booleans(),
        st.text(max_size=3),
        st.none(),
    )


@st.composite
def malformed_instance_documents(draw):
    """A valid document with one thing made invalid."""
    doc = _good_instance()
    user = draw(st.integers(0, len(doc["users"]) - 1))
    u = doc["users"][user]
    kind = draw(
        st.sampled_from(
            [
                "drop_top", "drop_user", "positive", "t", "K", "point", "cluster", "active",
                "rate_len", "plans_len", "plan_entry", "empty", "not_object", "user_type",
            ]
        )
    )  # fmt: skip
    if kind == "drop_top":
        del doc[draw(st.sampled_from(["T", "K", "V", "d_r", "origin", "clusters", "altitudes",
                                      "users"]))]  # fmt: skip
    elif kind == "drop_user":
        del u[draw(st.sampled_from(["cluster", "xy", "active", "t", "b", "rate"]))]
    elif kind == "positive":
        slot = draw(st.sampled_from(["T", "V", "d_r", "altitude", "b", "rate"]))
        bad = draw(NOT_POSITIVE)
        if slot == "altitude":
            doc["altitudes"][draw(st.integers(0, 1))] = bad
        elif slot == "b":
            u["b"] = bad
        elif slot == "rate":
            u["rate"][draw(st.integers(0, 1))] = bad
        else:
            doc[slot] = bad
    elif kind == "t":
        u["t"] = draw(NOT_NON_NEGATIVE)
    elif kind == "K":
        doc["K"] = draw(NOT_A_K)
    elif kind == "point":
        where = draw(st.sampled_from(["origin", "cluster", "user"]))
        bad = draw(NOT_A_POINT)
        if where == "origin":
            doc["origin"] = bad
        elif where == "cluster":
            doc["clusters"][draw(st.integers(0, 1))] = bad
        else:
            u["xy"] = bad
    elif kind == "cluster":
        u["cluster"] = draw(_cluster_index_bad(len(doc["clusters"])))
    elif kind == "active":
        u["active"] = draw(NOT_A_NUMBER.filter(lambda v: not isinstance(v, bool)) | st.integers())
    elif kind == "rate_len":
        u["rate"] = draw(st.lists(st.floats(1.0, 1e8), max_size=5).filter(lambda r: len(r) != 2))
    elif kind == "plans_len":
        doc["plans"] = draw(st.lists(st.lists(st.integers(0, 1)), max_size=4).filter(
            lambda p: len(p) != 2))  # fmt: skip
    elif kind == "plan_entry":
        doc["plans"][draw(st.integers(0, 1))] = [draw(_cluster_index_bad(2))]
    elif kind == "empty":
        doc[draw(st.sampled_from(["clusters", "altitudes"]))] = []
    elif kind == "not_object":
        doc = draw(st.one_of(NOT_A_NUMBER.filter(lambda v: not isinstance(v, dict)), st.floats()))
    else:  # user_type
        doc["users"][user] = draw(NOT_A_NUMBER.filter(lambda v: not isinstance(v, dict)))
    return doc


@st.composite
def malformed_instance_files(draw) -> bytes:
    """Bytes of a file `uavmeta simulate` must refuse."""
    kind = draw(st.sampled_from(["document", "document", "document", "truncated", "bytes"]))
    if kind == "document":
        return json.dumps(draw(malformed_instance_documents())).encode()
    if kind == "truncated":  # a prefix of a valid file is never valid JSON
        text = json.dumps(_good_instance())
        return text[: draw(st.integers(0, len(text) - 1))].encode()
    return draw(st.binary(max_size=64))


@SETTINGS
@given(content=malformed_instance_files(), command=st.sampled_from(["simulate", "oracle"]))
def test_malformed_instance_files_are_refused_cleanly(content, command):
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = folder / "world.json"
        path.write_bytes(content)
        args = (
            ["simulate", str(path), "--engine", "reference"]
            if command == "simulate"
            else ["oracle", str(path), "--write-plan", "--time-limit", "1"]
        )
        res = RUNNER.invoke(app, args)
        _assert_refused(res, ["world.json"], folder)
        assert path.read_bytes() == content  # --write-plan wrote nothing


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=4),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=12,
)


@settings(max_examples=60, deadline=None)
@given(doc=JSON_VALUES)
@example(doc={"\n": None})  # a key that is no name is quoted, on one line
def test_any_json_value_is_an_instance_or_an_instance_error(doc):
    # Arbitrary JSON (almost never a valid instance): only InstanceError may escape.
    try:
        parse_instance(doc)
    except InstanceError as err:
        assert "\n" not in str(err)


@settings(max_examples=40, deadline=None)
@given(content=st.binary(max_size=64) | st.text(max_size=64).map(str.encode))
def test_any_file_content_is_an_instance_or_an_instance_error(content):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "w.json"
        path.write_bytes(content)
        try:
            load_instance(path)
        except InstanceError as err:
            assert "\n" not in str(err)


# ----------------------------------------------------------------------- config values

NAME = st.text(alphabet=string.ascii_lowercase + "_", min_size=1, max_size=12)


def _bad_values(field: str):
    """Values (Python, to be dumped as YAML) that `field` refuses."""
    row = FIELDS[field]
    structured = st.one_of(
        st.dictionaries(NAME, st.integers(), min_size=1, max_size=2),
        st.lists(st.lists(st.integers(), min_size=1, max_size=2), min_size=1, max_size=2),
    )
    if row.type == "list[int]":
        return st.one_of(
            st.dictionaries(NAME, st.integers(), min_size=1, max_size=2),
            st.lists(st.integers(max_value=0), min_size=1, max_size=3),
            st.lists(st.integers(min_value=4097), min_size=1, max_size=3),
            st.text(alphabet=string.ascii_letters, min_size=1, max_size=5),
        )
    if row.type == "str":  # a Literal: anything but its choices
        choices = row.allowed.removeprefix("one of: ").split(", ")
        return st.one_of(structured, NAME.filter(lambda v: v not in choices), st.integers())
    if row.type == "bool":
        return st.one_of(structured, st.floats(2.0, 1e6), st.just("maybe"))
    # Words YAML reads as strings (not `yes`, `null`, ...: pydantic takes a bool as 1).
    words = st.text(alphabet=string.ascii_letters, min_size=1, max_size=6).filter(
        lambda v: isinstance(yaml.safe_load(v), str)
    )
    out = [structured, words]
    section, name = field.split(".")
    meta = Config.model_fields[section].annotation.model_fields[name].metadata
    for m in meta:
        if getattr(m, "ge", None) is not None:
            out.append(st.floats(max_value=m.ge, exclude_max=True, allow_nan=False))
        if getattr(m, "gt", None) is not None:
            out.append(st.floats(max_value=m.gt, allow_nan=False))
        if getattr(m, "le", None) is not None:
            out.append(st.floats(min_value=m.le, exclude_min=True, allow_nan=False))
        if getattr(m, "allow_inf_nan", None) is False:
            out.append(st.sampled_from([math.inf, -math.inf, math.nan]))
    if row.type == "int":
        out.append(st.floats(0.1, 0.9).map(lambda v: v + 1.0))  # not an integer
    return st.one_of(out)


@st.composite
def malformed_config_trees(draw) -> dict:
    """A config tree (sections of fields) with one thing made invalid."""
    tree = {"world": {"n_drones": 2}}
    kind = draw(st.sampled_from(["section", "field", "value", "value", "order", "not_a_section"]))
    if kind == "section":
        tree[draw(NAME.filter(lambda v: v not in SECTIONS and v != "extends"))] = {"x": 1}
    elif kind == "field":
        section = draw(st.sampled_from(SECTIONS))
        names = {f.split(".")[1] for f in FIELDS if f.startswith(section + ".")}
        tree.setdefault(section, {})[draw(NAME.filter(lambda v: v not in names))] = 1
    elif kind == "value":
        field = draw(st.sampled_from(sorted(FIELDS)))
        section, name = field.split(".")
        tree.setdefault(section, {})[name] = draw(_bad_values(field))
    elif kind == "order":
        lo = draw(st.floats(0.6, 1.0))
        tree["tasks"] = {"p_min": lo, "p_max": draw(st.floats(0.0, lo, exclude_max=True))}
    else:
        tree[draw(st.sampled_from(SECTIONS))] = draw(st.integers() | NAME | st.lists(st.integers()))
    return tree


BROKEN_YAML = [
    "world: [1, 2\n",
    "world: {n_drones: 2\n",
    'world:\n  n_drones: "2\n',
    "world:\n\tn_drones: 2\n",
    "world:\n  n_drones: 2\n n_clusters: 3\n",
    "world:\n  n_drones: 2\n    - 3\n",
    "- 1\n- 2\n",
    "just a string\n",
    "42\n",
    "extends: nowhere_to_be_found\n",
    "extends: [paper]\n",
    "world: &a\n  n_drones: *a\n",
]


@st.composite
def malformed_preset_files(draw) -> bytes:
    kind = draw(st.sampled_from(["tree", "tree", "broken", "bytes"]))
    if kind == "tree":
        return yaml.safe_dump(draw(malformed_config_trees()), allow_unicode=True).encode()
    if kind == "broken":
        return draw(st.sampled_from(BROKEN_YAML)).encode()
    return b"\xff\xfe" + draw(st.binary(max_size=32))  # not UTF-8


@SETTINGS
@given(content=malformed_preset_files())
def test_malformed_preset_files_are_refused_cleanly(content):
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        preset = folder / "mine.yaml"
        preset.write_bytes(content)
        out = folder / "sub" / "w.json"  # its folder must not even be created
        res = RUNNER.invoke(app, ["instance", "-o", str(out), "--preset", str(preset)])
        _assert_refused(res, ["mine.yaml"], folder)


def _yaml_text(value) -> str:
    """`value` as the YAML flow text a user would type after ``=``."""
    text = yaml.safe_dump(value, default_flow_style=True, allow_unicode=True).strip()
    return text.removesuffix("\n...").removesuffix("...").strip()


@st.composite
def malformed_overrides(draw) -> str:
    """One ``--set`` string that must be refused."""
    kind = draw(st.sampled_from(["no_equals", "empty_part", "unknown", "value", "value", "into"]))
    if kind == "no_equals":
        return draw(st.text(max_size=20).filter(lambda s: "=" not in s))
    if kind == "empty_part":
        key = draw(st.sampled_from(["", ".x", "x.", "world..n_drones", " ", "a..b"]))
        return f"{key}={draw(st.text(max_size=5))}"
    if kind == "unknown":
        first = draw(NAME.filter(lambda v: v not in SECTIONS))
        rest = draw(st.lists(NAME, max_size=2))
        return ".".join([first, *rest]) + "=" + draw(st.text(max_size=8))
    if kind == "into":  # a field treated as a section
        return f"{draw(st.sampled_from(sorted(FIELDS)))}.{draw(NAME)}=1"
    field = draw(st.sampled_from(sorted(FIELDS)))
    return f"{field}={_yaml_text(draw(_bad_values(field)))}"


@SETTINGS
@given(override=malformed_overrides())
def test_malformed_overrides_are_refused_cleanly(override):
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        out = folder / "sub" / "w.json"
        res = RUNNER.invoke(app, ["instance", "-o", str(out), f"--set={override}"])
        _assert_refused(res, [], folder)


@settings(max_examples=60, deadline=None)
@given(content=st.text(max_size=80))
def test_any_preset_text_is_a_config_or_a_config_error(content):
    with tempfile.TemporaryDirectory() as tmp:
        preset = Path(tmp) / "p.yaml"
        preset.write_text(content)
        try:
            load_config(str(preset))
        except ConfigError as err:
            assert "\n" not in str(err)


@settings(max_examples=60, deadline=None)
@given(override=st.text(max_size=40))
@example(override="0\n0=")  # a key with a newline was echoed raw (found by this test)
@example(override="world.n_drones.x\ny=3")
def test_any_override_is_a_config_or_a_config_error(override):
    try:
        load_config("paper", [override])
    except ConfigError as err:
        assert "\n" not in str(err)


SEED_REFUSALS = [
    (["train", "--algo", "random", "--seeds", "2", "--seed-base", str(2**32 - 1)], "--seed-base"),
    (["train", "--algo", "random", "--seed-base", str(2**32)], "--seed-base"),
    (["instance", "-o", "{out}/w.json", "--seed", str(2**32)], "--seed"),
    (["instance", "-o", "{out}/w.json", "--seed", str(2**70)], "--seed"),
    (["info", "--seed", "-1"], "--seed"),
    (["oracle", "--preset", "paper", "--seed", str(2**32)], "--seed"),
    (["meta-train", "--seed", str(2**32)], "--seed"),
]


@pytest.mark.parametrize(
    ("args", "option"), SEED_REFUSALS, ids=[a[0] + a[-1] for a, _ in SEED_REFUSALS]
)
def test_seeds_outside_32_bits_are_refused_not_wrapped(tmp_path, args, option):
    # 2**32 would make the same PRNG key as seed 0 (a silent repeat) or overflow
    args = [a.replace("{out}", str(tmp_path)) for a in args]
    if args[0] in ("train", "meta-train"):
        args += ["--out", str(tmp_path / "run")]
    res = RUNNER.invoke(app, args)
    _assert_refused(res, [], tmp_path)
    assert res.stderr.startswith(f"error: {option}: ") and "2**32-1" in res.stderr


def test_an_evaluation_seed_whose_stream_overflows_32_bits_is_refused(tmp_path):
    # Evaluation seed e uses stream 10**6 + e of the training key, a 32-bit integer.
    from uavmeta.algos.train import evaluation_keys
    from uavmeta.config import EVAL_SEED_LIMIT

    assert EVAL_SEED_LIMIT == 2**32 - 10**6
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "run.json").write_text("{}")
    for seed in (EVAL_SEED_LIMIT, 2**32 - 1, -1):
        res = RUNNER.invoke(app, ["evaluate", str(tmp_path / "run"), "--eval-seed", str(seed)])
        assert res.exit_code == 2 and "Traceback" not in res.output
        assert res.stderr == f"error: --eval-seed: must be in 0..4293967295, got {seed}\n"
    with pytest.raises(ValueError, match="eval_seed: must be in 0..4293967295"):
        evaluation_keys(jax.random.key(0), EVAL_SEED_LIMIT)
    assert evaluation_keys(jax.random.key(0), EVAL_SEED_LIMIT - 1)[0].shape == ()


def test_seed_keys_refuses_seeds_outside_32_bits():
    from uavmeta.algos.train import seed_keys

    assert seed_keys([0, 2**32 - 1]).shape == (2,)
    for bad in ([2**32], [-1], [1.5]):
        with pytest.raises(ValueError, match="seeds: each must be an integer"):
            seed_keys(bad)


def test_adapt_checks_its_oracle_options_before_any_work(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    base = ["adapt", "--init", "random", "--out", str(tmp_path / "run")]
    for extra, said in (
        (["--oracle-cache", str(tmp_path / "notes.txt")], "--oracle-cache"),
        (["--oracle-seconds", "inf"], "--oracle-seconds"),
    ):
        res = RUNNER.invoke(app, [*base, *extra])
        _assert_refused(res, ["notes.txt"], tmp_path)
        assert res.stderr.startswith(f"error: {said}"), res.stderr


def test_a_yaml_key_with_a_newline_is_named_on_one_line(tmp_path):
    preset = tmp_path / "odd.yaml"
    preset.write_text('extends: paper\nworld:\n  "n_dr\\nones": 3\n')
    with pytest.raises(ConfigError) as err:
        load_config(str(preset))
    assert str(err.value) == (  # the file named as for any key (trial 40)
        f"preset {str(preset)!r}: world.'n_dr\\nones': unknown field (did you mean world.n_drones?)"
    )
