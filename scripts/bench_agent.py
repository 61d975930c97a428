"""Whole-agent figures: memory of all processes, perception and decision rates, latency.

Runs ``saccade-agent --profile sim`` (multi-process, then ``--single-process``) for a fixed
time on its own loopback ROS domain, samples the memory of the orchestrator and all its
descendants with psutil, and reads the rates and the image-to-command latency from the run's
metrics.json. Writes ``benchmarks/<machine>/agent.json`` and the summary in
``benchmarks/README.md``.

    .venv/bin/python scripts/bench_agent.py --duration 40
"""

from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[1]


def tree_memory(root: psutil.Process) -> tuple[float, float, int]:
    """(sum of RSS, sum of PSS) in MB over ``root`` and its descendants, and their count."""
    procs = [root]
    try:
        procs += root.children(recursive=True)
    except psutil.NoSuchProcess:
        return 0.0, 0.0, 0
    rss = pss = 0.0
    n = 0
    for p in procs:
        try:
            info = p.memory_full_info()
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        rss += info.rss
        pss += getattr(info, "pss", info.rss)
        n += 1
    return rss / 2**20, pss / 2**20, n


def run_once(single: bool, duration: float, warmup: float, extra: list[str]) -> dict:
    """Run the agent once; return memory samples and the run's metrics."""
    run_dir = Path(tempfile.mkdtemp(prefix="bench_agent_"))
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 200))
    env["ROS_LOG_DIR"] = str(run_dir / "ros_log")
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [
        sys.executable,
        "-m",
        "saccade_ros.cli.agent",
        "--profile",
        "sim",
        "--duration",
        str(duration),
        "--run-dir",
        str(run_dir),
        *extra,
    ]
    if single:
        cmd.append("--single-process")
    proc = subprocess.Popen(
        cmd, env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    root = psutil.Process(proc.pid)
    t0 = time.monotonic()
    rss, pss, nprocs = [], [], 0
    while proc.poll() is None and time.monotonic() - t0 < duration + 60:
        if time.monotonic() - t0 >= warmup:
            r, p, n = tree_memory(root)
            if n:
                rss.append(r)
                pss.append(p)
                nprocs = max(nprocs, n)
        time.sleep(1.0)
    out, _ = proc.communicate(timeout=60)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    return {
        "rss": rss,
        "pss": pss,
        "procs": nprocs,
        "metrics": metrics,
        "rc": proc.returncode,
        "run_dir": out.strip().splitlines()[-1] if out.strip() else str(run_dir),
    }


def main() -> None:
    """Run both modes and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=40.0, help="seconds per run")
    ap.add_argument("--warmup", type=float, default=15.0, help="seconds before memory sampling")
    ap.add_argument(
        "--extra",
        nargs=argparse.REMAINDER,
        default=[],
        help="further saccade-agent arguments (e.g. --params ...)",
    )
    args = ap.parse_args()
    sys.path.insert(0, str(REPO))
    from saccade_ros.bench import results as bench_results

    rows = []
    for single in (False, True):
        r = run_once(single, args.duration, args.warmup, args.extra)
        m = r["metrics"]
        lat = m["latency"]
        rows.append(
            {
                "mode": "single process" if single else f"multi-process ({r['procs']} processes)",
                "single_process": single,
                "rss_max_mb": max(r["rss"]) if r["rss"] else None,
                "pss_median_mb": statistics.median(r["pss"]) if r["pss"] else None,
                "camera_hz": m["rates_hz"]["camera"],
                "perception_hz": m["rates_hz"]["perception"],
                "decision_hz": m["rates_hz"]["decisions_reported"] or m["rates_hz"]["commands"],
                "image_to_command_median_ms": lat["image_to_command_ms"]["median"],
                "image_to_command_p90_ms": lat["image_to_command_ms"]["p90"],
                "image_to_detection_median_ms": lat["image_to_detection_ms"]["median"],
                "exit": r["rc"],
            }
        )
        print(f"# {rows[-1]['mode']}: run folder {r['run_dir']}", file=sys.stderr)
    doc = bench_results.Results(
        benchmark="agent",
        title="Whole agent on the simulated camera: memory, rates, latency",
        columns=[
            ("mode", "mode"),
            ("rss_max_mb", "total RSS max MB"),
            ("pss_median_mb", "total PSS median MB"),
            ("camera_hz", "camera Hz"),
            ("perception_hz", "perception Hz"),
            ("decision_hz", "decisions Hz"),
            ("image_to_command_median_ms", "image->command median ms"),
            ("image_to_command_p90_ms", "p90 ms"),
            ("image_to_detection_median_ms", "image->detection median ms"),
            ("exit", "exit"),
        ],
        rows=rows,
        notes=[
            f"saccade-agent --profile sim {' '.join(args.extra)}".strip()
            + f", {args.duration:g} s per run, memory sampled after {args.warmup:g} s",
            "memory = orchestrator and all its child processes together",
            f"1-minute load average at the end: {os.getloadavg()[0]:.1f} on"
            f" {os.cpu_count()} CPUs (other processes slow the rates)",
        ],
    )
    print(bench_results.markdown_table(doc.columns, rows))
    print(f"wrote {bench_results.write_results(doc, REPO).relative_to(REPO)}")


if __name__ == "__main__":
    main()
