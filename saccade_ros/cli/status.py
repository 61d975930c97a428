"""The live status of ``saccade-agent``: its figures, the recent perception rates, and the
line on stderr that shows them."""

from __future__ import annotations

import math
import sys
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:
    from saccade_ros.run.samples import PlannerSample


@dataclass
class LiveStatus:
    """What the one-line status shows."""

    fixation: str = "-"
    pan: float = math.nan
    tilt: float = math.nan
    perception_hz: float = 0.0
    boxes_per_s: float = 0.0
    decision_hz: float = math.nan
    entropy_bits: float = math.nan
    covered: int = 0
    num_blocks: int = 0
    mode: str = ""

    def show_planner(self, p: PlannerSample) -> None:
        """Take the planner's figures from its latest diagnostics."""
        self.mode, self.decision_hz, self.entropy_bits = (
            p.mode,
            p.decision_rate_hz,
            p.belief_entropy_bits,
        )
        self.covered, self.num_blocks = p.blocks_covered, p.num_blocks
        self.fixation = str(p.fixation_block) if p.fixation_block >= 0 else "-"

    def line(self, elapsed: float, restarts: int) -> str:
        """Format the status line (no newline)."""
        pt = (
            f"{math.degrees(self.pan):+6.1f}/{math.degrees(self.tilt):+5.1f}deg"
            if math.isfinite(self.pan)
            else "-"
        )
        dec = f"{self.decision_hz:4.1f}Hz" if math.isfinite(self.decision_hz) else "-"
        ent = f"{self.entropy_bits:5.1f}bit" if math.isfinite(self.entropy_bits) else "-"
        cov = f"{self.covered}/{self.num_blocks}" if self.num_blocks else "-"
        return (
            f"[{elapsed:6.1f}s] {self.mode or '?':6s} fix {self.fixation:>4s} @ {pt} | "
            f"perception {self.perception_hz:4.1f}Hz det/s {self.boxes_per_s:4.1f} | "
            f"decisions {dec} | H {ent} | covered {cov} | restarts {restarts}"
        )


class RecentDetections:
    """Arrival times and box counts of the latest detection messages, for the live rates."""

    def __init__(self, maxlen: int = 400) -> None:
        self._seen: deque[tuple[float, int]] = deque(maxlen=maxlen)

    def add(self, arrival: float, boxes: int) -> None:
        """Note one detection message that arrived at ``arrival`` (s) with ``boxes`` boxes."""
        self._seen.append((arrival, boxes))

    def rates(self, now: float, window_s: float) -> tuple[float, float]:
        """(messages per second, boxes per second) over the last ``window_s`` seconds."""
        recent = [(t, n) for t, n in list(self._seen) if now - t <= window_s]
        return len(recent) / window_s, sum(n for _, n in recent) / window_s


class StatusLine:
    """The status on ``stream`` (default stderr): rewritten in place on a terminal, one
    printed line per update otherwise (a log file, a pipe)."""

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.tty = self.stream.isatty()

    def default_interval(self) -> float:
        """Seconds between updates when the user chose none: 0.5 on a terminal, 5 otherwise."""
        return 0.5 if self.tty else 5.0

    def show(self, line: str) -> None:
        """Show ``line`` in place of the previous one."""
        if self.tty:
            self.stream.write("\r" + line[:200] + "\x1b[K")
            self.stream.flush()
        else:
            print(line, file=self.stream, flush=True)

    def end(self) -> None:
        """Leave the status line on a terminal, before a message or at the end."""
        if self.tty:
            self.stream.write("\n")
