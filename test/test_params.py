"""ParamSpec (no ROS) and declare_all on a real in-process rclpy node."""

from __future__ import annotations

import math

import pytest

from saccade_ros.params_spec import ParamError, ParamSpec, defaults, resolve

RATE = ParamSpec("rate", 15.0, "Hz, frame rate", range=(0.1, 240.0))
DEPTH = ParamSpec("depth", 1, "queue depth", range=(1, None))
MODE = ParamSpec("mode", "reliable", "QoS", choices=("reliable", "best_effort"))
IDS = ParamSpec("ids", [], "CPU ids", type="int[]")
NAMES = ParamSpec("names", ["person"], "class names")
FLAG = ParamSpec("flag", True, "a switch")
GAIN = ParamSpec("gain", 0.5, "a dynamic gain", range=(0.0, 1.0), read_only=False)
SPECS = (RATE, DEPTH, MODE, IDS, NAMES, FLAG, GAIN)


@pytest.mark.parametrize(
    ("spec", "given", "expected"),
    [
        (RATE, 30, 30.0),  # an int for a double: converted
        (RATE, 0.1, 0.1),
        (DEPTH, 7, 7),
        (MODE, "best_effort", "best_effort"),
        (IDS, (3, 1), [3, 1]),
        (NAMES, [], []),
        (FLAG, False, False),
    ],
)
def test_check_accepts_and_converts(spec, given, expected):
    value = spec.check(given)
    assert value == expected and type(value) is type(expected)


@pytest.mark.parametrize(
    ("spec", "given", "words"),
    [
        (RATE, "fast", "parameter rate = 'fast' is a string: allowed is a double in [0.1, 240]"),
        (RATE, True, "parameter rate = true is a bool"),
        (RATE, 500.0, "parameter rate = 500.0 is out of range: allowed is a double in [0.1, 240]"),
        (RATE, math.inf, "is not finite"),
        (DEPTH, 1.0, "parameter depth = 1.0 is a double: allowed is an int >= 1"),
        (DEPTH, 0, "parameter depth = 0 is out of range"),
        (MODE, "sometimes", "allowed is a string, one of reliable, best_effort"),
        (IDS, [1.5], "parameter ids = [1.5] is a list of doubles"),
        (IDS, 3, "allowed is a list of ints"),
        (FLAG, 1, "parameter flag = 1 is an int: allowed is a bool (default true)"),
    ],
)
def test_check_refuses_naming_parameter_value_and_what_is_allowed(spec, given, words):
    with pytest.raises(ParamError) as err:
        spec.check(given)
    assert words in str(err.value)


def test_spec_type_comes_from_the_default():
    assert [s.type for s in SPECS] == [
        "double", "int", "string", "int[]", "string[]", "bool", "double",
    ]  # fmt: skip
    assert NAMES.default == ("person",)  # frozen: arrays are kept as tuples
    assert defaults(SPECS)["names"] == ["person"]


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(default=[]),  # an empty list needs type=
        dict(default=1, range=(2, 3)),  # the default outside its range
        dict(default=1, choices=("a",)),  # choices on an int
        dict(default="a", range=(0, 1)),  # a range on a string
        dict(default=1, type="double"),  # an int default for a double
    ],
)
def test_inconsistent_specs_are_refused(kwargs):
    with pytest.raises(ValueError, match="parameter spec x"):
        ParamSpec("x", description="", **kwargs)


def test_resolve_fills_defaults_and_refuses_unknown_names():
    values = resolve(SPECS, {"rate": 5})
    assert values["rate"] == 5.0 and values["ids"] == [] and values["mode"] == "reliable"
    with pytest.raises(ParamError, match=r"unknown parameters \['speed'\]"):
        resolve(SPECS, {"speed": 1.0})


# -- declare_all on a node -----------------------------------------------------------------


@pytest.fixture
def make_node(domain_id):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.node import Node

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    nodes = []

    def make(**overrides):
        from rclpy.parameter import Parameter

        params = [Parameter(k, value=v) for k, v in overrides.items()]
        nodes.append(Node("params_test", context=ctx, parameter_overrides=params))
        return nodes[-1]

    yield make
    for n in nodes:
        n.destroy_node()
    rclpy.try_shutdown(context=ctx)


