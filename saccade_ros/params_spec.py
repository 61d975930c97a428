"""Node and driver parameters as data: one frozen :class:`ParamSpec` per parameter (no ROS).

Every node declares its parameters as a module-level tuple of specs, and every camera driver
its own (``saccade_ros.cameras.registry``); ``saccade_ros.ros.params.declare_all`` declares
them on a node, and ``scripts/gen_param_docs.py`` renders the tables of docs/parameters.md
from the same tuples. The rules, the same for every node and driver:

- The type is the default's: ``bool``, ``int``, ``double`` (a Python float), ``string``, or
  an array of one of them (a list or tuple). An empty-list default names its type
  (``type="int[]"``).
- An integer given for a double is accepted and converted (YAML ``1`` for ``1.0``, as ROS
  users expect); a double for an integer is refused, and a bool is never a number.
- A double must be finite (``.nan`` and ``.inf`` are refused).
- ``range=(lo, hi)`` (inclusive; ``None`` = no bound on that side) limits an int or double,
  ``choices`` a string.
- ``read_only`` (the default) parameters need a restart to change; ``read_only=False`` marks
  one that a running node may take (a dynamic parameter).
"""

from __future__ import annotations

import array
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

#: Python type of a scalar -> ROS parameter type name.
_SCALARS: dict[type, str] = {bool: "bool", int: "int", float: "double", str: "string"}
TYPES = (*_SCALARS.values(), *(f"{t}[]" for t in _SCALARS.values()))
_ARTICLE = {"bool": "a bool", "int": "an int", "double": "a double", "string": "a string"}


class ParamError(ValueError):
    """A parameter value that its spec does not allow; the message names the parameter."""


def _type_of(value: Any) -> str | None:
    """The ROS type name of ``value`` (None when it is not a parameter value)."""
    if isinstance(value, list | tuple | array.array):
        items = {_SCALARS.get(type(v)) for v in value}
        return f"{items.pop()}[]" if len(items) == 1 and None not in items else None
    return _SCALARS.get(type(value))


def _words(type_name: str) -> str:
    """``"a double"``, ``"a list of ints"``."""
    base = type_name.removesuffix("[]")
    return f"a list of {base}s" if type_name.endswith("[]") else _ARTICLE[base]


