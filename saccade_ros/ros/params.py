"""Declare a node's :class:`~saccade_ros.params_spec.ParamSpec` tuple: descriptors, one check.

``declare_all(node, specs)`` is how every node (and, through ``camera_driver``, every camera
driver) declares its parameters. The rules are those of ``saccade_ros.params_spec``; in
short: the type is the default's, an integer is accepted for a double and converted (the
parameter is then declared as that double), doubles must be finite, ranges and choices are
checked, and a value that breaks a rule stops the node with one
:class:`~saccade_ros.params_spec.ParamError` that names the parameter, the value, what is
allowed and where to fix it.

``add_live_update(node, specs, apply)`` lets a running node take its dynamic parameters
(``read_only=False``): each value set through the parameter services (``ros2 param set``,
an ``AsyncParameterClient``) is checked by its spec, the node's ``apply`` cross-checks the
set with the core config's own validation, and a refusal is a ``SetParametersResult`` whose
reason names the parameter, the value and what is allowed; nothing changes then.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from saccade_ros.params_spec import ParamError, ParamSpec, show

#: ParamSpec.type -> the ROS parameter type.
ROS_TYPES: dict[str, Parameter.Type] = {
    "bool": Parameter.Type.BOOL,
    "int": Parameter.Type.INTEGER,
    "double": Parameter.Type.DOUBLE,
    "string": Parameter.Type.STRING,
    "bool[]": Parameter.Type.BOOL_ARRAY,
    "int[]": Parameter.Type.INTEGER_ARRAY,
    "double[]": Parameter.Type.DOUBLE_ARRAY,
    "string[]": Parameter.Type.STRING_ARRAY,
}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS descriptor of ``spec``: type, description, read-only, and its range as an
    ``IntegerRange`` / ``FloatingPointRange`` when both ends are bounded (an open-ended range
    and choices go into ``additional_constraints``, as text)."""
    d = ParameterDescriptor(
        type=ROS_TYPES[spec.type].value,
        description=spec.description,
        read_only=spec.read_only,
        additional_constraints=spec.allowed() if spec.constraint() else "",
    )
    bounds = spec.closed_range
    if bounds is not None and spec.type == "int":
        d.integer_range = [IntegerRange(from_value=int(bounds[0]), to_value=int(bounds[1]))]
    elif bounds is not None:
        d.floating_point_range = [FloatingPointRange(from_value=bounds[0], to_value=bounds[1])]
    return d


def params_files(argv: Sequence[str] | None = None) -> list[str]:
    """The ``--params-file`` arguments of this process's command line."""
    args = list(sys.argv if argv is None else argv)
    return [args[i + 1] for i, a in enumerate(args[:-1]) if a == "--params-file"]


def where_to_fix(node_name: str, name: str) -> str:
    """Where a user sets parameter ``name`` of node ``node_name``, naming this process's
    parameter files when it has any."""
    files = " or ".join(params_files()) or "your profile (config/*.yaml, --params FILE)"
    return f"set it under /**/{node_name}: ros__parameters: in {files}, or with -p {name}:=VALUE"