def test_declare_all_returns_checked_values_and_declares_the_double(make_node):
    from saccade_ros.ros.params import declare_all

    node = make_node(rate=30, ids=[2, 0], names=["car", "bus"])
    values = declare_all(node, SPECS)
    assert values == {
        "rate": 30.0, "depth": 1, "mode": "reliable", "ids": [2, 0], "names": ["car", "bus"],
        "flag": True, "gain": 0.5,
    }  # fmt: skip
    assert type(values["rate"]) is float
    param = node.get_parameter("rate")  # declared as the double, not the int given
    assert param.type_.name == "DOUBLE" and param.value == 30.0
    assert list(node.get_parameter("ids").value) == [2, 0]
    assert node.get_parameter("ids").type_.name == "INTEGER_ARRAY"


def test_empty_array_default_is_declared_with_its_type(make_node):
    from saccade_ros.ros.params import declare_all

    node = make_node()
    assert declare_all(node, (IDS,)) == {"ids": []}
    assert node.describe_parameter("ids").type == 7  # PARAMETER_INTEGER_ARRAY


@pytest.mark.parametrize(
    ("override", "words"),
    [
        (dict(depth=1.5), "parameter depth = 1.5 is a double: allowed is an int >= 1"),
        (dict(rate=500.0), "parameter rate = 500.0 is out of range"),
        (dict(rate=1000), "parameter rate = 1000 is out of range"),  # converted, then checked
        (dict(depth=0), "parameter depth = 0 is out of range"),
        (dict(mode="sometimes"), "one of reliable, best_effort"),
        (dict(flag="yes"), "parameter flag = 'yes' is a string: allowed is a bool"),
    ],
)
def test_declare_all_refuses_with_one_clear_error(make_node, override, words):
    from saccade_ros.ros.params import declare_all

    node = make_node(**override)
    with pytest.raises(ParamError) as err:
        declare_all(node, SPECS)
    text = str(err.value)
    assert words in text, text
    name = next(iter(override))
    assert "set it under /**/params_test: ros__parameters:" in text, text
    assert f"-p {name}:=VALUE" in text, text


def test_descriptors_carry_ranges_choices_and_read_only(make_node):
    from saccade_ros.ros.params import declare_all

    node = make_node()
    declare_all(node, SPECS)
    rate, depth, mode, gain = (
        node.describe_parameter(n) for n in ("rate", "depth", "mode", "gain")
    )
    assert rate.read_only and rate.description == "Hz, frame rate"
    r = rate.floating_point_range[0]
    assert (r.from_value, r.to_value) == (0.1, 240.0)
    assert not depth.integer_range and depth.additional_constraints == "an int >= 1"
    assert mode.additional_constraints == "a string, one of reliable, best_effort"
    assert not gain.read_only
    g = gain.floating_point_range[0]
    assert (g.from_value, g.to_value) == (0.0, 1.0)
    # a dynamic parameter: ROS itself enforces the declared range on a later set
    assert not node.set_parameters([_param("gain", 2.0)])[0].successful
    assert node.set_parameters([_param("gain", 0.25)])[0].successful
    assert not node.set_parameters([_param("rate", 20.0)])[0].successful  # read-only


def test_an_integer_range_reaches_the_descriptor(make_node):
    from saccade_ros.ros.params import declare_all

    node = make_node()
    declare_all(node, (ParamSpec("k", 3, "blocks", range=(1, 9)),))
    r = node.describe_parameter("k").integer_range[0]
    assert (r.from_value, r.to_value) == (1, 9)


def _param(name, value):
    from rclpy.parameter import Parameter

    return Parameter(name, value=value)


# -- add_live_update: dynamic parameters on a running node ---------------------------------

LIMIT = ParamSpec("limit", 0.8, "gain may not exceed it", range=(0.0, 1.0), read_only=False)
LABEL = ParamSpec("label", "a", "a dynamic choice", choices=("a", "b"), read_only=False)
TARGETS = ParamSpec("targets", [0], "dynamic class ids", read_only=False)
LIVE = (RATE, GAIN, LIMIT, LABEL, TARGETS)


