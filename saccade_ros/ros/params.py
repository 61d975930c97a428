"""Declare a node's :class:`~saccade_ros.params_spec.ParamSpec` tuple: descriptors, one check.

``declare_all(node, specs)`` is how every node (and, through ``camera_driver``, every camera
driver) declares its parameters. The rules are those of ``saccade_ros.params_spec``; in
short: the type is the default's, an integer is accepted for a double and converted (the
parameter is then declared as that double), doubles must be finite, ranges and choices are
checked, and a value that breaks a rule stops the node with one
:class:`~saccade_ros.params_spec.ParamError` that names the parameter, the value, what is
allowed and where to fix it.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Sequence
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from saccade_ros.params_spec import ParamError, ParamSpec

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
