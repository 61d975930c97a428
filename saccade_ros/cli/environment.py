"""The environment ``saccade-agent`` runs in: ROS defaults, each child's variables, and the
Fast DDS shared-memory files left behind when it ends."""

from __future__ import annotations

import os
import random
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path

from saccade_ros.resources import with_shm_dds_profile
from saccade_ros.run.supervisor import remove_stale_fastdds_shm, shm_files_of

#: Environment variables the agent sets when the user has not: loopback-only discovery (never
#: multicast on the external interface), the domain id it runs on, and a log folder.
ROS_ENV_KEYS = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "ROS_LOG_DIR")

#: Domain ids ``--isolated`` picks from: 0 is everybody's default, and above 101 a domain's
#: ports (7400 + 250 x id ...) reach Linux's ephemeral port range (ROS 2's "choosing a
#: domain id").
ISOLATED_DOMAIN_IDS = range(1, 102)


def _bound_udp_ports(tables: Iterable[str] = ("/proc/net/udp", "/proc/net/udp6")) -> set[int]:
    """Local ports of every UDP socket in this network namespace (any user's)."""
    ports: set[int] = set()
    for table in tables:
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) > 1 and ":" in fields[1]:
                ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def free_domain_id(bound_ports: set[int] | None = None) -> int:
    """A domain id in :data:`ISOLATED_DOMAIN_IDS` that no participant on this machine uses.

    A DDS participant of domain ``d`` binds UDP ports in ``7400 + 250 d`` ..
    ``7649 + 250 d`` (RTPS port mapping), so a domain none of whose ports is bound has no
    participant here. Random among the free ones; any id of the range when none is free
    (or ``/proc`` cannot be read).

    Parameters
    ----------
    bound_ports : set of int, optional
        The UDP ports in use (default: read from ``/proc/net/udp`` and ``udp6``).
    """
    ports = _bound_udp_ports() if bound_ports is None else bound_ports
    free = [
        d
        for d in ISOLATED_DOMAIN_IDS
        if not any(7400 + 250 * d <= p < 7650 + 250 * d for p in ports)
    ]
    return random.SystemRandom().choice(free or list(ISOLATED_DOMAIN_IDS))


def default_ros_env(
    env: Mapping[str, str] | None = None,
    log_dir: str | os.PathLike | None = None,
    isolated: bool = False,
) -> dict[str, str]:
    """Return a copy of ``env`` with safe ROS defaults filled in where the user set none.

    Parameters
    ----------
    env : mapping, optional
        The starting environment (default: ``os.environ``). Values already present are left
        exactly as they are (except ``ROS_DOMAIN_ID`` with ``isolated``).
    log_dir : path, optional
        ``ROS_LOG_DIR`` default (default: ``~/.ros/log`` is left to ROS when None).
    isolated : bool
        Run on a domain of its own (:func:`free_domain_id`) instead of the user's.

    Returns
    -------
    env : dict
        ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; ``ROS_DOMAIN_ID`` the user's, ``0`` when
        unset or empty (what ROS itself uses), a free one with ``isolated``;
        ``ROS_LOG_DIR`` = ``log_dir`` when given.
    """
    out = dict(os.environ if env is None else env)
    out.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if isolated:
        out["ROS_DOMAIN_ID"] = str(free_domain_id())
    elif not out.get("ROS_DOMAIN_ID", "").strip():
        out["ROS_DOMAIN_ID"] = "0"
    if log_dir is not None and "ROS_LOG_DIR" not in out:
        Path(log_dir).mkdir(parents=True, exist_ok=True)
        out["ROS_LOG_DIR"] = str(log_dir)
    return out


def agent_env(run_dir: Path, isolated: bool = False) -> dict[str, str]:
    """The agent's environment, exported into ``os.environ`` too (the in-process nodes and
    the monitor read it there): :func:`default_ros_env` with the run folder's ``ros_log``
    (and a free domain with ``isolated``), unbuffered Python output for the children's log
    files, and this interpreter's prefix on ``AMENT_PREFIX_PATH`` so that the children find
    the package's shipped files."""
    env = default_ros_env(os.environ, log_dir=run_dir / "ros_log", isolated=isolated)
    env.setdefault("PYTHONUNBUFFERED", "1")
    prefix = env.get("AMENT_PREFIX_PATH", "")
    if sys.prefix not in prefix.split(os.pathsep):
        env["AMENT_PREFIX_PATH"] = os.pathsep.join(x for x in (sys.prefix, prefix) if x)
    for key in (*ROS_ENV_KEYS, "AMENT_PREFIX_PATH"):
        os.environ[key] = env[key]
    return env


def child_env(name: str, env: dict[str, str]) -> dict[str, str]:
    """The environment of child ``name``: the image publisher (``camera_driver``) gets the
    shared-memory Fast DDS profile, which halves a frame's transit; the others do not need it
    (a subscriber reads the publisher's segment) and would only pay its 8 MB."""
    return with_shm_dds_profile(env) if name == "camera_driver" else dict(env)


def own_shm_files() -> set[str]:
    """The Fast DDS /dev/shm files this process uses; read them before ``rclpy`` shuts down,
    which releases them."""
    return shm_files_of([os.getpid()])


def remove_leftover_shm(started_wall: float, seen: Iterable[str]) -> list[Path]:
    """Remove the Fast DDS files created since ``started_wall`` (wall-clock s) or named in
    ``seen`` (ours and our children's) that no live process holds; return those removed.

    Fast DDS leaves its port segments behind by design, and a killed participant its own
    segment (:func:`saccade_ros.run.supervisor.stale_fastdds_shm` has the rule).
    """
    return remove_stale_fastdds_shm(newer_than=started_wall - 1.0, names=seen)


def remove_orphaned_shm() -> list[Path]:
    """At start-up: remove this user's Fast DDS files that no live process holds, of any age.

    What a killed agent (or any killed ROS 2 program) left: its participants' segments and
    the port segments Fast DDS never unlinks. The rule is Fast DDS's own ``fastdds shm
    clean``; files of running programs, and other users' files, stay.
    """
    return remove_stale_fastdds_shm(owner=os.getuid())
