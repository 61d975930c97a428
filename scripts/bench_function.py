#!/usr/bin/env python3
"""Functional benchmark: does the agent find people, centre them, follow a walker and keep
looking? Scenario suite x policies x seeds through the closed loop in simulated time.

Every run is ``saccade_ros.run.closed_loop`` (the sim camera, the real detector, the
planner's per-message core or a comparison policy, the agent's latencies), scored with the
agent's own ``metrics.json`` figures and ``saccade_ros.run.behaviour``. docs/function.md
says what is measured and how to read it.

    python scripts/bench_function.py                    # the full suite (3 seeds, 60 s runs)
    python scripts/bench_function.py --quick            # 1 seed, 30 s runs
    python scripts/bench_function.py --scenarios walker --policies track raster --no-save
    python scripts/bench_function.py --check-nodes      # + the real agent on a few scenarios
    python scripts/bench_function.py --check-nodes --no-suite   # only the check, into the notes
    python scripts/bench_function.py --run-dir runs/walker --scenario walker --policy track --video

Results: ``benchmarks/<machine>/function.json`` and ``function.png`` beside it (a heat table
of centred fraction and time to find, policy x scenario), and ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from saccade_ros.bench import results as bench_results  # noqa: E402
from saccade_ros.run.closed_loop import LoopTiming  # noqa: E402

BENCHMARK = "function"
#: The scenario suite (config/scenarios).
SCENARIOS = (
    "one_person",
    "empty_room",
    "two_people_walking",
    "clutter",
    "far_corner",
    "walker",
    "late_arrival",
    "two_far_apart",
)
#: Benchmark policy name -> (closed-loop policy, parameter overrides). ``default`` is the
#: profile's planner as configured; ``search``/``track`` set its mode.
POLICIES: dict[str, tuple[str, tuple[str, ...]]] = {
    "default": ("aif", ()),
    "search": ("aif", ("aif_planner.mode:=search",)),
    "track": ("aif", ("aif_planner.mode:=track",)),
    "raster": ("raster", ()),
    "centre_on_detection": ("centre_on_detection", ()),
}
FULL = {"seeds": 3, "duration": 60.0}
QUICK = {"seeds": 1, "duration": 30.0}
#: The node-agreement check: (scenario, benchmark policy) through saccade-agent and the loop.
CHECK = (
    ("one_person", "default"),
    ("one_person", "track"),
    ("far_corner", "default"),
    ("walker", "track"),
)
DETECTOR_WORDS = {
    "model": "the sim profile's (the packaged SSD)",
    "truth": "the ground-truth stand-in (development only: NOT a result)",
}
#: Agreement tolerances: time to find (s, from the first camera frame), centred fraction.
CHECK_FIND_S, CHECK_CENTRED = 3.0, 0.15
COLUMNS = [
    ("scenario", "scenario"),
    ("policy", "policy"),
    ("found", "found"),
    ("find_s", "time to find s"),
    ("in_view", "in view"),
    ("centred", "centred"),
    ("refind_s", "re-find s"),
    ("lost", "never re-found"),
    ("saccades_per_min", "saccades/min"),
    ("ghosts_per_min", "ghost boxes/min"),
    ("longest_hold_s", "longest hold s"),
    ("ceiling", "ceiling"),
]


# ----------------------------------------------------------------------------- one run
def job_config(job: dict[str, Any]):
    """The ``ClosedLoopConfig`` of one job (scenario, policy, seed, duration, ...)."""
    from saccade_ros.run.closed_loop import ClosedLoopConfig

    policy, params = POLICIES[job["policy"]]
    return ClosedLoopConfig(
        scenario=job["scenario"],
        seed=job.get("seed"),
        duration_s=float(job["duration"]),
        policy=policy,
        profile=job.get("profile", "sim"),
        params=(*params, *job.get("params", ())),
        detector=job.get("detector", "model"),
        timing=LoopTiming(**job.get("timing", {})),
    )


def score(run) -> dict[str, Any]:
    """``metrics.json`` figures and the behaviour figures of a finished run."""
    from saccade_ros.run.behaviour import behaviour_metrics
    from saccade_ros.run.metrics import compute_metrics

    m = compute_metrics(run.samples, run.report_config)
    b = behaviour_metrics(run.samples, run.report_config, run.geometry)
    people = {k: v for k, v in m["targets"].items() if k in b["people"]}
    return {
        "in_view": _mean([v["in_view_fraction"] for v in people.values()]),
        "centred": _mean([v["centred_fraction"] for v in people.values()]),
        "coverage": m["final_coverage"],
        "perception_hz": m["rates_hz"]["perception"],
        "behaviour": b,
        "stats": run.stats,
    }


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """Run one job in this (worker) process; returns the job with its scores."""
    import cv2

    cv2.setNumThreads(1)
    from saccade_ros.run.closed_loop import run_closed_loop

    return {**job, **score(run_closed_loop(job_config(job)))}


def _mean(values) -> float | None:
    v = [x for x in values if x is not None]
    return round(float(np.mean(v)), 4) if v else None


def _median(values) -> float | None:
    v = [x for x in values if x is not None]
    return round(float(np.median(v)), 3) if v else None


# ----------------------------------------------------------------------------- the suite
def jobs_for(args: argparse.Namespace) -> list[dict[str, Any]]:
    """Every (scenario, policy, seed) run of the suite."""
    return [
        {
            "scenario": sc,
            "policy": pol,
            "seed": seed,
            "duration": args.duration,
            "detector": args.detector,
            "params": tuple(args.params),
        }
        for sc in args.scenarios
        for pol in args.policies
        for seed in range(args.seeds)
    ]


def same_run_key(job: dict[str, Any]) -> str:
    """What decides a run: the resolved parameters of every node, the policy, the scenario,
    seed, duration, detector and timing (two policy names with equal settings, e.g.
    ``default`` and ``search`` while the profile's mode is search, give one key)."""
    from saccade_ros.run.closed_loop import node_values

    cfg = job_config(job)
    return json.dumps(
        [node_values(cfg), cfg.policy, cfg.duration_s, cfg.detector, repr(cfg.timing)],
        sort_keys=True,
        default=str,
    )


def run_all(jobs: list[dict[str, Any]], workers: int) -> list[dict[str, Any]]:
    """Run ``jobs`` in ``workers`` processes (spawned: no state shared), each distinct run
    once (:func:`same_run_key`); progress on stderr."""
    keys = [same_run_key(j) for j in jobs]
    unique: dict[str, dict[str, Any]] = {}
    for k, j in zip(keys, jobs, strict=True):
        unique.setdefault(k, j)
    done: dict[str, dict[str, Any]] = {}
    ctx = multiprocessing.get_context("spawn")
    t0 = time.monotonic()
    with ctx.Pool(workers, maxtasksperchild=4) as pool:
        results = pool.imap_unordered(_keyed_run, list(unique.items()))
        for i, (k, r) in enumerate(results, 1):
            done[k] = r
            b = r["behaviour"]
            print(
                f"[{time.monotonic() - t0:6.0f}s] {i}/{len(unique)} {r['scenario']} "
                f"{r['policy']} seed {r['seed']}: found {b['people_found']}/{b['people_total']}"
                f", centred {r['centred']}, wall {r['stats']['wall_s']:.0f}s",
                file=sys.stderr,
                flush=True,
            )
    out = [
        {**done[k], "policy": j["policy"], "same_as": done[k]["policy"]}
        for k, j in zip(keys, jobs, strict=True)
    ]
    return sorted(out, key=lambda r: (r["scenario"], r["policy"], r["seed"]))


def _keyed_run(item: tuple[str, dict[str, Any]]) -> tuple[str, dict[str, Any]]:
    key, job = item
    return key, run_job(job)


def summarise(runs: list[dict[str, Any]], scenarios, policies) -> list[dict[str, Any]]:
    """One row per (scenario, policy): the figures over seeds (see docs/function.md)."""
    rows = []
    for sc in scenarios:
        for pol in policies:
            rs = [r for r in runs if r["scenario"] == sc and r["policy"] == pol]
            if not rs:
                continue
            people = [p for r in rs for p in r["behaviour"]["people"].values()]
            # a person never found counts as found at the end of the run: finding fewer
            # people must not make the time to find look shorter
            to_find = [
                p["time_to_find_s"]
                if p["time_to_find_s"] is not None
                else float(r["duration"]) - p["appeared_s"]
                for r in rs
                for p in r["behaviour"]["people"].values()
            ]
            minutes = [float(r["duration"]) / 60.0 for r in rs]
            found = sum(p["first_detected_s"] is not None for p in people)
            rows.append(
                {
                    "scenario": sc,
                    "policy": pol,
                    "found": f"{found}/{len(people)}" if people else "-",
                    "found_fraction": round(found / len(people), 3) if people else None,
                    "find_s": _median(to_find),
                    "in_view": _mean(r["in_view"] for r in rs),
                    "centred": _mean(r["centred"] for r in rs),
                    "refind_s": _median(x for p in people for x in p["refind_s"]),
                    "losses": sum(p["losses"] for p in people),
                    "lost": sum(p["losses"] - p["refound"] for p in people) if people else None,
                    "saccades_per_min": _mean(r["behaviour"]["saccades_per_min"] for r in rs),
                    "ghosts_per_min": _mean(
                        r["behaviour"]["ghost_boxes"] / m for r, m in zip(rs, minutes, strict=True)
                    ),
                    "false_still_per_min": _mean(
                        r["behaviour"]["false_boxes_still"] / m
                        for r, m in zip(rs, minutes, strict=True)
                    ),
                    "longest_hold_s": _mean(r["behaviour"]["longest_hold_s"] for r in rs),
                    "ceiling": _mean(r["behaviour"]["ceiling_fraction"] for r in rs),
                    "coverage": _mean(r["coverage"] for r in rs),
                    "perception_hz": _mean(r["perception_hz"] for r in rs),
                    "seeds": [r["seed"] for r in rs],
                    "runs": [
                        {
                            "seed": r["seed"],
                            "people": r["behaviour"]["people"],
                            "in_view": r["in_view"],
                            "centred": r["centred"],
                            "ghost_boxes": r["behaviour"]["ghost_boxes"],
                            "longest_hold_s": r["behaviour"]["longest_hold_s"],
                            "wall_s": r["stats"]["wall_s"],
                        }
                        for r in rs
                    ],
                }
            )
    return rows


BASELINES = ("raster", "centre_on_detection")


def check_targets(rows: list[dict[str, Any]]) -> list[tuple[str, bool | None, str]]:
    """The function targets (docs/function.md "Targets") on the summary rows:
    ``(target, met, figures)``; ``met`` is None where the rows lack what it needs."""
    by = {(r["scenario"], r["policy"]): r for r in rows}
    out: list[tuple[str, bool | None, str]] = []

    def row(sc: str, pol: str = "default") -> dict[str, Any] | None:
        return by.get((sc, pol))

    strictly = []
    for sc in SCENARIOS:
        d, bases = row(sc), [row(sc, b) for b in BASELINES if row(sc, b)]
        if d is None or not bases or d["find_s"] is None:
            continue
        finds = [b["find_s"] for b in bases if b["find_s"] is not None]
        cents = [b["centred"] for b in bases if b["centred"] is not None]
        best_find = min(finds) if finds else math.inf
        best_cent = max(cents) if cents else 0.0
        met = d["find_s"] <= best_find and d["centred"] >= best_cent
        strictly.append(d["find_s"] < best_find or d["centred"] > best_cent)
        out.append(
            (
                f"{sc}: default at least as good as the better baseline",
                met,
                f"time to find {d['find_s']} s vs {best_find:g} s, centred {d['centred']} vs "
                f"{best_cent:g}",
            )
        )
    if strictly:
        out.append(("strictly better on at least one scenario", any(strictly), ""))

    def figure(sc: str, key: str, name: str, test, words: str) -> None:
        r = row(sc)
        v = None if r is None else r.get(key)
        out.append((f"{sc}: {name}", None if v is None else bool(test(v)), f"{words} {v}"))

    figure("walker", "centred", "the walker centred >= 0.95", lambda v: v >= 0.95, "centred")
    figure("late_arrival", "find_s", "detected within 10 s", lambda v: v <= 10.0, "time to find")
    figure("far_corner", "find_s", "found within 15 s", lambda v: v <= 15.0, "time to find")
    figure("two_far_apart", "found_fraction", "both found", lambda v: v >= 1.0, "found")
    figure(
        "empty_room",
        "longest_hold_s",
        "keeps patrolling (no hold over 5 s)",
        lambda v: v <= 5.0,
        "longest hold s",
    )
    ghosts = [r["ghosts_per_min"] for r in rows if r["policy"] == "default"]
    if ghosts:
        out.append(("ghost boxes 0", max(ghosts) == 0.0, f"most per min {max(ghosts)}"))
    return out


def plot_heat(rows: list[dict[str, Any]], path: Path, scenarios, policies) -> Path:
    """Heat tables policy x scenario: centred fraction, and time to find (s; x = not found)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scs = [s for s in scenarios if any(r["scenario"] == s for r in rows)]
    pols = [p for p in policies if any(r["policy"] == p for r in rows)]
    cell = {(r["policy"], r["scenario"]): r for r in rows}
    fig, axes = plt.subplots(1, 2, figsize=(2.0 + 1.5 * len(scs), 1.2 + 0.9 * len(pols)))
    for ax, key, title, cmap, vmax in (
        (axes[0], "centred", "centred fraction (higher = better)", "viridis", 1.0),
        (axes[1], "find_s", "time to find s (lower = better; x = never)", "magma_r", None),
    ):
        grid = np.full((len(pols), len(scs)), np.nan)
        for i, p in enumerate(pols):
            for j, s in enumerate(scs):
                v = cell.get((p, s), {}).get(key)
                grid[i, j] = np.nan if v is None else v
        top = vmax or (np.nanmax(grid) if np.isfinite(grid).any() else 1.0)
        colours = matplotlib.colormaps[cmap].copy()
        colours.set_bad("lightgrey")  # never found, or nobody to find
        ax.imshow(np.ma.masked_invalid(grid), cmap=colours, vmin=0.0, vmax=top, aspect="auto")
        for i, p in enumerate(pols):
            for j, s in enumerate(scs):
                r = cell.get((p, s))
                v = grid[i, j]
                if r is None:
                    text = ""
                elif key == "find_s" and r["found"] not in ("-",) and not math.isfinite(v):
                    text = "x"
                elif not math.isfinite(v):
                    text = "-"
                else:
                    text = f"{v:.2f}" if key == "centred" else f"{v:.1f}"
                    if key == "find_s" and r["found_fraction"] not in (None, 1.0):
                        text += f"\n({r['found']})"
                light = math.isfinite(v) and (v / top < 0.5) == (key == "centred")
                ax.text(
                    j,
                    i,
                    text,
                    ha="center",
                    va="center",
                    fontsize=8,
                    color="white" if light else "black",
                )
        ax.set_xticks(range(len(scs)), scs, rotation=35, ha="right", fontsize=8)
        ax.set_yticks(range(len(pols)), pols, fontsize=8)
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# ----------------------------------------------------------------------------- node check
def _agent_env() -> dict[str, str]:
    """The agent's environment: this checkout's package first (the nodes of the code the
    loop runs), its own ROS domain, discovery on this machine."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 200))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return env


def run_agent(scenario: str, policy: str, duration: float, run_dir: Path) -> dict[str, Any]:
    """``saccade-agent --profile sim`` on ``scenario`` for ``duration`` s; its metrics.json."""
    _, params = POLICIES[policy]
    cmd = [
        sys.executable,
        "-m",
        "saccade_ros.cli.agent",
        "--profile",
        "sim",
        "--duration",
        str(duration),
        "--no-video",
        "--run-dir",
        str(run_dir),
        "--params",
        f"camera_driver.scenario:={scenario}",
        *params,
    ]
    subprocess.run(
        cmd,
        env=_agent_env(),
        check=True,
        timeout=duration + 120,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return json.loads((run_dir / "metrics.json").read_text())


def agent_figures(m: dict[str, Any]) -> dict[str, Any]:
    """What the check compares, from an agent's metrics.json: per person whether and when
    (s after the camera's first frame, ``scene_start_s``; the monitor's first frame when the
    truth has no scenario clock) it was found, and the mean centred fraction."""
    # the scenario's own start (the camera's first frame) when the truth gives it: the
    # monitor may join after the camera's first frames
    start = m.get("scene_start_s")
    if start is None:
        start = m.get("first_frame_s") or 0.0
    people = {k: v for k, v in m["targets"].items() if v.get("class") == "person"}
    return {
        "found": {k: v["first_detected_s"] is not None for k, v in people.items()},
        "find_s": {
            k: None if v["first_detected_s"] is None else round(v["first_detected_s"] - start, 3)
            for k, v in people.items()
        },
        "centred": _mean(v["centred_fraction"] for v in people.values()),
        "camera_s": round((m.get("last_frame_s") or 0.0) - start, 3),
        "first_frame_s": m.get("first_frame_s"),
    }


def plausible_agent_run(m: dict[str, Any], a: dict[str, Any], duration: float) -> bool:
    """Whether an agent run saw only its own camera: frames at the sim's 15 Hz, for no longer
    than the run (a bag replayed on the same ROS domain brings other stamps)."""
    camera = m["rates_hz"]["camera"] or 0.0
    return abs(camera - 15.0) < 1.0 and 0.5 * duration <= a["camera_s"] <= duration + 1.0


def loop_timing_like(m: dict[str, Any]) -> dict[str, float]:
    """Closed-loop timing with the detector time the agent really had: its throughput when
    it could not keep up with the camera, else its image-to-detection latency."""
    hz = m["rates_hz"]["perception"] or 0.0
    camera = m["rates_hz"]["camera"] or 15.0
    default = LoopTiming()
    latency = (m["latency"]["image_to_detection_ms"]["median"] or 0.0) / 1e3
    if 0 < hz < 0.95 * camera:
        return {"detector_s": round(1.0 / hz, 4)}
    return {"detector_s": round(max(latency - default.image_delay_s, 0.0), 4)}


def check_nodes(duration: float, detector: str) -> tuple[list[str], bool]:
    """Run :data:`CHECK` through the real agent and the closed loop; one note per case."""
    notes, ok_all = [], True
    for scenario, policy in CHECK:
        for _ in range(3):  # another graph on the same ROS domain spoils a run: try again
            with tempfile.TemporaryDirectory(prefix="saccade_check_") as tmp:
                m = run_agent(scenario, policy, duration, Path(tmp) / "run")
            a = agent_figures(m)
            if plausible_agent_run(m, a, duration):
                break
            print(
                f"agent run of {scenario} looks mixed with another graph: again",
                file=sys.stderr,
                flush=True,
            )
        else:
            notes.append(f"node check {scenario}/{policy}: no clean agent run in 3 tries")
            ok_all = False
            continue
        timing = loop_timing_like(m)
        job = {
            "scenario": scenario,
            "policy": policy,
            "seed": None,
            "detector": detector,
            "duration": max(a["camera_s"], 1.0),
            "timing": timing,
        }
        r = run_job(job)
        lp = r["behaviour"]["people"]
        loop_find = {k: v["time_to_find_s"] for k, v in lp.items()}
        same_found = all(a["found"][k] == (loop_find.get(k) is not None) for k in a["found"])
        d_find = [
            abs(a["find_s"][k] - loop_find[k])
            for k in a["found"]
            if a["find_s"][k] is not None and loop_find.get(k) is not None
        ]
        d_centred = abs((a["centred"] or 0.0) - (r["centred"] or 0.0))
        ok = same_found and all(d <= CHECK_FIND_S for d in d_find) and d_centred <= CHECK_CENTRED
        ok_all &= ok
        notes.append(
            f"node check {scenario}/{policy}: {'agrees' if ok else 'DIFFERS'}; agent found "
            f"{a['find_s']} s after the scenario's start (its first frame reached the monitor "
            f"{a['first_frame_s']} s after start), "
            f"centred {a['centred']}, perception {m['rates_hz']['perception']} Hz; loop "
            f"(detector {timing['detector_s']} s/frame) found {loop_find} s, centred "
            f"{r['centred']}"
        )
        print(notes[-1], file=sys.stderr, flush=True)
    return notes, ok_all


# ----------------------------------------------------------------------------- one run folder
def write_run_dir(job: dict[str, Any], run_dir: Path, video: bool) -> dict[str, Any]:
    """One run's metrics.json (plus ``behaviour`` and ``closed_loop``), summary.png and,
    with ``video``, video.mp4 (or .gif), as the agent's run folder has them."""
    from saccade_ros.run.behaviour import behaviour_metrics
    from saccade_ros.run.closed_loop import ClosedLoop
    from saccade_ros.run.report import write_report

    loop = ClosedLoop(job_config(job))
    sink, draw = None, None
    if video:
        from saccade_ros.run.frames import compose_frame
        from saccade_ros.run.video import VideoSink

        cfg = loop.report_config
        sink = VideoSink(run_dir / "video", cfg.video_fps)
        trail: list[tuple[float, float]] = []
        slot = [loop.config.t0]  # simulated time of the next video frame

        def draw(view) -> None:
            trail.append((view.truth.pan, view.truth.tilt))
            if view.stamp < slot[0]:
                return
            caption = f"t={view.stamp - loop.config.t0:5.1f}s  {job['policy']}  (simulated)"
            frame = compose_frame(
                view.image,
                view.detections,
                view.belief,
                np.array(trail[-150:]),
                cfg,
                caption,
                view.truth,
                labels={0: "person"},
            )
            while slot[0] <= view.stamp:  # one frame per slot: the video runs in sim time
                sink.write(frame)
                slot[0] += 1.0 / cfg.video_fps

    run_dir.mkdir(parents=True, exist_ok=True)
    run = loop.run(draw)
    metrics = write_report(run.samples, run.report_config, run_dir)
    metrics["behaviour"] = behaviour_metrics(run.samples, run.report_config, run.geometry)
    metrics["closed_loop"] = {**job, "stats": run.stats}
    if sink is not None:
        path = sink.close()
        metrics["video"] = None if path is None else path.name
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2, default=str) + "\n")
    return metrics


