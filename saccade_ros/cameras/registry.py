"""The camera driver factory: driver name -> module that builds a ``PanTiltCamera`` (no ROS).

Contract for a driver module (``saccade_ros.cameras.sim`` is the reference):

``make_camera(params: Mapping[str, Any]) -> PanTiltCamera``
    Required. Builds and starts the device. ``params`` holds every parameter of the
    ``camera_driver`` node by name (the common ones of docs/parameters.md: ``width``,
    ``height``, ``hfov``, ``vfov``, ``pan_min`` .. ``tilt_max``, ``pan_speed``, ``tilt_speed``,
    ``latency``, ``frame_rate``, ``initial_pan``, ``initial_tilt``, ...) plus the driver's own
    parameters under their full dotted names (``tapo.host``). Invalid values raise
    ``ValueError`` naming the parameter; an unreachable device raises ``OSError`` (or a
    subclass) saying what to check. The returned object's ``limits`` are the limits the
    node clamps commands to.

``PARAMETERS: tuple[ParamSpec, ...]``
    Optional. The driver's own parameters (``saccade_ros.params_spec``, the spec every node
    uses); the node declares each one as ``<driver>.<name>``, so they sit in a nested block
    of the profile YAML::

        /**/camera_driver:
          ros__parameters:
            driver: tapo
            tapo: {host: 192.168.1.20, rtsp_user: cam}

``COMMON_DEFAULTS: Mapping[str, Any]``
    Optional. The driver's defaults for common ``camera_driver`` parameters (``pan_speed``,
    ``pan_min``, ...), used when neither the profile nor ``-p`` sets them, so that a bare
    ``-p driver:=tapo`` does not run a Tapo with the simulator's limits and move model.
    Same types as the common defaults (a float stays a float). ``node_parameters`` merges
    both into the parameter list the node declares.

``diagnostics(now: float) -> dict``
    Optional, on the camera object: extra key/values for the node's ``diagnostics`` status
    (``_level``/``_message`` raise the status when worse; the node's own keys win).

``ground_truth(stamp: float) -> list[TargetTruth]``
    Only simulated devices may have this method on the camera object; the node publishes
    ``sim/ground_truth`` when it exists. Hardware drivers must not define it.

A driver is registered by adding one line to ``DRIVERS`` (name -> module path). Modules are
imported only when selected, so a driver's optional dependencies are never needed by others.
A driver that needs ROS itself must live under ``saccade_ros/ros/`` and may be registered
by its module path there; the contract is the same, plus ``USES_ROS = True`` in the module,
and then ``make_camera(params, context=..., namespace=...)`` receives the rclpy context and
namespace of the ``camera_driver`` node, so that its helper node lives beside it (a test's own
context, or the orchestrator's single process).
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Iterable, Mapping
from types import ModuleType
from typing import Any

from saccade_ros.cameras.base import PanTiltCamera
from saccade_ros.params_spec import ParamSpec

#: Driver name -> module implementing the contract above.
DRIVERS: dict[str, str] = {
    "sim": "saccade_ros.cameras.sim",
    "tapo": "saccade_ros.cameras.tapo",
    "locobot": "saccade_ros.ros.locobot_bridge",  # ROS I/O there, logic in cameras/locobot.py
}


def driver_module(name: str) -> ModuleType:
    """Import the module of driver ``name``.

    Raises
    ------
    ValueError
        For an unknown driver (the message lists the known ones) or a module that cannot be
        imported or lacks ``make_camera``.
    """
    if name not in DRIVERS:
        raise ValueError(f"driver must be one of {sorted(DRIVERS)}, got {name!r}")
    path = DRIVERS[name]
    try:
        module = importlib.import_module(path)
    except ImportError as exc:
        raise ValueError(
            f"driver {name!r}: cannot import {path} ({exc}); is the driver installed with its"
            " dependencies? (scripts/setup_env.sh)"
        ) from exc
    if not callable(getattr(module, "make_camera", None)):
        raise ValueError(f"driver {name!r}: module {path} has no make_camera(params)")
    return module


def driver_parameters(name: str) -> tuple[ParamSpec, ...]:
    """The driver's own parameters, by their short names (empty when it declares none)."""
    return tuple(getattr(driver_module(name), "PARAMETERS", ()))


def driver_defaults(name: str) -> dict[str, Any]:
    """The driver's defaults for common ``camera_driver`` parameters (empty when none)."""
    return dict(getattr(driver_module(name), "COMMON_DEFAULTS", {}))


def node_parameters(name: str, common: Iterable[ParamSpec]) -> tuple[ParamSpec, ...]:
    """What ``camera_driver`` declares for driver ``name``: the ``common`` specs with the
    driver's ``COMMON_DEFAULTS``, then its own ``PARAMETERS`` as ``<name>.<param>``.

    Raises
    ------
    ValueError
        For an unknown driver, or ``COMMON_DEFAULTS`` that name an unknown parameter or
        change a type (a bug of the driver: the message lists the entries).
    """
    common = tuple(common)
    defaults = driver_defaults(name)
    table = {s.name: s for s in common}
    wrong = sorted(k for k, v in defaults.items() if k not in table or _retyped(table[k], v))
    if wrong:
        raise ValueError(f"driver {name!r}: COMMON_DEFAULTS has unknown or mistyped {wrong}")
    return (
        *(dataclasses.replace(s, default=defaults[s.name]) if s.name in defaults else s
          for s in common),
        *(dataclasses.replace(s, name=f"{name}.{s.name}") for s in driver_parameters(name)),
    )  # fmt: skip


def _retyped(spec: ParamSpec, value: Any) -> bool:
    try:
        dataclasses.replace(spec, default=value)
    except ValueError:
        return True
    return False


def make_camera(
    name: str, params: Mapping[str, Any], context: Any = None, namespace: str = "/saccade"
) -> PanTiltCamera:
    """Build the camera of driver ``name`` from plain parameter values.

    ``context`` (an rclpy context, None = the default one) and ``namespace`` are opaque
    here; they reach only drivers that declare ``USES_ROS = True``.
    """
    module = driver_module(name)
    if getattr(module, "USES_ROS", False):
        return module.make_camera(params, context=context, namespace=namespace)
    return module.make_camera(params)
