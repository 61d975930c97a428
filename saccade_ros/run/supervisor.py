"""Supervise child processes: restart with backoff, give up, stop cleanly, tidy /dev/shm;
children die with the supervisor (:func:`die_with_parent`)."""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import logging
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

_log = logging.getLogger(__name__)

#: Fast DDS shared-memory files in /dev/shm: segments ``fastrtps_<hex>``, port segments
#: ``fastrtps_port<N>``, their lock files (``_el`` / ``_sl`` suffixes), port mutexes
#: ``sem.fastrtps_port<N>_mutex`` and data-sharing pools ``fast_datasharing_*``.
FASTDDS_SHM_PATTERN = re.compile(r"^(sem\.)?(fastrtps_|fast_datasharing)[A-Za-z0-9_.\-]*$")

#: Set by the supervisor in each child's environment to its own pid: the child asks the
#: kernel to send it SIGTERM when the supervisor dies (:func:`die_with_parent`).
PARENT_PID_ENV = "SACCADE_SUPERVISOR_PID"
_PR_SET_PDEATHSIG = 1


def die_with_parent(env: Mapping[str, str] | None = None, sig: int = signal.SIGTERM) -> bool:
    """In a supervised child: have the kernel send ``sig`` when the supervisor dies.

    Does something only when :data:`PARENT_PID_ENV` is set (by :class:`Supervisor`), on
    Linux (``prctl(PR_SET_PDEATHSIG)``, called in the child itself: ``preexec_fn`` would be
    unsafe in a parent with threads). A supervisor that died before the call cannot signal
    any more, so the parent pid is checked right after it.

    Returns
    -------
    armed : bool
        True when the signal is armed, False when not asked (or not on Linux).

    Raises
    ------
    SystemExit
        When the supervisor is already gone (this process was re-parented).
    """
    env = os.environ if env is None else env
    parent = env.get(PARENT_PID_ENV, "")
    if not parent.isdigit() or not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
        _log.warning("prctl(PR_SET_PDEATHSIG) failed: %s", os.strerror(ctypes.get_errno()))
        return False
    if os.getppid() != int(parent):
        raise SystemExit(f"the supervisor (pid {parent}) is gone; not starting")
    return True