def declare_all(node: Node, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare every spec on ``node`` and return name -> checked value (arrays as lists).

    Raises
    ------
    ParamError
        (a ``ValueError``) for the first value its spec does not allow.
    """
    return {spec.name: _declare(node, spec) for spec in specs}


def _initial(spec: ParamSpec, value: Any) -> Any:
    # rclpy types an empty list as a byte array: declare the type alone (unset = empty)
    return ROS_TYPES[spec.type] if spec.is_array and not list(value) else value


def _declare(node: Node, spec: ParamSpec) -> Any:
    try:
        given = node.declare_parameter(spec.name, _initial(spec, spec.default), descriptor(spec))
        return _checked(node, spec, spec.default if given.value is None else given.value)
    except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
        # rclpy refused the value (its type or range): read what was given, then either say
        # why in our words or, for an integer given for a double, declare the double.
        value = _checked(node, spec, _given_value(node, spec.name))
        try:
            node.declare_parameter(
                spec.name, _initial(spec, value), descriptor(spec), ignore_override=True
            )
        except (InvalidParameterTypeException, InvalidParameterValueException):
            raise ParamError(f"parameter {spec.name}: {exc}") from None
        return value


def _checked(node: Node, spec: ParamSpec, value: Any) -> Any:
    try:
        return spec.check(value)
    except ParamError as exc:
        raise ParamError(f"{exc}; {where_to_fix(node.get_name(), spec.name)}") from None


def _given_value(node: Node, name: str) -> Any:
    """The override of ``name`` (profile or ``-p``) as given, through a dynamically typed
    declaration that is undone at once (rclpy has no public look-up of overrides)."""
    probe = node.declare_parameter(name, None, ParameterDescriptor(dynamic_typing=True))
    value = probe.value
    node.undeclare_parameter(name)
    return value


#: What a node gives :func:`add_live_update`: checked changes (name -> value as the node uses
#: it) -> the function that swaps them in. It raises ``ValueError`` when the core refuses them.
Apply = Callable[[dict[str, Any]], Callable[[], object]]


class LiveUpdate:
    """The parameter callbacks of :func:`add_live_update` (one object per node).

    rclpy runs one set in one thread, in this order:

    1. ``pre_set``: each value of a dynamic parameter is checked by its spec; an integer
       given for a double becomes the double. A refused value is replaced by the current
       one and its reason kept, so that it reaches ``on_set`` (rclpy's own type and range
       checks, which come next, would refuse it with less to say).
    2. rclpy refuses a read-only parameter ("Trying to set a read-only parameter: NAME").
    3. ``on_set``: refuses with the kept reason, or calls ``apply`` with the checked
       changes; its ``ValueError`` refuses the set.
    4. rclpy stores the values; ``post_set`` runs the swap ``apply`` returned and logs the
       changes.

    Calls with parameters that ``pre_set`` did not see (declarations) pass untouched.
    """

    def __init__(self, node: Node, specs: Iterable[ParamSpec], apply: Apply) -> None:
        self.node = node
        self.dynamic = {s.name: s for s in specs if not s.read_only}
        self.apply = apply
        self._call = threading.local()  # the set in progress in this thread
        self._swap_lock = threading.Lock()

    def pre_set(self, parameters: list[Parameter]) -> list[Parameter]:
        out, refused = [], []
        for param in parameters:
            spec = self.dynamic.get(param.name)
            if spec is not None:
                try:
                    value = spec.check(param.value)
                except ParamError as exc:
                    current = self.node.get_parameter(param.name)
                    param = Parameter(param.name, current.type_, current.value)
                    refused.append((param, f"{exc}; nothing was changed"))
                else:
                    if param.type_ != ROS_TYPES[spec.type]:  # an int given for a double
                        param = Parameter(param.name, ROS_TYPES[spec.type], value)
            out.append(param)
        self._call.params, self._call.refused, self._call.swap = out, refused, None
        return out

    def _ours(self, parameters: list[Parameter]) -> bool:
        seen = getattr(self._call, "params", ())
        return bool(parameters) and all(any(p is q for q in seen) for p in parameters)

    def on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        if not self._ours(parameters):
            return SetParametersResult(successful=True)
        for param, reason in self._call.refused:
            if any(param is p for p in parameters):
                return SetParametersResult(successful=False, reason=reason)
        changes = {
            p.name: self.dynamic[p.name].check(p.value)
            for p in parameters
            if p.name in self.dynamic
        }
        if not changes:
            return SetParametersResult(successful=True)
        given = ", ".join(f"{name} = {show(v)}" for name, v in changes.items())
        try:
            swap = self.apply(dict(changes))
        except ValueError as exc:  # the core's own validation (cross-checks)
            return SetParametersResult(
                successful=False, reason=f"{given} refused: {exc}; nothing was changed"
            )
        except Exception as exc:  # a bug of the node's apply: refuse, never end the node
            self.node.get_logger().error(f"parameters {given}: {exc!r}")
            return SetParametersResult(
                successful=False, reason=f"{given} failed: {exc!r}; nothing was changed"
            )
        was = {name: self.node.get_parameter(name).value for name in changes}
        self._call.swap, self._call.changes, self._call.was = swap, changes, was
        return SetParametersResult(successful=True)

    def post_set(self, parameters: list[Parameter]) -> None:
        swap = getattr(self._call, "swap", None)
        if swap is None or not self._ours(parameters):
            return
        self._call.swap = None
        changes = ", ".join(
            f"{name} = {show(value)} (was {show(self._call.was[name])})"
            for name, value in self._call.changes.items()
        )
        try:
            with self._swap_lock:
                swap()
        except Exception as exc:  # a bug of the node's swap: say so, never end the node
            self.node.get_logger().error(f"parameters {changes} not applied: {exc!r}")
            return
        self.node.get_logger().info(f"parameters set: {changes}")


def add_live_update(node: Node, specs: Iterable[ParamSpec], apply: Apply) -> LiveUpdate:
    """Make ``node``'s dynamic parameters (``ParamSpec(read_only=False)``) take effect at run
    time: call it at the end of the node's ``__init__``, after ``declare_all``.

    Parameters
    ----------
    node : Node
    specs : iterable of ParamSpec
        The node's specs; the dynamic ones are handled, read-only ones rclpy refuses.
    apply : callable
        ``apply(changes)`` with ``changes`` = name -> checked value (ranges, choices and type
        by the spec, an int given for a double converted) of every dynamic parameter of one
        set: builds the node's new core config from the current one (the core's own
        validation cross-checks, e.g. ``false_alarm_rate < hit_rate``) and raises
        ``ValueError`` when it is refused, or returns the function that swaps it in. That
        runs once rclpy has stored the values, in the thread of the set: for the parameter
        services the node's default callback group, so never during the node's other
        callbacks of that group; a thread of the node's own reads what it swaps once per
        unit of work (the detector's frame).

    Returns
    -------
    LiveUpdate
        Its callbacks, registered on ``node``.

    A refused set changes nothing: its ``SetParametersResult`` says why, naming the
    parameter, the value and what is allowed. Each accepted change is logged at info level.
    """
    live = LiveUpdate(node, specs, apply)
    node.add_pre_set_parameters_callback(live.pre_set)
    node.add_on_set_parameters_callback(live.on_set)
    node.add_post_set_parameters_callback(live.post_set)
    return live