# ----------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="1 seed, 30 s runs")
    p.add_argument("--seeds", type=int, help="world seeds 0..N-1 (default 3; --quick 1)")
    p.add_argument("--duration", type=float, help="simulated s per run (default 60; --quick 30)")
    p.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), metavar="NAME")
    p.add_argument("--policies", nargs="+", default=list(POLICIES), choices=list(POLICIES))
    p.add_argument("--workers", type=int, default=2, help="parallel runs (default 2)")
    p.add_argument(
        "--detector",
        default="model",
        choices=["model", "truth"],
        help="model = the profile's detector (SSD); truth = ground-truth stand-in"
        " (fast, for development: not a result)",
    )
    p.add_argument(
        "--params",
        nargs="+",
        default=[],
        metavar="NODE.PARAM:=VALUE",
        help="overrides for every run, as saccade-agent --params takes them"
        " (aif_planner.track_preference:=3, a YAML file)",
    )
    p.add_argument("--no-save", action="store_true", help="print only, write nothing")
    p.add_argument(
        "--runs-file", type=Path, help="also write every run's figures to this JSON file"
    )
    p.add_argument(
        "--from-runs", type=Path, help="summarise the runs of a --runs-file instead of running them"
    )
    p.add_argument(
        "--check-nodes",
        action="store_true",
        help="also run a few scenarios through saccade-agent and compare",
    )
    p.add_argument("--check-duration", type=float, default=40.0, help="s per agent run")
    p.add_argument(
        "--no-suite",
        action="store_true",
        help="with --check-nodes: only the check, its notes into the saved result",
    )
    p.add_argument("--run-dir", type=Path, help="write one run's folder here and stop")
    p.add_argument("--scenario", default="one_person", help="with --run-dir")
    p.add_argument("--policy", default="default", choices=list(POLICIES), help="with --run-dir")
    p.add_argument("--seed", type=int, default=None, help="with --run-dir (default: scenario's)")
    p.add_argument("--video", action="store_true", help="with --run-dir: write the video too")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    mode = QUICK if args.quick else FULL
    args.seeds = args.seeds or mode["seeds"]
    args.duration = args.duration or mode["duration"]
    if args.run_dir is not None:
        job = {
            "scenario": args.scenario,
            "policy": args.policy,
            "seed": args.seed,
            "duration": args.duration,
            "detector": args.detector,
            "params": tuple(args.params),
        }
        m = write_run_dir(job, args.run_dir, args.video)
        print(json.dumps({"behaviour": m["behaviour"], "targets": m["targets"]}, indent=1))
        print(args.run_dir)
        return 0
    notes: list[str] = []
    rows: list[dict[str, Any]] = []
    wall = time.monotonic()
    if not args.no_suite:
        if args.from_runs is not None:
            saved = json.loads(args.from_runs.read_text())
            runs, wall_s = saved["runs"], saved["wall_s"]
            args.seeds, args.duration = saved["seeds"], saved["duration"]
        else:
            runs = run_all(jobs_for(args), args.workers)
            wall_s = time.monotonic() - wall
        if args.runs_file is not None:
            args.runs_file.write_text(
                json.dumps(
                    {"runs": runs, "wall_s": wall_s, "seeds": args.seeds, "duration": args.duration}
                )
                + "\n"
            )
        rows = summarise(runs, args.scenarios, args.policies)
        same = sorted({(r["policy"], r["same_as"]) for r in runs if r["policy"] != r["same_as"]})
        print(bench_results.markdown_table(COLUMNS, rows))
        targets = check_targets(rows)
        for name, met, figures in targets:
            word = "n/a" if met is None else "met" if met else "MISSED"
            print(f"target {word}: {name}" + (f" ({figures})" if figures else ""))
        timing = LoopTiming()
        notes += [
            f"closed loop in simulated time: {len(runs)} runs ({args.seeds} seed(s) x "
            f"{args.duration:g} s per scenario and policy), {args.workers} worker processes, "
            f"{wall_s / 60:.0f} min wall in all",
            f"detector: {DETECTOR_WORDS[args.detector]}; "
            f"{timing.detector_s} s per frame, image delay {timing.image_delay_s} s, the sim "
            "camera's 15 Hz frames, 30 Hz joint states, 50 ms command latency",
            *([f"overrides on every run: {' '.join(args.params)}"] if args.params else []),
            "default = the sim profile's planner as configured; search/track = its mode; "
            "raster = every fixation 0.5 s; centre_on_detection = raster until a person, "
            "then its box centre (back to raster after 1.5 s without)",
            "found = people found / people x seeds; time to find = median s from a person's "
            "appearance to its first detection (a person never found counts the rest of the "
            "run); in view / centred = mean fraction of frames; "
            "re-find = median s from leaving the image to the next detection; ghost boxes = "
            "boxes of frames captured while moving overlapping no person; ceiling = fraction "
            "of time in the top grid row",
            *(
                f"{a} has the same settings as {b} (the profile's planner): run once, both rows"
                for a, b in same
            ),
            f"heat table: [function.png]({bench_results.machine_info()['id']}/function.png)",
            *(
                f"target {'n/a' if met is None else 'met' if met else 'MISSED'}: {name}"
                + (f" ({figures})" if figures else "")
                for name, met, figures in targets
            ),
        ]
    ok = True
    if args.check_nodes:
        check_notes, ok = check_nodes(args.check_duration, args.detector)
        notes += check_notes
    if args.no_save:
        return 0 if ok else 1
    if args.no_suite:
        prev = bench_results.latest(REPO, BENCHMARK)
        if prev is None:
            print("no saved function result to add the check to", file=sys.stderr)
            return 2
        rows = prev["rows"]
        when = time.strftime("%Y-%m-%d", time.gmtime())
        notes = [n for n in prev["notes"] if not n.startswith("node check")] + [
            f"node check ({bench_results.command_line(None, REPO)}, {when}):",
            *notes,
        ]
    doc = bench_results.Results(
        BENCHMARK,
        "Function: finding, centring, following (closed loop, simulated time)",
        COLUMNS,
        rows,
        notes,
    )
    if args.no_suite:  # the rows are the saved suite's: keep its command and date
        doc.command, doc.date = prev["command"], prev["date"]
    path = bench_results.write_results(doc, REPO)
    if rows:
        plot_heat(rows, path.with_suffix(".png"), SCENARIOS, list(POLICIES))
    print(f"wrote {path.relative_to(REPO)}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