@dataclass(frozen=True)
class RestartPolicy:
    """When a crashed child is restarted and when the supervisor gives up.

    The n-th consecutive failure waits ``min(initial_backoff_s * factor**(n-1), max_backoff_s)``
    before the restart. A child that ran for ``stable_after_s`` resets the count of
    consecutive failures. More than ``max_failures`` failures within ``window_s`` seconds
    means the child is given up on, except after an exit code in ``wait_exit_codes`` (a
    device that is not there yet: a camera still booting or rejoining Wi-Fi): such a child
    is restarted until its consecutive failures have gone on for ``wait_for_s`` seconds.
    """

    initial_backoff_s: float = 0.5
    factor: float = 2.0
    max_backoff_s: float = 10.0
    max_failures: int = 5
    window_s: float = 60.0
    stable_after_s: float = 10.0
    wait_exit_codes: frozenset[int] = frozenset()
    wait_for_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.initial_backoff_s >= 0.0:
            raise ValueError(f"initial_backoff_s must be >= 0, got {self.initial_backoff_s}")
        if not self.factor >= 1.0:
            raise ValueError(f"factor must be >= 1, got {self.factor}")
        if not self.max_backoff_s >= self.initial_backoff_s:
            raise ValueError(
                f"max_backoff_s ({self.max_backoff_s}) must be >= initial_backoff_s "
                f"({self.initial_backoff_s})"
            )
        if self.max_failures < 0:
            raise ValueError(f"max_failures must be >= 0, got {self.max_failures}")
        if not self.window_s > 0.0:
            raise ValueError(f"window_s must be > 0, got {self.window_s}")
        if not self.wait_for_s >= 0.0:
            raise ValueError(f"wait_for_s must be >= 0, got {self.wait_for_s}")
        object.__setattr__(self, "wait_exit_codes", frozenset(self.wait_exit_codes))

    def backoff(self, consecutive_failures: int) -> float:
        """Seconds to wait before the restart after ``consecutive_failures`` (>= 1) failures."""
        n = max(int(consecutive_failures), 1)
        return float(min(self.initial_backoff_s * self.factor ** (n - 1), self.max_backoff_s))

    def decide(
        self,
        failure_times: Sequence[float],
        consecutive_failures: int,
        now: float,
        returncode: int | None = None,
    ) -> float | None:
        """Return the restart delay (s), or None to give up.

        Parameters
        ----------
        failure_times : sequence of float
            Times of all failures so far, including the one just seen.
        consecutive_failures : int
            Failures since the child last ran for ``stable_after_s``.
        now : float
        returncode : int, optional
            The exit code just seen; one of ``wait_exit_codes`` gives up only once the
            consecutive failures started more than ``wait_for_s`` ago.
        """
        if returncode is not None and returncode in self.wait_exit_codes:
            if now - self.streak_start(failure_times, consecutive_failures) > self.wait_for_s:
                return None
            return self.backoff(consecutive_failures)
        recent = sum(1 for t in failure_times if now - t <= self.window_s)
        if recent > self.max_failures:
            return None
        return self.backoff(consecutive_failures)

    @staticmethod
    def streak_start(failure_times: Sequence[float], consecutive_failures: int) -> float:
        """Time of the first of the consecutive failures (the last one when there is none)."""
        n = min(max(int(consecutive_failures), 1), len(failure_times))
        return float(failure_times[-n])


@dataclass(frozen=True)
class ChildSpec:
    """One supervised command.

    Attributes
    ----------
    name : str
        Short name used in messages (``camera_driver``).
    argv : tuple of str
        The command line.
    env : mapping, optional
        Its environment (default: the supervisor's).
    log_path : path, optional
        Where stdout and stderr go (appended across restarts); None inherits ours.
    policy : RestartPolicy, optional
        This child's restart policy (default: the supervisor's).
    """

    name: str
    argv: tuple[str, ...]
    env: Mapping[str, str] | None = None
    log_path: Path | None = None
    policy: RestartPolicy | None = None


@dataclass(frozen=True)
class SupervisorEvent:
    """Something a user should hear about: ``started``, ``exited``, ``restarting``, ``gave_up``."""

    kind: str
    name: str
    time: float
    message: str


@dataclass
class _Child:
    spec: ChildSpec
    proc: subprocess.Popen | None = None
    started_at: float = 0.0
    restart_at: float | None = None
    failure_times: list[float] = field(default_factory=list)
    consecutive: int = 0
    starts: int = 0
    gave_up: bool = False
    returncode: int | None = None
    pids: set[int] = field(default_factory=set)