def show(value: Any) -> str:
    """A value as in a YAML profile: ``1.5``, ``true``, ``'text'``, ``[0, 1]``."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, list | tuple | array.array):
        return "[" + ", ".join(show(v) for v in value) + "]"
    return repr(value)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter of a node or camera driver.

    Attributes
    ----------
    name : str
        As set in a profile (a driver's are declared as ``<driver>.<name>``).
    default : bool, int, float, str or a list/tuple of one of them
        Its type is the parameter's type (kept as a tuple when an array).
    description : str
        Unit first where there is one (``"rad, lowest pan"``), as in the docs table.
    range : (lo, hi), optional
        Inclusive bounds of an int or double; ``None`` leaves that side open.
    choices : tuple of str, optional
        The values a string may take.
    read_only : bool
        True: a change needs a restart. False: a dynamic parameter.
    type : str
        ``""`` = from the default; one of :data:`TYPES` for an empty-list default.
    """

    name: str
    default: Any
    description: str
    range: tuple[float | None, float | None] | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = True
    type: str = ""

    def __post_init__(self) -> None:
        if isinstance(self.default, list | tuple):
            object.__setattr__(self, "default", tuple(self.default))
        object.__setattr__(self, "choices", tuple(self.choices))
        inferred = _type_of(self.default)
        if not self.type:
            if inferred is None:
                raise ValueError(
                    f"parameter spec {self.name}: cannot tell the type of default"
                    f" {self.default!r}; give type= (one of {', '.join(TYPES)})"
                )
            object.__setattr__(self, "type", inferred)
        if self.type not in TYPES:
            raise ValueError(f"parameter spec {self.name}: type must be one of {TYPES}")
        if self.range is not None and self.type not in ("int", "double"):
            raise ValueError(f"parameter spec {self.name}: a range needs an int or double")
        if self.choices and self.type != "string":
            raise ValueError(f"parameter spec {self.name}: choices need a string")
        if inferred != self.type and not (self.default == () and self.type.endswith("[]")):
            raise ValueError(
                f"parameter spec {self.name}: default {self.default!r} is not {self.allowed()}"
            )
        try:
            self.check(self.default)
        except ParamError as exc:  # a default outside its own range: a bug of the spec
            raise ValueError(f"parameter spec {self.name}: the default {exc}") from None

    @property
    def is_array(self) -> bool:
        return self.type.endswith("[]")

    @property
    def closed_range(self) -> tuple[float, float] | None:
        """``range`` when both ends are bounded (what a ROS descriptor can carry)."""
        if self.range is None or None in self.range:
            return None
        lo, hi = self.range
        return lo, hi  # type: ignore[return-value]

    def constraint(self) -> str:
        """The range or choices in words: ``"[0.1, 240]"``, ``">= 1"``, ``"tcp, udp"``; empty
        when there are none."""
        if self.choices:
            return ", ".join(self.choices)
        if self.range is None:
            return ""
        lo, hi = self.range
        if lo is not None and hi is not None:
            return f"[{lo:g}, {hi:g}]"
        return f">= {lo:g}" if lo is not None else f"<= {hi:g}"

    def allowed(self) -> str:
        """What a value must be, in words: ``"a double in [0.1, 240]"``."""
        text = _words(self.type)
        if self.choices:
            return f"{text}, one of {self.constraint()}"
        if self.range is not None:
            return f"{text} {'in ' if '[' in self.constraint() else ''}{self.constraint()}"
        return text

    def check(self, value: Any) -> Any:
        """The value as the node uses it: an int given for a double becomes a float, an array
        a new list.

        Raises
        ------
        ParamError
            Naming the parameter, the value and what is allowed.
        """
        base = self.type.removesuffix("[]")
        if self.is_array:
            if not isinstance(value, list | tuple | array.array):
                raise self._error(value)
            return [self._scalar(base, v, value) for v in value]
        return self._scalar(base, value, value)

    def _scalar(self, base: str, v: Any, given: Any) -> Any:
        if base == "double" and type(v) is int:
            v = float(v)  # YAML 1 for 1.0
        if _SCALARS.get(type(v)) != base:
            raise self._error(given)
        if base == "double" and not math.isfinite(v):
            raise self._error(given, "is not finite")
        if self.choices and v not in self.choices:
            raise self._error(given, "is not one of the choices")
        if self.range is not None:
            lo, hi = self.range
            if (lo is not None and v < lo) or (hi is not None and v > hi):
                raise self._error(given, "is out of range")
        return v

    def _error(self, value: Any, problem: str = "") -> ParamError:
        if not problem:
            kind = _type_of(value)
            if kind is None:
                mixed = isinstance(value, list | tuple | array.array)
                problem = "is a list of mixed types" if mixed else f"is a {type(value).__name__}"
            else:
                problem = f"is {_words(kind)}"
        return ParamError(
            f"parameter {self.name} = {show(value)} {problem}: allowed is {self.allowed()}"
            f" (default {show(self.default)})"
        )


def defaults(specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Name -> default value (arrays as lists), in declaration order."""
    return {s.name: s.check(s.default) for s in specs}


def resolve(specs: Iterable[ParamSpec], values: Mapping[str, Any]) -> dict[str, Any]:
    """The defaults overridden by ``values``, each checked: what ``declare_all`` returns,
    without a node (replay, tests, tools).

    Raises
    ------
    ParamError
        For an unknown name or a value its spec does not allow.
    """
    table = {s.name: s for s in specs}
    unknown = sorted(set(values) - set(table))
    if unknown:
        raise ParamError(f"unknown parameters {unknown}; known are {sorted(table)}")
    return {name: s.check(values.get(name, s.default)) for name, s in table.items()}
