#!/usr/bin/env python3
"""Planner benchmark: per-step latency and peak RSS of each backend against jitted pymdp.

For 6x4/3x3, 10x10/3x3 and 16x12/5x3 in search and track mode, every implementation runs
in a fresh process (so peak RSS is its own): warm-up steps, then timed steps of
infer_states + infer_policies (our backends: one ``backend.step``; pymdp 1.0.4: its jitted
``infer_states`` and ``infer_policies`` on the same model, ``block_until_ready``). Prints
median and p90 latency, the speed-up against pymdp measured in the same run, and peak RSS.
A last row measures the aif_planner node process (rclpy + node + numpy planner).

    python scripts/bench_planner.py            # full table (several minutes on 2 cores)
    python scripts/bench_planner.py --quick    # fewer steps, no pymdp on 16x12

The rows go to ``benchmarks/<machine>/planner.json`` and ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from saccade_ros.bench import measure  # noqa: E402

GRIDS = [(6, 4, 3, 3), (10, 10, 3, 3), (16, 12, 5, 3)]
IMPLS = ["numpy", "jax", "onnx", "pymdp"]


def _scene(K: int, L: int, seed: int = 0) -> dict[int, float]:
    rng = np.random.default_rng(seed)
    blocks = rng.choice(K * L, size=max(2, K * L // 10), replace=False)
    return {int(b): float(rng.uniform(0.2, 0.95)) for b in blocks}


def worker(impl: str, K: int, L: int, W: int, H: int, mode: str, warmup: int, steps: int) -> dict:
    """Measure one implementation in this (fresh) process."""
    sys.path.insert(0, str(REPO / "test"))
    from saccade_ros.geometry import GridGeometry
    from saccade_ros.planning.agent import Agent
    from saccade_ros.planning.model import PlannerConfig

    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, K, L, W, H)
    scene = _scene(K, L)
    table = g.fov_blocks()

    def conf(fix: int) -> np.ndarray:
        return np.array([scene.get(int(b), 0.0) if b >= 0 else 0.0 for b in table[fix]])

    backend = "numpy" if impl in ("pymdp", "node") else impl
    cfg = PlannerConfig(mode=mode, backend=backend, hit_rate=0.9, false_alarm_rate=0.05)
    times = []
    fixation = 0
    if impl == "pymdp":
        import jax
        from planning_reference import PymdpReference

        ref = PymdpReference(Agent(g, cfg).model)
        rng = np.random.default_rng(1)
        for i in range(warmup + steps):
            obs = ref.observation(fixation, conf(fixation))
            t0 = time.perf_counter()
            qs, q_pi, neg_efe = ref.infer(obs)
            jax.block_until_ready((qs, neg_efe))
            dt = time.perf_counter() - t0
            if i >= warmup:
                times.append(dt)
            choice = ref.advance(qs, q_pi)
            fixation = choice if rng.random() < 0.7 else int(rng.integers(K * L))
    elif impl == "node":
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 200)))
        import rclpy
        from rclpy.parameter import Parameter

        from saccade_ros.nodes.aif_planner import AifPlannerNode

        rclpy.init()
        overrides = [
            Parameter("pan_min", value=-1.0),
            Parameter("pan_max", value=1.0),
            Parameter("tilt_min", value=0.0),
            Parameter("tilt_max", value=1.0),
            Parameter("grid_k", value=K),
            Parameter("grid_l", value=L),
            Parameter("fov_w", value=W),
            Parameter("fov_h", value=H),
            Parameter("mode", value=mode),
        ]
        node = AifPlannerNode(parameter_overrides=overrides)
        for i in range(warmup + steps):
            t0 = time.perf_counter()
            fixation = node.agent.step(fixation, conf(fixation))
            if i >= warmup:
                times.append(time.perf_counter() - t0)
        node.destroy_node()
        rclpy.try_shutdown()
    else:  # one backend step (infer_states + infer_policies), as saccade-deploy times it
        stages = measure.time_planner(g, cfg, warmup, steps)
        times = [t / 1e3 for t in stages["inference"]]
    ms = np.array(times) * 1e3
    return {
        "impl": impl,
        "grid": f"{K}x{L}/{W}x{H}",
        "mode": mode,
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "peak_rss_mb": measure.peak_rss_mb(),
        "steps": len(ms),
    }


def run_fresh(impl: str, grid: tuple[int, ...], mode: str, warmup: int, steps: int) -> dict:
    """Run ``worker`` in a fresh interpreter and parse its JSON line."""
    cmd = [sys.executable, __file__, "--worker", impl, *map(str, grid), mode,
           "--warmup", str(warmup), "--steps", str(steps)]  # fmt: skip
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bench_planner_roslog_"))
    out = measure.run_worker(cmd, env, timeout=1800)
    if "error" in out:
        raise RuntimeError(f"{impl} {grid} {mode} failed:\n{out['error']}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker", nargs=6, metavar=("IMPL", "K", "L", "W", "H", "MODE"))
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--pymdp-steps", type=int, default=40)
    ap.add_argument("--quick", action="store_true", help="fewer steps, skip pymdp on 16x12")
    ap.add_argument("--no-save", action="store_true", help="print only, write no results file")
    args = ap.parse_args()
    if args.worker:
        impl, K, L, W, H, mode = args.worker
        print(json.dumps(worker(impl, int(K), int(L), int(W), int(H), mode, args.warmup,
                                args.steps)))  # fmt: skip
        return
    steps = 50 if args.quick else args.steps
    rows = []
    from saccade_ros.bench import results as bench_results

    cpu = bench_results.machine_info()
    print(f"# planner benchmark {time.strftime('%Y-%m-%d', time.gmtime())} on {cpu['cpu']}")
    header = (
        "| grid | mode | implementation | median ms | p90 ms | speed-up vs pymdp | peak RSS MB |"
    )
    print(header)
    print("|---|---|---|---|---|---|---|")
    for grid in GRIDS:
        for mode in ("search", "track"):
            results = {}
            for impl in IMPLS:
                if impl == "pymdp" and args.quick and grid[0] >= 16:
                    continue
                n = args.pymdp_steps if impl == "pymdp" else steps
                results[impl] = run_fresh(impl, grid, mode, 3 if impl == "pymdp" else 10, n)
            base = results.get("pymdp")
            for impl, r in results.items():
                ratio = f"{base['median_ms'] / r['median_ms']:.0f}x" if base else "n/a"
                if impl == "pymdp":
                    ratio = "1x"
                cells = [r["grid"], mode, impl, f"{r['median_ms']:.3f}", f"{r['p90_ms']:.3f}",
                         ratio, f"{r['peak_rss_mb']:.0f}"]  # fmt: skip
                print("| " + " | ".join(cells) + " |", flush=True)
                speedup = base["median_ms"] / r["median_ms"] if base else None
                rows.append({**r, "speedup_vs_pymdp": speedup})
    node = run_fresh("node", GRIDS[-1], "search", 10, steps)
    print(f"| {node['grid']} | search | aif_planner node process (numpy) | {node['median_ms']:.3f}"
          f" | {node['p90_ms']:.3f} | - | {node['peak_rss_mb']:.0f} |")  # fmt: skip
    rows.append({**node, "impl": "aif_planner node (numpy)"})
    if args.no_save:
        return
    doc = bench_results.Results(
        benchmark="planner",
        title="Planner step latency and memory against pymdp",
        columns=[
            ("grid", "grid K x L / FOV"),
            ("mode", "mode"),
            ("impl", "implementation"),
            ("median_ms", "median ms"),
            ("p90_ms", "p90 ms"),
            ("speedup_vs_pymdp", "speed-up vs pymdp"),
            ("peak_rss_mb", "peak RSS MB"),
        ],
        rows=rows,
        notes=[
            "one step = infer_states + infer_policies; each implementation in a fresh process",
            "pymdp = inferactively-pymdp, jitted, same generative model, measured in the same run",
        ],
    )
    print(f"wrote {bench_results.write_results(doc, REPO).relative_to(REPO)}")


if __name__ == "__main__":
    main()
