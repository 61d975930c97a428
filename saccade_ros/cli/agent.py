"""``saccade-agent``: start camera, detector and planner, watch them, record, write a run folder."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import logging
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import yaml

from saccade_ros.cli.environment import (
    agent_env,
    child_env,
    own_shm_files,
    remove_leftover_shm,
    remove_orphaned_shm,
)
from saccade_ros.cli.live_view import add_view_arguments, open_view, status_document
from saccade_ros.cli.status import StatusLine
from saccade_ros.params_spec import defaults
from saccade_ros.profiles import (
    ProfileError,
    add_profile_arguments,
    load_profile,
    node_params,
)
from saccade_ros.run.bag import BagWriter
from saccade_ros.run.report import ReportConfig
from saccade_ros.run.supervisor import ChildSpec, RestartPolicy, Supervisor

_log = logging.getLogger("saccade_agent")

#: The agent's nodes in start order: (node name, module, class in single-process mode).
NODES: tuple[tuple[str, str, str], ...] = (
    ("camera_driver", "saccade_ros.nodes.camera_driver", "CameraDriverNode"),
    ("yolo_detector", "saccade_ros.nodes.yolo_detector", "YoloDetectorNode"),
    ("aif_planner", "saccade_ros.nodes.aif_planner", "AifPlannerNode"),
)

#: ``--remap`` rules: ``[node:]from:=to`` with ROS names on both sides.
_REMAP = re.compile(r"^(?:(?P<node>[A-Za-z_]\w*):)?(?P<src>[~/\w{}]+):=(?P<dst>[~/\w{}]+)$")


def selected_nodes(nodes: str | None, camera: str) -> tuple[tuple[str, str, str], ...]:
    """The entries of :data:`NODES` to start, in start order, from ``--nodes`` (a comma
    list, None for all) and ``--camera`` (``external``: no ``camera_driver``).

    Raises
    ------
    ValueError
        An unknown or repeated name, an empty list, or ``camera_driver`` with ``--camera
        external``.
    """
    known = [name for name, _, _ in NODES]
    if nodes is None:
        wanted = [n for n in known if not (camera == "external" and n == "camera_driver")]
    else:
        wanted = [n.strip() for n in nodes.split(",") if n.strip()]
        unknown = [n for n in wanted if n not in known]
        if unknown or not wanted or len(set(wanted)) != len(wanted):
            raise ValueError(
                f"--nodes {nodes!r}: give a comma-separated list of distinct nodes out of "
                f"{','.join(known)}"
            )
        if camera == "external" and "camera_driver" in wanted:
            raise ValueError("--camera external does not start camera_driver; drop it from --nodes")
    return tuple(entry for entry in NODES if entry[0] in wanted)


def check_remaps(rules: Sequence[str]) -> list[str]:
    """Check ``--remap`` rules (``image_raw:=/my_cam/image_raw``, optionally with a node
    prefix, ``aif_planner:joint_states:=/robot/joint_states``); return them unchanged.

    Raises
    ------
    ValueError
        A malformed rule, or one of the special names (``__ns``, ``__node``): the namespace
        is ``--namespace``, and every node keeps its own name.
    """
    for rule in rules:
        m = _REMAP.match(rule)
        if m is None:
            raise ValueError(
                f"--remap {rule!r} is not FROM:=TO (e.g. image_raw:=/my_cam/image_raw, or "
                "aif_planner:joint_states:=/my_robot/joint_states)"
            )
        if m["src"].startswith("__"):
            raise ValueError(f"--remap {rule!r}: use --namespace for the namespace")
    return list(rules)


def monitor_remaps(rules: Sequence[str]) -> list[str]:
    """The rules the monitor gets: every rule without its node prefix (the monitor listens
    to what the detector and the planner read and write; the first matching rule wins)."""
    return [_REMAP.sub(r"\g<src>:=\g<dst>", rule) for rule in rules]


def remap_ros_args(rules: Sequence[str]) -> list[str]:
    """``["--ros-args", "-r", rule, ...]``: a node's own ``cli_args`` ([] without rules)."""
    return ["--ros-args", *(x for rule in rules for x in ("-r", rule))] if rules else []


