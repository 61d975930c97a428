"""saccade-deploy, the agent itself: how many cores the camera driver, the planner and the
run monitor keep busy beside the detector (a short run of ``saccade-agent`` without the
detector), and the perception rate the whole agent reaches with the chosen configuration.

On a machine with few cores the detector shares them with the rest of the agent, so its rate
in the agent is lower than alone once their demand together exceeds the cores
(``deploy_compose`` turns this figure into the predicted rate). The rest's CPU is read from
``/proc`` for the agent's whole process tree while it runs; the figure is its CPU seconds per
second over the run's second half, so start-up and shut-down (imports, the report at the
end) do not count.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: The nodes the rest-of-the-agent run starts (everything but the detector).
REST_NODES = "camera_driver,aif_planner"
#: Seconds between two CPU samples of the process tree.
SAMPLE_S = 0.5


@dataclass(frozen=True)
class AgentLoad:
    """What one measuring run of the agent showed.

    Attributes
    ----------
    cores : float
        CPU seconds per wall second of the agent's process tree (its nodes, the monitor,
        the video) over the second half of the run.
    seconds : float
        Wall time of the measuring run.
    command : str
        The command that was measured.
    perception_hz : float or None
        Detection messages per second (``metrics.json``); None without a detector.
    """

    cores: float
    seconds: float
    command: str
    perception_hz: float | None = None


def _clock_ticks() -> float:
    return float(os.sysconf("SC_CLK_TCK"))


def _stat(pid: int) -> tuple[int, float] | None:
    """``(parent pid, utime + stime in s)`` of a process, None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after the command name
    return int(fields[1]), (int(fields[11]) + int(fields[12])) / _clock_ticks()


def tree_cpu_s(root: int) -> float:
    """CPU seconds used so far by ``root`` and every live descendant (``/proc``)."""
    stats = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            s = _stat(int(entry))
            if s is not None:
                stats[int(entry)] = s
    children: dict[int, list[int]] = {}
    for pid, (ppid, _) in stats.items():
        children.setdefault(ppid, []).append(pid)
    total, todo = 0.0, [root]
    while todo:
        pid = todo.pop()
        if pid in stats:
            total += stats[pid][1]
        todo.extend(children.get(pid, ()))
    return total


def agent_command(
    profile: str, seconds: float, params: Sequence[str], run_dir: Path, nodes: str | None
) -> list[str]:
    """``saccade-agent`` with the profile and ``params`` (``nodes``: a comma list, None for
    all), on a ROS domain of its own, for ``seconds``."""
    cmd = [sys.executable, "-m", "saccade_ros.cli.agent", "--profile", profile]
    if nodes:
        cmd += ["--nodes", nodes]
    cmd += ["--duration", f"{seconds:g}", "--isolated"]
    cmd += ["--run-dir", str(run_dir), "--status-interval", "5"]
    if params:
        cmd += ["--params", *params]
    return cmd


def measure_agent(
    profile: str,
    seconds: float = 20.0,
    params: Sequence[str] = (),
    env: Mapping[str, str] | None = None,
    timeout_s: float = 120.0,
    nodes: str | None = None,
) -> AgentLoad:
    """Run ``saccade-agent`` (``nodes``, None = all) for ``seconds``: the cores its process
    tree kept busy over the second half, and the perception rate its ``metrics.json`` gives.

    Raises
    ------
    RuntimeError
        The agent failed (its last output lines say why) or ``/proc`` is not there.
    """
    if not Path("/proc/self/stat").exists():
        raise RuntimeError("needs /proc (Linux) to read the agent's CPU time")
    with tempfile.TemporaryDirectory(prefix="saccade_deploy_rest_") as tmp:
        run_dir = Path(tmp) / "run"
        cmd = agent_command(profile, seconds, params, run_dir, nodes)
        t_start = time.monotonic()
        proc = subprocess.Popen(
            cmd,
            env=dict(env) if env is not None else None,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        samples: list[tuple[float, float]] = []
        try:
            while proc.poll() is None:
                if time.monotonic() - t_start > timeout_s:
                    proc.kill()
                    raise RuntimeError(f"the agent ran longer than {timeout_s:g} s")
                samples.append((time.monotonic(), tree_cpu_s(proc.pid)))
                time.sleep(SAMPLE_S)
        finally:
            out = proc.communicate(timeout=30)[0] if proc.stdout else ""
        wall = time.monotonic() - t_start
        if proc.returncode != 0:
            tail = "\n".join(out.strip().splitlines()[-8:])
            raise RuntimeError(f"the agent exited with {proc.returncode}:\n{tail}")
        try:
            rates = json.loads((run_dir / "metrics.json").read_text()).get("rates_hz", {})
        except (OSError, ValueError):
            rates = {}
    shown = ["saccade-agent", *cmd[3:]]  # as a user would type it, without the temp folder
    at = shown.index("--run-dir")
    del shown[at : at + 2]
    return AgentLoad(
        steady_cores(samples, t_start, seconds), wall, shlex.join(shown), rates.get("perception")
    )


def steady_cores(samples: Sequence[tuple[float, float]], t_start: float, seconds: float) -> float:
    """CPU seconds per wall second over the run's second half (the nodes' start-up, their
    imports and first frames, is over by then; the shut-down has not begun), from
    ``(monotonic time, tree CPU s)`` samples of a run started at ``t_start`` for
    ``seconds``."""
    t = np.array([x[0] for x in samples], np.float64) - t_start
    c = np.array([x[1] for x in samples], np.float64)
    inside = (t >= seconds / 2.0) & (t <= seconds)
    if inside.sum() < 2:
        raise RuntimeError(f"too few CPU samples in the second half of a {seconds:g} s run")
    t, c = t[inside], c[inside]
    return float((c[-1] - c[0]) / (t[-1] - t[0]))
