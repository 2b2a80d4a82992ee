"""Instance files (docs/model.md section 7): round trips and every refusal, each naming its key."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from uavmeta.config import load_config
from uavmeta.scenario.instance import (
    Instance,
    InstanceError,
    generate_instance,
    instance_to_dict,
    load_instance,
    parse_instance,
    save_instance,
)

SMALL = ("world.n_drones=2", "world.n_clusters=3", "world.users_per_cluster=2")


def _good() -> dict:
    return {
        "T": 1200.0,
        "K": 4,
        "V": 30.0,
        "d_r": 300.0,
        "origin": [0.0, 0.0],
        "clusters": [[1000.0, 0.0], [0.0, -2000.0]],
        "altitudes": [200.0, 220.0],
        "users": [
            {
                "cluster": 0,
                "xy": [1100.0, 50.0],
                "active": True,
                "t": 812.5,
                "b": 1.2e9,
                "rate": [2.0e7, 1.9e7],
            },
            {
                "cluster": 1,
                "xy": [0.0, -2100.0],
                "active": False,
                "t": 1300.0,
                "b": 3e8,
                "rate": [1.5e7, 1.4e7],
            },
        ],
        "plans": [[0, 1], []],
    }


def _assert_same(a: Instance, b: Instance):
    for f in ("mission_time", "max_steps", "speed", "service_radius", "plans"):
        assert getattr(a, f) == getattr(b, f), f
    for f in (
        "origin",
        "clusters",
        "altitudes",
        "user_cluster",
        "user_xy",
        "active",
        "request_time",
        "bits",
        "rate",
    ):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


def test_parse_good_document():
    inst = parse_instance(_good())
    assert (inst.n_clusters, inst.n_drones, inst.n_users) == (2, 2, 2)
    assert inst.max_steps == 4 and isinstance(inst.max_steps, int)
    assert inst.plans == ((0, 1), ())
    assert inst.rate.shape == (2, 2) and inst.rate.dtype == np.float64
    assert inst.active.tolist() == [True, False]
    assert inst.request_time[1] == 1300.0  # a request after T is valid input


def test_round_trip_through_a_file(tmp_path):
    inst = generate_instance(load_config("paper", SMALL), seed=3).with_plans([[0, 2, 1], []])
    path = tmp_path / "w.json"
    save_instance(inst, path)
    back = load_instance(path)
    _assert_same(inst, back)
    # The file is plain JSON of docs/model.md section 7, and dict -> parse is the identity too.
    doc = json.loads(path.read_text())
    assert set(doc) == {"T", "K", "V", "d_r", "origin", "clusters", "altitudes", "users", "plans"}
    _assert_same(parse_instance(instance_to_dict(back)), inst)
    assert not list(tmp_path.glob(".*.tmp"))  # the atomic write left no temporary


def test_round_trip_without_plans(tmp_path):
    inst = generate_instance(load_config("paper", SMALL), seed=4)
    save_instance(inst, tmp_path / "w.json")
    assert "plans" not in json.loads((tmp_path / "w.json").read_text())
    assert load_instance(tmp_path / "w.json").plans is None


def test_generate_instance_is_reproducible_by_seed():
    cfg = load_config("paper", SMALL)
    _assert_same(generate_instance(cfg, 7), generate_instance(cfg, 7))
    a, b = generate_instance(cfg, 7), generate_instance(cfg, 8)
    assert not np.array_equal(a.clusters, b.clusters)


def _edit(path, value):
    """A copy of the good document with the item at `path` (keys/indices) set or deleted."""
    doc = copy.deepcopy(_good())
    node = doc
    for k in path[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


_DELETE = object()

REFUSALS = [
    # (where, new value, key the message must start with)
    (("T",), _DELETE, "T"),
    (("K",), _DELETE, "K"),
    (("V",), _DELETE, "V"),
    (("d_r",), _DELETE, "d_r"),
    (("origin",), _DELETE, "origin"),  # docs/model.md section 7.1: only `plans` is optional
    (("clusters",), _DELETE, "clusters"),
    (("altitudes",), _DELETE, "altitudes"),
    (("users",), _DELETE, "users"),
    (("users", 0, "rate"), _DELETE, "users[0].rate"),
    (("users", 1, "t"), _DELETE, "users[1].t"),
    (("users", 0, "active"), _DELETE, "users[0].active"),
    (("users", 0, "xy"), _DELETE, "users[0].xy"),
    (("users", 0, "cluster"), _DELETE, "users[0].cluster"),
    (("users", 0, "b"), _DELETE, "users[0].b"),
    # wrong types
    (("T",), "1200", "T"),
    (("V",), True, "V"),
    (("clusters",), {"0": [0, 0]}, "clusters"),
    (("users",), "none", "users"),
    (("users", 0), [0, 1], "users[0]"),
    (("users", 0, "active"), 1, "users[0].active"),
    (("users", 0, "cluster"), 0.5, "users[0].cluster"),
    (("altitudes", 1), "high", "altitudes[1]"),
    (("plans",), "all", "plans"),
    (("plans", 0), 3, "plans[0]"),
    (("plans", 0, 0), "0", "plans[0][0]"),
    # keys the format does not have: a typo would otherwise be read as "no plans"
    (("plan",), [[0], [1]], "plan"),
    (("N",), 2, "N"),
    (("users", 0, "bits"), 1e9, "users[0].bits"),
    # a user further from its cluster than d_r = 300 m (docs/model.md section 1.1)
    (("users", 0, "xy"), [1e4, 1e4], "users[0].xy"),
    (("users", 1, "xy"), [0.0, -2301.0], "users[1].xy"),
    # wrong lengths
    (("origin",), [0.0], "origin"),
    (("clusters", 1), [1.0, 2.0, 3.0], "clusters[1]"),
    (("users", 1, "xy"), [1.0], "users[1].xy"),
    (("users", 0, "rate"), [2e7], "users[0].rate"),
    (("users", 0, "rate"), [2e7, 2e7, 2e7], "users[0].rate"),
    (("plans",), [[0]], "plans"),
    (("plans",), [[0], [], [1]], "plans"),
    (("clusters",), [], "clusters"),
    (("altitudes",), [], "altitudes"),
    # out of range
    (("T",), 0.0, "T"),
    (("T",), -5.0, "T"),
    (("V",), 0, "V"),
    (("d_r",), -1.0, "d_r"),
    (("altitudes", 0), 0.0, "altitudes[0]"),
    (("users", 0, "b"), 0.0, "users[0].b"),
    (("users", 0, "t"), -0.5, "users[0].t"),
    (("users", 1, "rate", 1), -1.0, "users[1].rate[1]"),
    (("users", 1, "rate", 0), 0.0, "users[1].rate[0]"),
    (("users", 0, "cluster"), 2, "users[0].cluster"),
    (("users", 0, "cluster"), -1, "users[0].cluster"),
    (("plans", 0, 1), 2, "plans[0][1]"),
    (("plans", 1), [-1], "plans[1][0]"),
    (("plans", 1), [True], "plans[1][0]"),
    # K: an integer in 1..64 (a K of a billion would allocate [N, K] arrays without end)
    (("K",), 2.5, "K"),
    (("K",), 0, "K"),
    (("K",), 65, "K"),
    (("K",), 10**9, "K"),
    (("clusters",), [[0.0, 0.0]] * 257, "clusters"),
    (("altitudes",), [100.0] * 65, "altitudes"),
    (("K",), -3, "K"),
    (("K",), True, "K"),
    (("K",), "8", "K"),
    # non-finite values reaching parse_instance (as decoded floats)
    (("T",), float("nan"), "T"),
    (("V",), float("inf"), "V"),
    (("users", 0, "t"), float("nan"), "users[0].t"),
    (("users", 0, "rate", 0), float("inf"), "users[0].rate[0]"),
    (("clusters", 0), [float("nan"), 0.0], "clusters[0]"),
    (("origin",), [0.0, float("-inf")], "origin"),
]


@pytest.mark.parametrize(
    ("path", "value", "key"),
    REFUSALS,
    ids=[f"{'.'.join(map(str, p))}={'DEL' if v is _DELETE else v!r}" for p, v, _ in REFUSALS],
)
def test_refusal_names_the_key(tmp_path, path, value, key):
    doc = _edit(path, value)
    with pytest.raises(InstanceError) as err:
        parse_instance(doc)
    msg = str(err.value)
    assert msg.startswith(key + ":") and "\n" not in msg, msg
    # The same through a file, when the value is plain JSON (NaN literals: see below).
    try:
        text = json.dumps(doc, allow_nan=False)
    except ValueError:
        return
    f = tmp_path / "bad.json"
    f.write_text(text)
    with pytest.raises(InstanceError) as err:
        load_instance(f)
    assert str(err.value).startswith(key + ":"), str(err.value)


def test_document_that_is_not_an_object():
    with pytest.raises(InstanceError, match="^document:"):
        parse_instance([1, 2])


@pytest.mark.parametrize("text", ['{"T": 1200', "not json at all", "", "{'T': 1}"])
def test_file_that_is_not_json(tmp_path, text):
    f = tmp_path / "bad.json"
    f.write_text(text)
    with pytest.raises(InstanceError, match=r"^file: .* is not JSON"):
        load_instance(f)


def test_missing_file():
    with pytest.raises(InstanceError, match="^file: cannot read"):
        load_instance("/nonexistent/instance.json")


def test_a_key_given_twice_or_an_integer_json_cannot_read_is_refused_in_one_line(tmp_path):
    # json keeps the last of two "T" keys, and raises a plain ValueError for an integer
    # of more than 4300 digits: neither may pass silently or as a traceback.
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(_good()).replace('"T": 1200.0', '"T": 1200.0, "T": 900.0'))
    with pytest.raises(InstanceError, match=r"^file: .*: key 'T' given twice"):
        load_instance(f)
    f.write_text(json.dumps(_good()).replace('"T": 1200.0', '"T": ' + "9" * 5000))
    with pytest.raises(InstanceError, match=r"^file: .* is not an instance \(Exceeds the limit"):
        load_instance(f)


def test_huge_number_in_file_is_refused_by_key(tmp_path):
    # 1e400 decodes to float('inf') in Python's json.
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(_good()).replace("812.5", "1e400"))
    with pytest.raises(InstanceError, match=r"^users\[0\]\.t: must be finite"):
        load_instance(f)


@pytest.mark.parametrize(
    ("old", "token", "key"),
    [
        ('"T": 1200.0', '"T": NaN', "T"),
        ('"V": 30.0', '"V": Infinity', "V"),
        ('"t": 812.5', '"t": -Infinity', "users[0].t"),
        ('"rate": [2.0e7', '"rate": [NaN', "users[0].rate[0]"),
    ],
)
def test_nan_literal_in_file_names_the_key(tmp_path, old, token, key):
    # docs/model.md section 7.3: a NaN is refused "with a one-line message that names the key".
    text = json.dumps(_good())
    text = text.replace(old.replace("2.0e7", "20000000.0"), token)
    assert token in text
    f = tmp_path / "bad.json"
    f.write_text(text)
    with pytest.raises(InstanceError) as err:
        load_instance(f)
    assert str(err.value).startswith(key + ":"), str(err.value)


def test_integral_floats_are_integers_for_k_and_every_index():
    # JSON has one number type; 4.0 is the integer 4 (documented choice, not a refusal),
    # for K, a user's cluster and a plan's clusters alike.
    assert parse_instance(_edit(("K",), 4.0)).max_steps == 4
    inst = parse_instance(_edit(("users", 1, "cluster"), 1.0))
    assert inst.user_cluster.tolist() == [0, 1]
    inst = parse_instance(_edit(("plans",), [[1.0, 0], [0.0]]))
    assert inst.plans == ((1, 0), (0,)) and all(type(c) is int for p in inst.plans for c in p)


def test_an_unknown_key_is_named_with_the_nearest_known_one():
    with pytest.raises(InstanceError, match=r"^plan: unknown key \(did you mean 'plans'\?\)$"):
        parse_instance(_edit(("plan",), [[0], [1]]))
    with pytest.raises(InstanceError, match=r"^users\[0\]\.zzz: unknown key \(the keys are"):
        parse_instance(_edit(("users", 0, "zzz"), 1))


def test_a_user_on_the_service_radius_is_accepted():
    # cluster 1 is at (0, -2000) and d_r = 300: a user exactly 300 m away lies within it
    assert parse_instance(_edit(("users", 1, "xy"), [0.0, -2300.0])).n_users == 2


def test_empty_plan_list_and_no_users_are_valid():
    inst = parse_instance(_edit(("users",), []))
    assert inst.n_users == 0 and inst.rate.shape == (0, 2)
    doc = _edit(("plans",), None)
    assert parse_instance(doc).plans is None


@pytest.mark.parametrize(
    ("path", "key"),
    [(("T",), "T"), (("users", 0, "b"), "users[0].b"), (("origin",), "origin"), (("K",), "K")],
)
def test_integer_too_large_for_a_float_is_refused_by_key(tmp_path, path, key):
    # JSON integers have no size limit; float(10**400) raises OverflowError.
    huge = 10**400
    doc = _edit(path, [huge, 0.0] if path == ("origin",) else huge)
    f = tmp_path / "big.json"
    f.write_text(json.dumps(doc))
    with pytest.raises(InstanceError) as err:
        load_instance(f)
    assert str(err.value).startswith(key + ":"), str(err.value)


def test_binary_and_deeply_nested_files_are_refused(tmp_path):
    f = tmp_path / "bin.json"
    f.write_bytes(b'{"T": \xff\xfe}')
    with pytest.raises(InstanceError, match=r"^file: .* is not JSON \(not UTF-8 text: byte 6\)"):
        load_instance(f)
    f.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(InstanceError, match="^file: .* nested too deeply"):
        load_instance(f)


def test_saved_instance_has_the_mode_of_the_umask(tmp_path):
    import os
    import stat

    old = os.umask(0o027)
    try:
        save_instance(parse_instance(_good()), tmp_path / "w.json")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "w.json").stat().st_mode) == 0o640


@pytest.mark.parametrize(("area", "radius"), [(1e7, 1.0), (7500.0, 0.0005)])
def test_a_generated_world_reads_back_whatever_its_scale(area, radius):
    # Generated positions are float32: their rounding grows with the coordinates, not
    # with d_r, and must not make the reader see a user beyond d_r.
    cfg = load_config(
        "paper",
        [
            "world.n_drones=2",
            "world.n_clusters=3",
            "world.users_per_cluster=4",
            f"world.area_radius={area}",
            f"world.service_radius={radius}",
        ],
    )
    for seed in range(4):
        doc = instance_to_dict(generate_instance(cfg, seed))
        assert parse_instance(doc).n_users == 12
