"""Measuring one detector or planner backend: stage times, peak RSS, one fresh process each.

Shared by the benchmark scripts (``scripts/bench_detector_workers.py``,
``scripts/bench_planner.py``) and ``saccade-deploy`` (``bench/deploy_measure.py``). A
measurement runs in a fresh process so that its peak RSS is that engine's alone:
:func:`run_worker` starts one and reads its result, the last JSON line on its stdout, and its
progress lines (:func:`report_progress`) as they come. Times are milliseconds per frame or per
decision, stage by stage (``STAGES``).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

#: The stages every measurement reports, in milliseconds.
STAGES = ("pre", "inference", "post", "total")
#: A worker's progress line on stdout: ``#progress <done> <total>``.
PROGRESS_PREFIX = "#progress "

OnStep = Callable[[int, int], None]


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far (MB): ``VmHWM`` of /proc/self/status.

    Not ``getrusage``'s ``ru_maxrss``: Linux carries that over ``exec`` from the process
    image it replaces, so a worker started by a large parent would report the parent's peak.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def camera_frame(size: str) -> np.ndarray:
    """A ``WxH`` BGR camera-like frame: scikit-image's astronaut, read with OpenCV from its data
    folder without importing scikit-image (~30 MB of RSS); a fixed random texture without it."""
    import importlib.util

    import cv2

    spec = importlib.util.find_spec("skimage")
    img = None
    for loc in (spec.submodule_search_locations or []) if spec else []:
        img = cv2.imread(str(Path(loc) / "data" / "astronaut.png"), cv2.IMREAD_COLOR)
        if img is not None:
            break
    if img is None:
        img = np.random.default_rng(0).integers(0, 256, (512, 512, 3), dtype=np.uint8)
    w, h = parse_size(size)
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_LINEAR)


def parse_size(size: str) -> tuple[int, int]:
    """``"640x480"`` -> ``(640, 480)`` (width, height)."""
    try:
        w, h = (int(v) for v in str(size).lower().split("x"))
    except ValueError:
        raise ValueError(f"frame size must be WxH, e.g. 640x480, got {size!r}") from None
    if w < 1 or h < 1:
        raise ValueError(f"frame size must be positive, got {size!r}")
    return w, h


def summarise(times: Mapping[str, Sequence[float]]) -> dict[str, float]:
    """Per stage: ``<stage>_ms`` (median), ``<stage>_p90_ms`` and ``<stage>_mean_ms``."""
    out: dict[str, float] = {}
    for stage, values in times.items():
        if len(values):
            v = np.asarray(values, np.float64)
            out[f"{stage}_ms"] = float(np.median(v))
            out[f"{stage}_p90_ms"] = float(np.percentile(v, 90))
            out[f"{stage}_mean_ms"] = float(v.mean())
    return out


def time_detector(
    detector,
    frame: np.ndarray,
    encoding: str,
    warmup: int,
    runs: int,
    on_step: OnStep | None = None,
) -> dict[str, list[float]]:
    """``warmup`` untimed then ``runs`` timed :meth:`Detector.detect` calls on ``frame``.

    Returns
    -------
    times : dict stage -> list of float
        Milliseconds per frame of ``pre`` (letterbox), ``inference``, ``post`` (decoding)
        and ``total`` (the whole call, timed around it), and ``cpu``: the CPU time of this
        process (all its threads) during the call, so ``cpu / total`` is how many cores the
        detector keeps busy while it runs.
    """
    times: dict[str, list[float]] = {s: [] for s in (*STAGES, "cpu")}
    n = warmup + runs
    for i in range(n):
        c0, t0 = time.process_time(), time.perf_counter()
        _, t = detector.detect(frame, encoding)
        total = (time.perf_counter() - t0) * 1e3
        cpu = (time.process_time() - c0) * 1e3
        if i >= warmup:
            values = (t.preprocess_ms, t.run_ms, t.postprocess_ms, total, cpu)
            for stage, v in zip((*STAGES, "cpu"), values, strict=True):
                times[stage].append(float(v))
        if on_step:
            on_step(i + 1, n)
    return times


def scene_detections(geometry, pose: tuple[float, float], targets: np.ndarray):
    """The boxes a detector would report at ``pose`` for people standing at ``targets``.

    ``targets`` is ``(M, 3)``: pan, tilt (rad) and score of each person; a person is a box of
    a tenth of the image width and a third of its height, centred where the camera at
    ``pose`` sees it (``geometry.hfov``/``vfov``), class 0; each has a class-2 distractor beside
    it. Returns :class:`~saccade_ros.detections.Detections` in normalised coordinates.
    """
    from saccade_ros.detections import Detections

    pan, tilt = pose
    x = 0.5 - (targets[:, 0] - pan) / geometry.hfov  # image x grows with decreasing pan
    y = 0.5 + (targets[:, 1] - tilt) / geometry.vfov  # image y grows with tilt (down)
    seen = (x > 0.0) & (x < 1.0) & (y > 0.0) & (y < 1.0)
    cx = np.concatenate([x[seen], x[seen] + 0.12])
    cy = np.concatenate([y[seen], y[seen]])
    half = np.array([0.05, 0.15])
    xyxy = np.stack([cx - half[0], cy - half[1], cx + half[0], cy + half[1]], axis=1)
    score = np.concatenate([targets[seen, 2], targets[seen, 2] * 0.8])
    cls = np.concatenate([np.zeros(seen.sum(), np.int32), np.full(seen.sum(), 2, np.int32)])
    return Detections(xyxy.astype(np.float32), score.astype(np.float32), cls)


def time_planner(
    geometry, config, warmup: int, steps: int, seed: int = 0, on_step: OnStep | None = None
) -> dict[str, list[float]]:
    """Time the planner's decision on one detection message, stage by stage.

    Each step takes the boxes of a fixed scene (:func:`scene_detections`, a few people at
    random blocks) seen from the current fixation, as ``planning/evidence.py`` does:

    - ``pre``: the boxes into the model: clean-up (``clean_detections``), the nearest
      fixation and the per-cell confidence at the pose of capture (``cell_confidence``);
    - ``inference``: one backend step, ``infer_states`` (+ the prediction) and
      ``infer_policies``; the numpy backend also reports them apart as ``states`` and
      ``policies`` (jax and ONNX run them as one compiled graph);
    - ``post``: ``select_action`` (the next fixation);
    - ``total``: the three together.

    Parameters
    ----------
    geometry : GridGeometry
    config : PlannerConfig
        Its ``backend`` is the implementation measured.
    warmup, steps : int
        Untimed, then timed decisions.
    """
    from saccade_ros.planning.backends import make_backend
    from saccade_ros.planning.control import infer_policies, select_action
    from saccade_ros.planning.evidence import clean_detections
    from saccade_ros.planning.inference import infer_states, predict_states
    from saccade_ros.planning.model import build_model

    model = build_model(geometry, config)
    backend = make_backend(model)
    rng = np.random.default_rng(seed)
    people = rng.choice(geometry.num_blocks, size=max(2, geometry.num_blocks // 10), replace=False)
    centres = geometry.block_centres()
    targets = np.column_stack([centres[people], rng.uniform(0.5, 0.95, len(people))])
    classes = config.target_classes
    prior = np.full(geometry.num_blocks, model.prior_logit)
    split = backend.name == "numpy"
    names = (*STAGES, "states", "policies") if split else STAGES
    times: dict[str, list[float]] = {s: [] for s in names}
    target, n = 0, warmup + steps
    for i in range(n):
        pose = geometry.fixation_angles(target)
        det = scene_detections(geometry, pose, targets)
        t0 = time.perf_counter()
        cleaned = clean_detections(det).det
        fixation = geometry.nearest_fixation(*pose)
        conf = geometry.cell_confidence(cleaned, classes, pose)
        t1 = time.perf_counter()
        if split:  # what NumpyBackend.step does, timed in two halves
            post = infer_states(model, prior, fixation, conf)
            pred = predict_states(model, post)
            tm = time.perf_counter()
            neg_efe = infer_policies(model, pred, fixation)
        else:
            post, pred, neg_efe = backend.step(prior, fixation, conf)
        t2 = time.perf_counter()
        target = select_action(neg_efe, config, rng)
        t3 = time.perf_counter()
        prior = pred
        if i >= warmup:
            for stage, v in zip(STAGES, (t1 - t0, t2 - t1, t3 - t2, t3 - t0), strict=True):
                times[stage].append(v * 1e3)
            if split:
                times["states"].append((tm - t1) * 1e3)
                times["policies"].append((t2 - tm) * 1e3)
        if on_step:
            on_step(i + 1, n)
    return times


def report_progress(stream: IO[str] = sys.stdout, every: int = 0) -> OnStep:
    """An ``on_step`` for a worker: progress lines its parent's :func:`run_worker` reads.

    Writes ``#progress <done> <total>`` about 50 times over the run (every ``every`` steps).
    """

    def on_step(done: int, total: int) -> None:
        step = every or max(1, total // 50)
        if done == total or done % step == 0:
            print(f"{PROGRESS_PREFIX}{done} {total}", file=stream, flush=True)

    return on_step


class Progress:
    """A plain-text progress bar on ``stream`` (stderr): ``[ 3/12] label [#####.....] 50/100``.

    Rewritten in place on a terminal; elsewhere (a log, CI) one line when a measurement ends.
    """

    def __init__(self, stream: IO[str] | None = None, width: int = 20) -> None:
        self.stream = stream or sys.stderr
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._line = ""

    def show(self, index: int, count: int, label: str, done: int = 0, total: int = 0) -> None:
        """Measurement ``index`` of ``count`` (``label``), ``done`` of its ``total`` steps."""
        filled = round(self.width * done / total) if total else 0
        bar = "#" * filled + "." * (self.width - filled)
        steps = f" {done}/{total}" if total else ""
        self._line = f"[{index:>2}/{count}] {label:<34} [{bar}]{steps}"
        if self.tty:
            self.stream.write("\r" + self._line + "\x1b[K")
            self.stream.flush()

    def end(self, outcome: str) -> None:
        """Finish the current line with ``outcome`` (e.g. ``"41.2 ms, 104 MB"``)."""
        text = f"{self._line}  {outcome}"
        self.stream.write(("\r" + text + "\x1b[K\n") if self.tty else text + "\n")
        self.stream.flush()


def run_worker(
    cmd: Sequence[str],
    env: Mapping[str, str] | None = None,
    timeout: float = 900.0,
    on_progress: OnStep | None = None,
    cwd: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Run one measuring process; its last JSON line on stdout, or ``{"error": ...}``.

    Progress lines (``#progress <done> <total>``) go to ``on_progress`` as they arrive. A
    worker that runs past ``timeout`` seconds is killed and reported as an error.
    """
    with tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(
            list(cmd), env=dict(env) if env is not None else None, cwd=cwd,
            stdout=subprocess.PIPE, stderr=err, text=True,
        )  # fmt: skip
        killed = threading.Event()

        def kill() -> None:
            killed.set()
            proc.kill()

        timer = threading.Timer(timeout, kill)
        timer.start()
        result: dict[str, Any] | None = None
        try:
            assert proc.stdout is not None
            for line in proc.stdout:
                if line.startswith(PROGRESS_PREFIX):
                    if on_progress:
                        done, total = line[len(PROGRESS_PREFIX) :].split()
                        on_progress(int(done), int(total))
                elif line.startswith("{"):
                    result = json.loads(line)
            rc = proc.wait()
        finally:
            timer.cancel()
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        err.seek(0)
        tail = err.read().strip()[-800:]
    if killed.is_set():
        return {"error": f"timed out after {timeout:g} s"}
    if rc or result is None:
        return {"error": tail or f"exit code {rc}, no result"}
    return result