def report_config_from_params(params: dict[str, Any]) -> ReportConfig:
    """The grid (range and K x L blocks, for drawing) and the settle rule (for counting ghost
    boxes), from the planner's parameters (the range else from the camera's)."""
    kw: dict[str, Any] = {}
    planner_defaults: dict[str, Any] = {}
    grid: Callable[[dict[str, Any]], Any] | None = None
    with contextlib.suppress(ImportError):
        from saccade_ros.nodes.aif_planner import PARAMETERS, configs_from_parameters

        planner_defaults, grid = defaults(PARAMETERS), configs_from_parameters
    planner = {**planner_defaults, **node_params(params, "aif_planner")}
    for p in (planner, node_params(params, "camera_driver")):
        for name in ("pan_min", "pan_max", "tilt_min", "tilt_max"):
            if name not in kw and isinstance(p.get(name), int | float):
                kw[name] = float(p[name])
    for name in ("settle_tolerance", "velocity_tolerance", "dwell_time"):
        if isinstance(planner.get(name), int | float):
            kw[name] = float(planner[name])
    if grid is not None:
        with contextlib.suppress(ValueError, KeyError, TypeError):  # the planner says why
            geo = grid(planner)[0]
            kw["grid_k"], kw["grid_l"] = geo.K, geo.L
    try:
        return ReportConfig(**kw)
    except ValueError:
        return ReportConfig()


def image_reliability(params: dict[str, Any], started: Sequence[tuple[str, str, str]]) -> str:
    """The reliability the monitor (and the recorder) subscribe ``image_raw`` with:
    camera_driver's ``image_reliability`` when the agent starts it, else ``best_effort``
    (an external camera's QoS is unknown; best effort matches every publisher)."""
    if "camera_driver" not in {name for name, _, _ in started}:
        return "best_effort"
    from saccade_ros.nodes.camera_driver import PARAMETERS as CAMERA_PARAMETERS

    camera = {**defaults(CAMERA_PARAMETERS), **node_params(params, "camera_driver")}
    return str(camera["image_reliability"])


def planner_joints(params: dict[str, Any]) -> tuple[str, str]:
    """aif_planner's ``pan_joint`` and ``tilt_joint`` (the joint names the monitor decodes
    joint_states and pan_tilt_cmd with)."""
    from saccade_ros.nodes.aif_planner import PARAMETERS as PLANNER_PARAMETERS

    planner = {**defaults(PLANNER_PARAMETERS), **node_params(params, "aif_planner")}
    return str(planner["pan_joint"]).strip(), str(planner["tilt_joint"]).strip()


# --- command line ----------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The ``saccade-agent`` command line."""
    p = argparse.ArgumentParser(
        prog="saccade-agent",
        description="Run the saccade agent (camera_driver, yolo_detector, aif_planner) and "
        "write a run folder with a video, metrics.json and a summary plot.",
    )
    add_profile_arguments(p)
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="stop by itself after this many seconds (default: until Ctrl-C)",
    )
    p.add_argument(
        "--single-process",
        action="store_true",
        help="all nodes in this process on one executor (lowest memory)",
    )
    p.add_argument(
        "--record",
        default=None,
        metavar="BAG",
        help="record all topics into a rosbag2 MCAP bag (run.mcap -> run/run.mcap)",
    )
    p.add_argument("--run-dir", default=None, help="run folder (default runs/<timestamp>)")
    p.add_argument("--namespace", default="/saccade", help="namespace of the nodes")
    p.add_argument(
        "--nodes",
        default=None,
        metavar="LIST",
        help="comma-separated nodes to start, e.g. yolo_detector,aif_planner against your own "
        "camera driver (default: camera_driver,yolo_detector,aif_planner)",
    )
    p.add_argument(
        "--camera",
        choices=("driver", "external"),
        default="driver",
        help="external: your own camera driver publishes image_raw and joint_states, so "
        "camera_driver is not started (default driver)",
    )
    p.add_argument(
        "--remap",
        action="append",
        nargs="+",
        default=[],
        metavar="FROM:=TO",
        help="topic remapping for every started node and the monitor, e.g. "
        "image_raw:=/my_cam/image_raw (node:from:=to for one node); repeatable",
    )
    p.add_argument(
        "--isolated",
        action="store_true",
        help="run on a free ROS_DOMAIN_ID of its own instead of yours (0 when unset)",
    )
    p.add_argument(
        "--executor",
        choices=("per-node", "multi"),
        default="per-node",
        help="nodes in this process: one SingleThreadedExecutor thread per node (default), or "
        "all on one MultiThreadedExecutor",
    )
    p.add_argument("--no-video", action="store_true", help="skip the video (saves CPU)")
    add_view_arguments(p, "--view", "--view-host")
    p.add_argument(
        "--status-interval",
        type=float,
        default=None,
        help="seconds between status lines (default 0.5 on a TTY, 5 otherwise)",
    )
    p.add_argument(
        "--camera-wait",
        type=float,
        default=180.0,
        metavar="SECONDS",
        help="restart a camera_driver whose camera does not answer (exit 3) for this long "
        "before giving it up (default 180: a camera booting or rejoining Wi-Fi)",
    )
    p.add_argument(
        "--max-restarts",
        type=int,
        default=5,
        help="give a crashing node up after this many failures within 60 s",
    )
    return p


