"""ROS 2 parameter profiles (`config/<name>.yaml`): find, load, apply `--params` overrides."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from saccade_ros.resources import config_dirs, find_yaml

#: The nodes a ``node.param:=value`` override can name.
NODE_NAMES = ("camera_driver", "yolo_detector", "aif_planner")


class ProfileError(ValueError):
    """A profile or ``--params`` override is invalid; the message says how to fix it."""


def profile_dirs() -> list[Path]:
    """Where ``--profile NAME`` is looked up: the source tree, then the installed share dirs."""
    return config_dirs()


def find_profile(name_or_path: str) -> Path:
    """Resolve ``sim`` to ``config/sim.yaml`` (or accept a path to a YAML file)."""
    return find_yaml(name_or_path, profile_dirs(), "profile", ProfileError)


def load_params_file(path: str | Path) -> dict[str, Any]:
    """Read a ROS 2 parameter file into ``{node_key: {"ros__parameters": {...}}}``."""
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ProfileError(f"cannot read parameter file {path}: {exc}") from exc
    if not isinstance(data, dict):
        raise ProfileError(f"{path}: a parameter file must be a mapping of node keys")
    for key, val in data.items():
        if not isinstance(val, dict) or "ros__parameters" not in val:
            raise ProfileError(
                f"{path}: entry {key!r} must contain 'ros__parameters:' (ROS 2 parameter file "
                "format, e.g. '/**/aif_planner: {ros__parameters: {mode: track}}')"
            )
    return data


def _node_key(node: str | None) -> str:
    return "/**" if node is None else f"/**/{node}"


def parse_override(text: str) -> tuple[str | None, str, Any]:
    """Parse ``node.param:=value`` (or ``param:=value`` for every node).

    Returns
    -------
    node, name, value : node is None for a bare parameter; the value is parsed as YAML.
    """
    if ":=" not in text:
        raise ProfileError(
            f"override {text!r} is neither a YAML file nor key:=value "
            "(e.g. aif_planner.mode:=track)"
        )
    key, raw = text.split(":=", 1)
    key = key.strip()
    if not key:
        raise ProfileError(f"override {text!r} has an empty name")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as exc:
        raise ProfileError(f"override {text!r}: value is not valid YAML ({exc})") from exc
    head, _, rest = key.partition(".")
    if rest and head in NODE_NAMES:
        return head, rest, value
    return None, key, value


def merge_params(base: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Apply ``--params`` overrides (YAML files or ``key:=value``) to a loaded profile."""
    out = {k: {"ros__parameters": dict(v["ros__parameters"] or {})} for k, v in base.items()}
    for item in overrides:
        if ":=" not in item and Path(item).expanduser().is_file():
            for key, val in load_params_file(Path(item).expanduser()).items():
                out.setdefault(key, {"ros__parameters": {}})["ros__parameters"].update(
                    val["ros__parameters"] or {}
                )
            continue
        node, name, value = parse_override(item)
        out.setdefault(_node_key(node), {"ros__parameters": {}})["ros__parameters"][name] = value
    return out


def node_params(params: dict[str, Any], node: str) -> dict[str, Any]:
    """The parameters ``node`` gets from ``params`` (wildcard first, then its own key)."""
    merged: dict[str, Any] = {}
    for key in ("/**", f"/**/{node}", node, f"/{node}"):
        if key in params:
            merged.update(params[key]["ros__parameters"] or {})
    return merged


def add_profile_arguments(parser: argparse.ArgumentParser, purpose: str = "") -> None:
    """Add ``--profile`` and the repeatable ``--params`` to a command line."""
    suffix = f" {purpose}" if purpose else ""
    parser.add_argument(
        "--profile", default="sim", help=f"config/<name>.yaml or a path{suffix} (default sim)"
    )
    parser.add_argument(
        "--params",
        action="append",
        nargs="+",
        default=[],
        metavar="OVERRIDE",
        help="a ROS parameter YAML file, or node.param:=value / param:=value; repeatable",
    )


def load_profile(args: argparse.Namespace) -> tuple[Path, list[str], dict[str, Any]]:
    """Resolve ``args.profile``, apply ``args.params``; return (path, overrides, parameters)."""
    overrides = [x for group in args.params for x in group]
    path = find_profile(args.profile)
    return path, overrides, merge_params(load_params_file(path), overrides)
