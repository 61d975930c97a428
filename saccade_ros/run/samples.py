"""What the agent's monitor records during a run: ground truth, detections, commands, states."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

from saccade_ros.detections import Detections


@dataclass(frozen=True)
class TargetTruth:
    """Where one simulated target is (sim ground truth; metrics only, never the planner).

    ``box`` is ``(x1, y1, x2, y2)`` in normalised image coordinates, None when not in view.
    """

    id: str
    cls: str
    pan: float
    tilt: float
    in_view: bool
    box: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class TruthSample:
    """Ground truth at ``stamp``: camera pan/tilt and every target; ``scene_t`` the
    scenario's clock then (s since the camera's first frame; NaN when not given)."""

    stamp: float
    pan: float
    tilt: float
    targets: tuple[TargetTruth, ...]
    scene_t: float = math.nan


@dataclass(frozen=True)
class DetectionSample:
    """One ``detections`` message: image capture stamp, arrival time, the boxes."""

    stamp: float
    arrival: float
    detections: Detections


@dataclass(frozen=True)
class CommandSample:
    """One ``pan_tilt_cmd``: arrival time, target (rad) and its header stamp (NaN if unset)."""

    arrival: float
    pan: float
    tilt: float
    stamp: float = math.nan


@dataclass(frozen=True)
class JointSample:
    """One ``joint_states`` message; ``speed`` is its larger joint speed (rad/s, 0 when the
    driver reports none)."""

    stamp: float
    pan: float
    tilt: float
    moving: bool = False
    speed: float = 0.0


@dataclass(frozen=True)
class PlannerSample:
    """The planner's ``diagnostics`` at ``arrival`` (absent values are NaN / -1)."""

    arrival: float
    mode: str = ""
    fixation_block: int = -1
    decisions: int = 0
    decision_rate_hz: float = math.nan
    belief_entropy_bits: float = math.nan
    blocks_covered: int = 0
    num_blocks: int = 0


@dataclass
class RunSamples:
    """Everything the monitor recorded during one run (append-only lists)."""

    t0: float = 0.0
    t_end: float = 0.0
    truth: list[TruthSample] = field(default_factory=list)
    detections: list[DetectionSample] = field(default_factory=list)
    commands: list[CommandSample] = field(default_factory=list)
    joints: list[JointSample] = field(default_factory=list)
    planner: list[PlannerSample] = field(default_factory=list)
    image_stamps: list[float] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)


def truth_from_json(text: str) -> TruthSample:
    """Parse a ``sim/ground_truth`` JSON string.

    Raises
    ------
    ValueError
        With the missing or malformed field named.
    """
    try:
        d = json.loads(text)
        targets = []
        for t in d.get("targets", []):
            box = t.get("box")
            targets.append(
                TargetTruth(
                    id=str(t["id"]),
                    cls=str(t.get("class", "")),
                    pan=float(t.get("pan", math.nan)),
                    tilt=float(t.get("tilt", math.nan)),
                    in_view=bool(t.get("in_view", False)),
                    box=None if box is None else tuple(float(v) for v in box),
                )
            )
        scene_t = float(d.get("scene_t", math.nan))
        return TruthSample(
            float(d["stamp"]), float(d["pan"]), float(d["tilt"]), tuple(targets), scene_t
        )
    except (KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
        raise ValueError(f"malformed ground truth JSON ({exc!r}): {text[:120]!r}") from exc