class _StopFlag:
    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: int | None = None

    def __call__(self, signum: int, frame: object) -> None:
        self.signal = signum
        self.event.set()


def say(msg: str) -> None:
    """Tell the user something on stderr (the CLI's voice; stdout carries the run folder)."""
    print(f"saccade-agent: {msg}", file=sys.stderr, flush=True)


def run(argv: Sequence[str] | None = None) -> int:
    """Run the agent; return the exit code (0, or 2 for bad arguments, 1 when a node gave up)."""
    args = build_parser().parse_args(argv)
    try:
        profile, overrides, params = load_profile(args)
    except ProfileError as exc:
        print(f"saccade-agent: {exc}", file=sys.stderr)
        return 2
    if args.duration is not None and not args.duration > 0:
        print("saccade-agent: --duration must be > 0 seconds", file=sys.stderr)
        return 2
    if not args.camera_wait >= 0:
        print("saccade-agent: --camera-wait must be >= 0 seconds", file=sys.stderr)
        return 2
    try:
        started = selected_nodes(args.nodes, args.camera)
        remaps = check_remaps([x for group in args.remap for x in group])
    except ValueError as exc:
        print(f"saccade-agent: {exc}", file=sys.stderr)
        return 2
    run_dir = Path(args.run_dir or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S"))
    run_dir.mkdir(parents=True, exist_ok=True)
    params_file = run_dir / "params.yaml"
    params_file.write_text(
        f"# profile {profile} with overrides {overrides}\n" + yaml.safe_dump(params)
    )
    users_domain = os.environ.get("ROS_DOMAIN_ID", "").strip()
    env = agent_env(run_dir, isolated=args.isolated)
    logging.basicConfig(level=logging.INFO, format="saccade-agent: %(message)s")
    domain_from = "yours" if users_domain else "unset: ROS's default"
    if args.isolated:
        domain_from = "--isolated"
    say(
        f"profile {profile}; ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} ({domain_from}) "
        f"discovery={env['ROS_AUTOMATIC_DISCOVERY_RANGE']}; run folder {run_dir}"
    )
    say(
        f"nodes {','.join(name for name, _, _ in started)}"
        + (f"; remapping {' '.join(remaps)}" if remaps else "")
    )

    started_wall = time.time()
    orphaned = remove_orphaned_shm()
    if orphaned:
        say(f"removed {len(orphaned)} Fast DDS files from /dev/shm that no process holds")
    view = None
    if args.view is not None:
        try:
            view = open_view(args.view, args.view_host, say)
        except OSError as exc:
            where = f"{args.view_host}:{args.view}"
            say(f"cannot serve the live view on {where}: {exc.strerror or exc}")
            return 2
    bag = None
    if args.record:
        try:
            bag = BagWriter(args.record)
        except (FileExistsError, OSError) as exc:
            say(str(exc))
            return 2
        say(f"recording into {bag.bag_dir}")
    stop = _StopFlag()
    old_handlers = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    # ROS is loaded only once the arguments are good (a bad one is answered at once)
    import rclpy
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from saccade_ros.cli.monitor import MonitorNode

    ros_args = ["--ros-args", "--params-file", str(params_file), "-r", f"__ns:={args.namespace}"]
    remap_flags = [x for rule in remaps for x in ("-r", rule)]  # each child's, after ros_args
    sup: Supervisor | None = None
    nodes: list[Any] = []
    exit_code = 0
    # never sys.argv: rcl would read the agent's own FROM:=TO arguments as global remappings
    rclpy.init(
        args=[sys.argv[0], *(ros_args if args.single_process else [])],
        signal_handler_options=SignalHandlerOptions.NO,
    )
    nodes_in_proc = args.single_process
    per_node = args.executor == "per-node"
    shared = None if per_node else MultiThreadedExecutor(num_threads=4 if nodes_in_proc else 2)
    executors: list[Any] = []

    def add(node: Any) -> None:
        ex = SingleThreadedExecutor() if per_node else shared
        ex.add_node(node)
        if ex not in executors:
            executors.append(ex)

    spin_threads: list[threading.Thread] = []
    stop_spin = threading.Event()
    monitor = None
    try:
        cfg = report_config_from_params(params)
        monitor = MonitorNode(
            cfg,
            run_dir,
            args.namespace,
            bag,
            video=not args.no_video,
            image_reliability=image_reliability(params, started),
            joints=planner_joints(params),
            cli_args=remap_ros_args(monitor_remaps(remaps)) or None,
            view=view,
        )
        add(monitor)
        if view is not None:
            view.status = lambda: status_document(
                monitor,
                time.time() - monitor.samples.t0,
                sum(sup.restarts(n) for n in sup.names) if sup else 0,
                given_up=sup.given_up() if sup else [],
                run_dir=str(run_dir.resolve()),
            )
        if args.single_process:
            node_kw = {"cli_args": remap_ros_args(remaps)} if remaps else {}
            for name, module, cls in started:
                try:
                    node = getattr(importlib.import_module(module), cls)(
                        namespace=args.namespace, **node_kw
                    )
                except Exception as exc:  # a bad parameter: say which node and why, then stop
                    say(f"{name} failed to start: {exc}")
                    exit_code = 1
                    break
                nodes.append(node)
                add(node)
                say(f"{name} running in-process")
        else:
            from saccade_ros.ros.runner import DEVICE_UNAVAILABLE_EXIT

            # a camera that does not answer yet (booting, rejoining Wi-Fi) is waited for
            camera_policy = RestartPolicy(
                max_failures=args.max_restarts,
                window_s=60.0,
                wait_exit_codes=frozenset({DEVICE_UNAVAILABLE_EXIT}),
                wait_for_s=args.camera_wait,
            )
            specs = [
                ChildSpec(
                    name,
                    (sys.executable, "-m", module, *ros_args, *remap_flags),
                    env=child_env(name, env),
                    log_path=run_dir / "logs" / f"{name}.log",
                    policy=camera_policy if name == "camera_driver" else None,
                )
                for name, module, _ in started
            ]
            policy = RestartPolicy(max_failures=args.max_restarts, window_s=60.0)
            sup = Supervisor(specs, policy)
            for ev in sup.start():
                say(ev.message)
        if exit_code == 0:
            for i, ex in enumerate(executors):
                t = threading.Thread(
                    target=_spin, args=(ex, stop_spin), name=f"executor-{i}", daemon=True
                )
                t.start()
                spin_threads.append(t)
            exit_code = _main_loop(args, sup, monitor, stop, say)
    finally:
        # Shutting down is bounded by the supervisor's timeouts; further signals are ignored
        # so that a second Ctrl-C cannot leave children behind.
        for s in old_handlers:
            signal.signal(s, signal.SIG_IGN)
        if view is not None:
            view.close()
        if sup is not None:
            say("stopping nodes")
            codes = sup.stop()
            if monitor is not None:
                monitor.samples.events.append({"stop_exit_codes": codes})
        stop_spin.set()
        for t in spin_threads:
            t.join(timeout=10.0)
        for ex in executors:
            _drain(ex)
            ex.shutdown(timeout_sec=5.0)
        if monitor is not None:
            if sup is not None:
                monitor.samples.events.append(
                    {
                        "restarts": {n: sup.restarts(n) for n in sup.names},
                        "given_up": sup.given_up(),
                    }
                )
            metrics = monitor.finish()
            metrics["mode"] = "single-process" if args.single_process else "multi-process"
            metrics["bag"] = None if bag is None else str(bag.bag_dir)
            (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        if bag is not None:
            bag.close()
            say(f"bag: {bag.bag_dir} ({bag.count} messages)")
        for node in [*nodes, monitor]:
            if node is not None:
                with contextlib.suppress(Exception):
                    node.destroy_node()
        own_shm = own_shm_files()
        rclpy.try_shutdown()
        # Our own participant's segments are released only now. Remove what we (or our
        # children) used that nobody holds.
        seen = own_shm | (sup.shm_seen if sup is not None else set())
        removed = remove_leftover_shm(started_wall, seen)
        if removed:
            say(f"removed {len(removed)} stale Fast DDS files from /dev/shm")
        for s, h in old_handlers.items():
            signal.signal(s, h)
    print(run_dir.resolve(), flush=True)
    return exit_code


def _spin(executor: Any, stop_spin: threading.Event) -> None:
    """Spin until told to stop; a failing callback is logged, not fatal to the other nodes."""
    while not stop_spin.is_set():
        try:
            executor.spin_once(timeout_sec=0.1)
        except Exception as exc:  # a node callback raised: keep the rest of the agent running
            _log.error("callback failed: %r", exc)


def _drain(executor: Any) -> None:
    """Wait for callbacks already handed to the executor's thread pool, fetch their errors.

    rclpy's ``MultiThreadedExecutor.shutdown()`` (Jazzy 7.1) does not wait for them, and
    destroying nodes under running callbacks raises in those threads.
    """
    pool = getattr(executor, "_executor", None)
    if pool is not None:
        pool.shutdown(wait=True)
    for fut in list(getattr(executor, "_futures", [])):
        if fut.done():
            with contextlib.suppress(Exception):
                fut.result()


def _main_loop(args, sup: Supervisor | None, monitor, stop: _StopFlag, say) -> int:
    """Until the duration is up or a signal came: relay the supervisor's events, show the
    status line; return 1 when a node was given up, else 0."""
    status = StatusLine()
    interval = args.status_interval or status.default_interval()
    t0 = time.monotonic()
    next_status = t0 + interval
    code = 0
    while not stop.event.is_set():
        now = time.monotonic()
        if args.duration is not None and now - t0 >= args.duration:
            break
        if sup is not None:
            for ev in sup.poll():
                status.end()
                say(ev.message)
                monitor.samples.events.append(
                    {
                        "t": round(time.time() - monitor.samples.t0, 3),
                        "kind": ev.kind,
                        "node": ev.name,
                        "message": ev.message,
                    }
                )
            if sup.given_up() and len(sup.given_up()) == len(sup.names):
                say("every node gave up; stopping")
                code = 1
                break
        if now >= next_status:
            restarts = sum(sup.restarts(n) for n in sup.names) if sup else 0
            status.show(monitor.live_status().line(now - t0, restarts))
            next_status = now + interval
        stop.event.wait(0.1)
    status.end()
    if stop.signal is not None:
        say(f"received {signal.Signals(stop.signal).name}; shutting down")
    if sup is not None and sup.given_up():
        code = 1
        say(f"gave up on: {', '.join(sup.given_up())} (see {Path(args.run_dir or 'runs')}/logs)")
    return code


def main(argv: Sequence[str] | None = None) -> None:
    """Console-script entry point ``saccade-agent``."""
    sys.exit(run(argv))


if __name__ == "__main__":
    main()