class Supervisor:
    """Start child processes in their own process groups and keep them running.

    Call :meth:`poll` regularly (e.g. every 0.1 s from the main loop): it notices exits,
    schedules restarts with exponential backoff and gives up after repeated failures.
    :meth:`stop` ends every child (SIGINT, then SIGTERM, then SIGKILL, to the whole
    process group) and removes the Fast DDS shared-memory files they left behind.

    Each child finds this process's pid in :data:`PARENT_PID_ENV`; one that calls
    :func:`die_with_parent` (every node does, in ``ros/runner.py``) gets SIGTERM when this
    process dies, even by SIGKILL. Linux sends it when the *thread* that started the child
    ends, so call :meth:`start` and :meth:`poll` from the main thread.

    Parameters
    ----------
    specs : iterable of ChildSpec
    policy : RestartPolicy
    sigint_timeout_s, sigterm_timeout_s : float
        How long to wait after SIGINT and after SIGTERM before escalating.
    clock : callable
        Monotonic seconds (tests may inject one).
    """

    def __init__(
        self,
        specs: Iterable[ChildSpec],
        policy: RestartPolicy | None = None,
        sigint_timeout_s: float = 5.0,
        sigterm_timeout_s: float = 3.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.policy = policy or RestartPolicy()
        self.sigint_timeout_s = float(sigint_timeout_s)
        self.sigterm_timeout_s = float(sigterm_timeout_s)
        self._clock = clock
        self._children: dict[str, _Child] = {}
        for spec in specs:
            if spec.name in self._children:
                raise ValueError(f"two children are named {spec.name!r}; names must be unique")
            if not spec.argv:
                raise ValueError(f"child {spec.name!r} has an empty command line")
            self._children[spec.name] = _Child(spec)
        self._wall_start = time.time()
        self._stopped = False
        self._shm_seen: set[str] = set()
        self._next_shm_scan = 0.0

    # -- queries ---------------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        """Child names in start order."""
        return list(self._children)

    def pid(self, name: str) -> int | None:
        """Current pid of ``name`` (None when not running)."""
        proc = self._children[name].proc
        return proc.pid if proc is not None and proc.poll() is None else None

    def restarts(self, name: str) -> int:
        """How many times ``name`` has been restarted."""
        return max(self._children[name].starts - 1, 0)

    def given_up(self) -> list[str]:
        """Names of the children the supervisor stopped restarting."""
        return [n for n, c in self._children.items() if c.gave_up]

    @property
    def shm_seen(self) -> set[str]:
        """Fast DDS /dev/shm file names our children were seen using (scanned every 2 s)."""
        return set(self._shm_seen)

    def all_pids(self) -> set[int]:
        """Every pid ever started (for checks that nothing is left behind)."""
        out: set[int] = set()
        for c in self._children.values():
            out |= c.pids
        return out

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> list[SupervisorEvent]:
        """Start every child that is not running."""
        now = self._clock()
        return [self._spawn(c, now) for c in self._children.values() if c.proc is None]

    def _spawn(self, child: _Child, now: float) -> SupervisorEvent:
        spec = child.spec
        out = None
        if spec.log_path is not None:
            spec.log_path.parent.mkdir(parents=True, exist_ok=True)
            out = open(spec.log_path, "ab")  # the child keeps its own copy
        try:
            # start_new_session: the child leads its own process group, so a terminal Ctrl-C
            # reaches only us and we decide the order; killpg reaches its own children too.
            env = dict(os.environ if spec.env is None else spec.env)
            env[PARENT_PID_ENV] = str(os.getpid())
            child.proc = subprocess.Popen(
                list(spec.argv),
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT if out is not None else None,
                start_new_session=True,
            )
        finally:
            if out is not None:
                out.close()
        child.pids.add(child.proc.pid)
        child.started_at = now
        child.restart_at = None
        child.starts += 1
        what = "started" if child.starts == 1 else f"restarted (#{child.starts - 1})"
        return SupervisorEvent(
            "started", spec.name, now, f"{spec.name} {what}, pid {child.proc.pid}"
        )

    def poll(self) -> list[SupervisorEvent]:
        """Notice exits, restart children whose backoff has elapsed; return what happened."""
        if self._stopped:
            return []
        now = self._clock()
        if now >= self._next_shm_scan:
            self._note_shm()
            self._next_shm_scan = now + 2.0
        events: list[SupervisorEvent] = []
        for child in self._children.values():
            if child.gave_up:
                continue
            if child.proc is not None:
                rc = child.proc.poll()
                if rc is None:
                    if now - child.started_at >= self.policy.stable_after_s:
                        child.consecutive = 0
                    continue
                _kill_group(child.proc.pid, signal.SIGKILL)  # grandchildren of a crashed child
                child.returncode = rc
                child.proc = None
                child.failure_times.append(now)
                child.consecutive += 1
                policy = child.spec.policy or self.policy
                delay = policy.decide(child.failure_times, child.consecutive, now, rc)
                name = child.spec.name
                events.append(SupervisorEvent("exited", name, now, f"{name} exited with {rc}"))
                waiting = rc in policy.wait_exit_codes
                if delay is None:
                    child.gave_up = True
                    where = f"; see {child.spec.log_path}" if child.spec.log_path else ""
                    if waiting:
                        since = now - policy.streak_start(child.failure_times, child.consecutive)
                        why = f"found no device for {since:.0f} s (exit code {rc})"
                    else:
                        recent = sum(1 for t in child.failure_times if now - t <= policy.window_s)
                        why = (
                            f"failed {recent} times within {policy.window_s:g} s "
                            f"(last exit code {rc})"
                        )
                    events.append(
                        SupervisorEvent(
                            "gave_up", name, now, f"{name} {why}; not restarting it{where}"
                        )
                    )
                else:
                    child.restart_at = now + delay
                    why = (
                        f" (no device yet; trying for up to {policy.wait_for_s:g} s)"
                        if waiting
                        else ""
                    )
                    events.append(
                        SupervisorEvent(
                            "restarting", name, now, f"restarting {name} in {delay:.2f} s{why}"
                        )
                    )
            elif child.restart_at is not None and now >= child.restart_at:
                events.append(self._spawn(child, now))
        return events

    def stop(self, remove_shm: bool = True) -> dict[str, int | None]:
        """Stop every child: SIGINT, then SIGTERM, then SIGKILL to its process group.

        Returns
        -------
        returncodes : dict
            name -> exit code of the last process (None when it was not running).
        """
        self._stopped = True
        self._note_shm()
        running = {n: c for n, c in self._children.items() if c.proc is not None}
        for c in running.values():
            _kill_group(c.proc.pid, signal.SIGINT)
        self._wait(running, self.sigint_timeout_s)
        for sig, timeout in ((signal.SIGTERM, self.sigterm_timeout_s), (signal.SIGKILL, 5.0)):
            alive = {n: c for n, c in running.items() if c.proc.poll() is None}
            if not alive:
                break
            for n, c in alive.items():
                _log.warning("%s did not stop; sending %s", n, sig.name)
                _kill_group(c.proc.pid, sig)
            self._wait(alive, timeout)
        codes: dict[str, int | None] = {n: None for n in self._children}
        for n, c in running.items():
            codes[n] = c.proc.poll()
            # Anything still in the group (a grandchild that ignored the signals) goes now.
            _kill_group(c.proc.pid, signal.SIGKILL)
            c.returncode = codes[n]
            c.proc = None
        if remove_shm:
            removed = remove_stale_fastdds_shm(
                newer_than=self._wall_start - 1.0, names=self._shm_seen
            )
            if removed:
                _log.info("removed %d stale Fast DDS shared-memory files", len(removed))
        return codes

    def _note_shm(self) -> None:
        """Remember the Fast DDS files our children (and their children) use."""
        pids = set()
        for c in self._children.values():
            if c.proc is not None and c.proc.poll() is None:
                pids.add(c.proc.pid)
                with contextlib.suppress(OSError):
                    pids |= {
                        int(x)
                        for x in Path(f"/proc/{c.proc.pid}/task/{c.proc.pid}/children")
                        .read_text()
                        .split()
                    }
        self._shm_seen |= shm_files_of(pids)

    def _wait(self, children: Mapping[str, _Child], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        for c in children.values():
            left = max(deadline - time.monotonic(), 0.0)
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.proc.wait(timeout=left)


def _kill_group(pgid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, sig)


def _open_shm_paths(shm_dir: Path) -> set[str]:
    """Names of files in ``shm_dir`` that some live process has open or mapped."""
    held: set[str] = set()
    prefix = str(shm_dir).rstrip("/") + "/"
    for pid_dir in Path("/proc").iterdir():
        if not pid_dir.name.isdigit():
            continue
        with contextlib.suppress(OSError):
            for fd in (pid_dir / "fd").iterdir():
                with contextlib.suppress(OSError):
                    target = os.readlink(fd)
                    if target.startswith(prefix):
                        held.add(target[len(prefix) :].split(" ")[0])
        with contextlib.suppress(OSError):
            for line in (pid_dir / "maps").read_text().splitlines():
                i = line.find(prefix)
                if i >= 0:
                    held.add(line[i + len(prefix) :].split(" ")[0])
    return held


def shm_files_of(pids: Iterable[int], shm_dir: str | os.PathLike = "/dev/shm") -> set[str]:
    """Names of Fast DDS files in ``shm_dir`` that the processes ``pids`` have open or mapped."""
    prefix = str(shm_dir).rstrip("/") + "/"
    names: set[str] = set()
    for pid in pids:
        with contextlib.suppress(OSError):
            for line in Path(f"/proc/{pid}/maps").read_text().splitlines():
                i = line.find(prefix)
                if i >= 0:
                    names.add(line[i + len(prefix) :].split(" ")[0])
        with contextlib.suppress(OSError):
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                with contextlib.suppress(OSError):
                    target = os.readlink(fd)
                    if target.startswith(prefix):
                        names.add(target[len(prefix) :])
    return {n for n in names if FASTDDS_SHM_PATTERN.match(n)}


def _lock_is_held(path: Path) -> bool:
    """True when another process holds Fast DDS's flock on a ``*_el`` / ``*_sl`` file."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def stale_fastdds_shm(
    shm_dir: str | os.PathLike = "/dev/shm",
    newer_than: float | None = None,
    names: Iterable[str] = (),
    owner: int | None = None,
) -> list[Path]:
    """List Fast DDS shared-memory files no live process uses any more.

    A file is stale when all hold: its name matches :data:`FASTDDS_SHM_PATTERN`; it was
    last modified at or after ``newer_than`` (wall-clock seconds; None = any age) or its
    name is in ``names`` (files our processes were seen using); it belongs to user
    ``owner`` (None = anyone); no live
    process has it (or the segment it belongs to, or that segment's lock file) open or
    mapped, as seen in ``/proc/<pid>/fd`` and ``/proc/<pid>/maps``; and nobody holds the
    segment's ``_el``/``_sl`` flock. Files of other live ROS processes therefore stay.

    Returns
    -------
    paths : list of Path, sorted
    """
    root = Path(shm_dir)
    if not root.is_dir():
        return []
    held = _open_shm_paths(root)
    seen = set(names)
    out: list[Path] = []
    for p in root.iterdir():
        if not FASTDDS_SHM_PATTERN.match(p.name):
            continue
        try:
            st = p.stat()
        except OSError:
            continue
        if newer_than is not None and st.st_mtime < newer_than and p.name not in seen:
            continue
        if owner is not None and st.st_uid != owner:
            continue
        base = re.sub(r"(_el|_sl|_mutex)$", "", p.name.removeprefix("sem."))
        family = {base, base + "_el", base + "_sl", f"sem.{base}_mutex", p.name}
        if family & held:
            continue
        if any(
            _lock_is_held(root / f) for f in (base + "_el", base + "_sl") if (root / f).exists()
        ):
            continue
        out.append(p)
    return sorted(out)


def remove_stale_fastdds_shm(
    shm_dir: str | os.PathLike = "/dev/shm",
    newer_than: float | None = None,
    names: Iterable[str] = (),
    owner: int | None = None,
) -> list[Path]:
    """Delete the files :func:`stale_fastdds_shm` lists; return those removed."""
    removed = []
    for p in stale_fastdds_shm(shm_dir, newer_than, names, owner):
        with contextlib.suppress(FileNotFoundError, PermissionError):
            p.unlink()
            removed.append(p)
    return removed
