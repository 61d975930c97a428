"""saccade-deploy, step 4: choose a configuration under constraints; write its parameter file.

The parameter file is a ROS 2 parameter file (the ``/**/<node>`` keys of the profiles) that
``saccade-agent --profile PROFILE --params FILE`` merges over the profile: ``yolo_detector``
``backend``, ``model_path``, ``providers``, ``threads`` and ``aif_planner`` ``backend``.
"""

from __future__ import annotations

import os
import shlex
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from saccade_ros.bench.deploy_compose import latency_order

OBJECTIVES = ("latency", "memory")


@dataclass(frozen=True)
class Constraints:
    """What the user needs.

    Attributes
    ----------
    max_memory_mb : float
        Perception + planner peak RSS at most this (0 = no limit).
    min_perception_hz : float
        Expected perception rate (at the camera's frame rate) at least this (0 = any).
    objective : str
        ``latency``: the fastest perception (per frame), then the fastest decision, then the
        least memory; ``memory``: the least memory, then the fastest perception.
    allow_random_weights : bool
        Also choose a detector with random weights (``<name>_random*`` files: exported for
        timing without the real weights, they find no one). Off: they are measured and in
        the table, never chosen.
    """

    max_memory_mb: float = 0.0
    min_perception_hz: float = 0.0
    objective: str = "latency"
    allow_random_weights: bool = False

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {self.objective!r}")
        if self.max_memory_mb < 0 or self.min_perception_hz < 0:
            raise ValueError("max_memory_mb and min_perception_hz must be >= 0 (0 = no limit)")

    def describe(self) -> str:
        parts = [f"objective {self.objective}"]
        if self.max_memory_mb:
            parts.append(f"memory <= {self.max_memory_mb:g} MB")
        if self.min_perception_hz:
            parts.append(f"perception >= {self.min_perception_hz:g} Hz")
        return ", ".join(parts)


def violations(config: Mapping[str, Any], c: Constraints) -> list[str]:
    """Why ``config`` does not meet ``c`` (empty when it does)."""
    out = []
    if c.max_memory_mb and config["memory_mb"] > c.max_memory_mb:
        out.append(f"{config['memory_mb']:.0f} MB > {c.max_memory_mb:g} MB")
    if c.min_perception_hz and config["expected_hz"] < c.min_perception_hz:
        out.append(f"{config['expected_hz']:.1f} Hz < {c.min_perception_hz:g} Hz")
    if not c.allow_random_weights and random_weights(config["detector"]["model_path"]):
        out.append("random weights (timing only: it finds no one)")
    return out


def random_weights(model_path: str) -> bool:
    """Whether ``model_path`` is a random-weight export (``scripts/export_yolo.py
    --random-weights`` names it ``<name>_random...``)."""
    return "_random" in Path(model_path).stem if model_path else False


def choose(
    configs: Sequence[Mapping[str, Any]], c: Constraints
) -> tuple[Mapping[str, Any] | None, str]:
    """The best configuration meeting ``c``, and a sentence saying why (or why none does)."""
    fits = [x for x in configs if not violations(x, c)]
    if not fits:
        if not configs:
            return None, "nothing was measured"
        closest = min(configs, key=lambda x: len(violations(x, c)))
        return None, (
            f"no configuration meets {c.describe()} (closest: {closest['config']},"
            f" {'; '.join(violations(closest, c))})"
        )
    if c.objective == "memory":
        best = min(fits, key=lambda x: (x["memory_mb"], x["perception_ms"], x["decision_ms"]))
        why = "the least memory"
    else:
        best = min(fits, key=latency_order)
        why = "the fastest perception, then the fastest decision"
    return best, f"{best['config']}: {why} of the {len(fits)} that meet {c.describe()}"


def params_document(config: Mapping[str, Any]) -> dict[str, Any]:
    """The ROS 2 parameter file of ``config`` (wildcard node keys, as the profiles)."""
    d = config["detector"]
    return {
        "/**/yolo_detector": {
            "ros__parameters": {
                "backend": d["backend"],
                "model_path": d["model_path"],
                "providers": list(d["providers"]),
                "threads": int(d["threads"]),
            }
        },
        "/**/aif_planner": {"ros__parameters": {"backend": config["planner"]}},
    }


def portable_path(path: str, cwd: str | os.PathLike | None = None) -> str:
    """``path`` relative to ``cwd`` when it lies inside it (as the profiles write
    ``models/...``), else absolute; ``""`` stays ``""``."""
    if not path:
        return ""
    p = Path(path).resolve()
    base = Path(cwd or os.getcwd()).resolve()
    try:
        return str(p.relative_to(base))
    except ValueError:
        return str(p)


def write_params(path: str | os.PathLike, config: Mapping[str, Any], header: Sequence[str]) -> Path:
    """Write :func:`params_document` of ``config`` to ``path``, ``header`` as comment lines."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    text = "".join(f"# {line}\n" for line in header)
    text += yaml.safe_dump(params_document(config), sort_keys=False, default_flow_style=None)
    out.write_text(text)
    return out


def agent_command(
    params_file: str | os.PathLike, profile: str, overrides: Sequence[str] = ()
) -> str:
    """The command that runs the agent with the chosen configuration (and the overrides it
    was measured for)."""
    return shlex.join(
        ["saccade-agent", "--profile", profile, "--params", *overrides, str(params_file)]
    )