@pytest.fixture
def live_node(make_node):
    """A node with LIVE declared and add_live_update; ``state`` is what its apply swapped in,
    ``calls`` every apply call."""
    from saccade_ros.ros.params import add_live_update, declare_all

    node = make_node()
    state = declare_all(node, LIVE)
    calls = []

    def apply(changes):
        calls.append(changes)
        new = {**state, **changes}
        if new["gain"] > new["limit"]:  # a cross-check, as a core config makes it
            raise ValueError(f"gain ({new['gain']}) must not exceed limit ({new['limit']})")
        return lambda: state.update(new)

    add_live_update(node, LIVE, apply)
    return node, state, calls


def _set(node, *params):
    return node.set_parameters_atomically([_param(n, v) for n, v in params])


def test_a_dynamic_parameter_takes_effect_and_an_int_is_taken_for_a_double(live_node):
    node, state, calls = live_node
    assert _set(node, ("gain", 0.25)).successful
    assert state["gain"] == 0.25 and calls == [{"gain": 0.25}]
    assert _set(node, ("gain", 0)).successful  # `ros2 param set ... gain 0`
    assert calls[-1] == {"gain": 0.0} and type(calls[-1]["gain"]) is float
    param = node.get_parameter("gain")
    assert param.type_.name == "DOUBLE" and param.value == 0.0 and state["gain"] == 0.0
    assert _set(node, ("label", "b"), ("gain", 0.5)).successful  # several at once
    assert state["label"] == "b" and state["gain"] == 0.5
    assert _set(node, ("targets", [2, 3])).successful and state["targets"] == [2, 3]


@pytest.mark.parametrize(
    ("name", "value", "words"),
    [
        ("gain", 2.0, "parameter gain = 2.0 is out of range: allowed is a double in [0, 1]"),
        ("gain", -1, "parameter gain = -1 is out of range"),  # converted, then checked
        ("gain", "high", "parameter gain = 'high' is a string: allowed is a double in [0, 1]"),
        ("gain", True, "parameter gain = true is a bool"),
        ("label", "c", "parameter label = 'c' is not one of the choices: allowed is a string, one"
         " of a, b"),
        ("targets", ["a"], "parameter targets = ['a'] is a list of strings: allowed is a list"
         " of ints"),
        ("rate", 20.0, "read-only parameter: rate"),  # rclpy's own refusal
    ],
)  # fmt: skip
def test_a_refused_value_names_the_parameter_and_what_is_allowed_and_changes_nothing(
    live_node, name, value, words
):
    node, state, calls = live_node
    names = ("rate", "gain", "limit", "label", "targets")
    before = {n: _plain(node.get_parameter(n).value) for n in names}
    result = _set(node, (name, value), ("limit", 0.9))  # with a valid one: refused as a whole
    assert not result.successful and words in result.reason, result.reason
    assert {n: _plain(node.get_parameter(n).value) for n in names} == before
    assert calls == [] and state["limit"] == 0.8


def test_the_cores_cross_check_refuses_a_set_and_changes_nothing(live_node):
    node, state, _ = live_node
    result = _set(node, ("gain", 0.9))  # above limit 0.8
    assert not result.successful
    assert result.reason == (
        "gain = 0.9 refused: gain (0.9) must not exceed limit (0.8); nothing was changed"
    )
    assert node.get_parameter("gain").value == 0.5 and state["gain"] == 0.5
    assert _set(node, ("limit", 1.0), ("gain", 0.9)).successful  # together they are fine
    assert state["gain"] == 0.9 and state["limit"] == 1.0
    # the service-style call: one set per parameter, each checked against the last
    results = node.set_parameters([_param("limit", 0.95), _param("gain", 1.0)])
    assert [r.successful for r in results] == [True, False]
    assert state["limit"] == 0.95 and state["gain"] == 0.9


def test_parameters_declared_later_are_not_touched(live_node):
    node, _, calls = live_node
    node.declare_parameter("other", 3)
    assert node.set_parameters([_param("other", 4)])[0].successful
    assert node.get_parameter("other").value == 4 and calls == []


def _plain(value):
    return list(value) if hasattr(value, "tolist") or isinstance(value, list | tuple) else value
