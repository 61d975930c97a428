"""saccade-deploy, step 3: system configurations (perception engine x planner backend).

A configuration's figures, as the paper's Table 1:

- ``perception_hz``: what the detector sustains alone, ``1000 / mean total ms`` per frame
  (the ``yolo_detector`` node always takes the newest frame, so a busy detector runs back to
  back and its rate is its throughput);
- ``expected_hz``: what the agent will see: ``min(camera fps, perception_hz)`` (the detector
  cannot run faster than frames arrive; ``camera_fps`` 0 = no cap given), divided by the
  CPU contention when the rest of the agent was measured (``rest_cores``, from
  ``deploy_load``): the detector keeps ``detector_cores`` busy while it runs (its CPU time
  per frame over its wall time), so at rate r it needs ``detector_cores * r / perception_hz``
  cores, and when that plus ``rest_cores`` exceeds the machine's cores every process gets
  its share: ``slowdown = demand / cores``;
- ``decision_hz``: what the planner sustains alone, ``1000 / mean total ms`` per decision
  (boxes into the model, ``infer_states`` + ``infer_policies``, action selection). The
  planner decides once per detection message, so in the running agent decisions come at
  most at ``expected_hz``;
- ``memory_mb``: the peak RSS of the perception process plus that of the planner process.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any


def config_name(index: int) -> str:
    """``A`` .. ``Z``, then ``AA``, ``AB`` ...: the paper names its configurations by letter."""
    name = ""
    index += 1
    while index:
        index, rest = divmod(index - 1, 26)
        name = chr(ord("A") + rest) + name
    return name


def contention(
    perception_hz: float,
    detector_cores: float,
    camera_fps: float,
    rest_cores: float | None,
    cores: int,
) -> tuple[float, float]:
    """``(expected_hz, slowdown)``: the perception rate in the agent (see the module
    docstring) and the factor CPU contention divides it by (1 without ``rest_cores``)."""
    rate = min(perception_hz, camera_fps) if camera_fps > 0 else perception_hz
    if rest_cores is None or cores <= 0:
        return rate, 1.0
    demand = detector_cores * rate / perception_hz + rest_cores
    slowdown = max(1.0, demand / cores)
    return rate / slowdown, slowdown


def compose(
    rows: Sequence[Mapping[str, Any]],
    camera_fps: float = 0.0,
    rest_cores: float | None = None,
    cores: int = 0,
) -> list[dict[str, Any]]:
    """Every measured perception row with every measured planner row, fastest first.

    Rows with an ``error`` are left out. Ordered by :func:`latency_order` and named A, B, C...
    ``rest_cores`` (the rest of the agent's CPU demand, None = not measured) and ``cores``
    turn the detector's rate alone into the rate it will have in the agent.
    """
    perception = [r for r in rows if r.get("part") == "perception" and "error" not in r]
    planners = [r for r in rows if r.get("part") == "planner" and "error" not in r]
    configs = []
    for p in perception:
        for q in planners:
            hz = 1000.0 / p["total_mean_ms"]
            busy = p.get("cpu_mean_ms", p["total_mean_ms"]) / p["total_mean_ms"]
            expected, slowdown = contention(hz, busy, camera_fps, rest_cores, cores)
            configs.append(
                {
                    "part": "system",
                    "perception": p["label"],
                    "planner": q["engine"],
                    "perception_ms": p["total_ms"],
                    "perception_p90_ms": p["total_p90_ms"],
                    "perception_hz": hz,
                    "expected_hz": expected,
                    "camera_fps": camera_fps,
                    "detector_cores": busy,
                    "rest_cores": rest_cores,
                    "slowdown": slowdown,
                    "decision_ms": q["total_ms"],
                    "decision_hz": 1000.0 / q["total_mean_ms"],
                    "memory_mb": p["rss_mb"] + q["rss_mb"],
                    "perception_mb": p["rss_mb"],
                    "planner_mb": q["rss_mb"],
                    "detector": {
                        "backend": p["backend"],
                        "model_path": p["model_path"],
                        "providers": list(p["providers"]),
                        "threads": int(p["threads"]),
                    },
                }
            )
    configs.sort(key=latency_order)
    for i, c in enumerate(configs):
        c["config"] = config_name(i)
    return configs


def latency_order(c: Mapping[str, Any]) -> tuple[float, float, float]:
    """Fastest first: median perception latency, then median decision latency, then memory."""
    return (c["perception_ms"], c["decision_ms"], c["memory_mb"])


#: The printed table: (key, heading, format).
TABLE_COLUMNS = (
    ("config", "config", "{}"),
    ("perception", "perception", "{}"),
    ("planner", "planner", "{}"),
    ("perception_ms", "perception ms", "{:.1f}"),
    ("perception_hz", "perception Hz", "{:.1f}"),
    ("expected_hz", "in agent Hz", "{:.1f}"),
    ("decision_ms", "decision ms", "{:.3f}"),
    ("decision_hz", "decision Hz", "{:.0f}"),
    ("memory_mb", "memory MB", "{:.0f}"),
)


def format_table(configs: Sequence[Mapping[str, Any]], chosen: str = "") -> str:
    """The configurations as a plain-text table; the ``chosen`` one marked with ``*``."""
    head = [h for _, h, _ in TABLE_COLUMNS]
    body = [[fmt.format(c[k]) for k, _, fmt in TABLE_COLUMNS] for c in configs]
    for row, c in zip(body, configs, strict=True):
        row[0] = ("*" if c["config"] == chosen else " ") + row[0]
    head[0] = " " + head[0]
    widths = [max(len(x) for x in col) for col in zip(head, *body, strict=True)]

    def line(cells: Sequence[str]) -> str:
        return "  ".join(
            cell.ljust(w) if i < 3 else cell.rjust(w)
            for i, (cell, w) in enumerate(zip(cells, widths, strict=True))
        )

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(head), rule, *(line(r) for r in body)])
