"""Locating the YAML files the package ships (profiles, scenarios): source tree, then installs."""

from __future__ import annotations

import os
from pathlib import Path

SOURCE_CONFIG = Path(__file__).resolve().parents[1] / "config"


def config_dirs(subdir: str = "") -> list[Path]:
    """Folders searched for shipped files: the source tree's ``config/<subdir>``, then
    ``share/saccade_ros/config/<subdir>`` of every prefix on ``AMENT_PREFIX_PATH`` (a colcon
    install or a ROS underlay), in that order."""
    dirs = [SOURCE_CONFIG / subdir]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share" / "saccade_ros" / "config" / subdir)
    return dirs


def find_yaml(
    name_or_path: str, dirs: list[Path], what: str, error: type[Exception] = FileNotFoundError
) -> Path:
    """Resolve a bare name (``sim``) to ``<dir>/<name>.yaml`` in ``dirs``, or accept a path.

    Raises
    ------
    error
        When the path does not exist, or no folder has the name; the message lists the
        names that do exist.
    """
    p = Path(name_or_path).expanduser()
    if p.suffix in (".yaml", ".yml") or os.sep in name_or_path:
        if p.is_file():
            return p
        raise error(f"{what} file {name_or_path!r} does not exist")
    for d in dirs:
        candidate = d / f"{name_or_path}.yaml"
        if candidate.is_file():
            return candidate
    known = sorted({f.stem for d in dirs if d.is_dir() for f in d.glob("*.yaml")})
    raise error(f"unknown {what} {name_or_path!r}; known {what}s: {known} (or give a YAML path)")


DDS_PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def shm_dds_profile() -> Path | None:
    """The shipped Fast DDS profile (``config/fastdds_shm.xml``): an 8 MB shared-memory
    segment for large images, UDP discovery on loopback only. None if it is not found."""
    for d in config_dirs():
        candidate = d / "fastdds_shm.xml"
        if candidate.is_file():
            return candidate
    return None


def with_shm_dds_profile(env: dict[str, str]) -> dict[str, str]:
    """``env`` plus the shared-memory profile for an image publisher, unless the user already
    chose a Fast DDS profile (either variable set). Fast DDS 2.x (Jazzy) reads
    ``FASTRTPS_DEFAULT_PROFILES_FILE``, 3.x ``FASTDDS_DEFAULT_PROFILES_FILE``."""
    out = dict(env)
    profile = shm_dds_profile()
    if profile is None or any(out.get(v) for v in DDS_PROFILE_VARS):
        return out
    for var in DDS_PROFILE_VARS:
        out[var] = str(profile)
    return out
