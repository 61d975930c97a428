#!/usr/bin/env python3
"""Write the parameter tables into docs/*.md from the nodes' and drivers' declarations.

A table sits between ``<!-- params:NAME -->`` and ``<!-- /params:NAME -->`` in any
``docs/*.md`` file; NAME is a node (``aif_planner``, ``yolo_detector``, ``camera_driver``)
or a camera driver (``camera_driver.sim``, ``camera_driver.tapo``, ``camera_driver.locobot``:
one per entry of ``saccade_ros.cameras.registry.DRIVERS``). The tables come from the
``ParamSpec`` tuples the nodes declare (``saccade_ros.params_spec``), so they cannot drift.

    python scripts/gen_param_docs.py          # rewrite the tables in place
    python scripts/gen_param_docs.py --check  # exit 1 naming each stale file
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from saccade_ros.params_spec import ParamSpec  # noqa: E402

DOCS = REPO / "docs"
_BLOCK = re.compile(r"(<!-- params:([\w.]+) -->\n)(.*?)(<!-- /params:\2 -->)", re.S)
_HEADER = (
    "| name | type | default | range / choices | access | description |\n"
    "| --- | --- | --- | --- | --- | --- |\n"
)


def show(value: Any) -> str:
    """A default as written in a YAML profile: ``1.0472``, ``true``, ``""``, ``["person"]``."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return repr(round(value, 4))
    if isinstance(value, str):
        return value if value else '""'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(f'"{v}"' if isinstance(v, str) else show(v) for v in value) + "]"
    return str(value)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def table(specs: Iterable[ParamSpec]) -> str:
    """One markdown row per spec, in declaration order."""
    rows = [
        f"| `{s.name}` | {s.type} | `{_cell(show(s.default))}` | {_cell(s.constraint())} |"
        f" {'read-only' if s.read_only else 'dynamic'} | {_cell(s.description)} |\n"
        for s in specs
    ]
    return _HEADER + "".join(rows)


def declared() -> dict[str, tuple[ParamSpec, ...]]:
    """Table name -> its specs: each node's tuple, and each driver's own parameters as
    ``camera_driver`` declares them (``<driver>.<name>``)."""
    from saccade_ros.cameras import registry
    from saccade_ros.nodes import aif_planner, camera_driver, yolo_detector

    out = {
        "aif_planner": aif_planner.PARAMETERS,
        "yolo_detector": yolo_detector.PARAMETERS,
        "camera_driver": camera_driver.PARAMETERS,
    }
    for driver in registry.DRIVERS:
        specs = registry.node_parameters(driver, camera_driver.PARAMETERS[1:])
        out[f"camera_driver.{driver}"] = tuple(s for s in specs if s.name.startswith(f"{driver}."))
    return out


def driver_block(driver: str, own: Sequence[ParamSpec]) -> str:
    """The driver's own parameters, then the common parameters it gives other defaults."""
    from saccade_ros.cameras import registry
    from saccade_ros.nodes.camera_driver import PARAMETERS

    defaults = registry.driver_defaults(driver)
    if own:
        text = table(own)
    else:
        text = (
            f"The {driver} driver has no parameters of its own; it reads the common ones"
            " (those marked *sim:* apply to it alone).\n"
        )
    if defaults:
        common = {s.name: s for s in PARAMETERS}
        text += (
            f"\nDefaults of common parameters with `driver: {driver}` (a profile or `-p`"
            " still wins):\n\n| name | default with the sim | default with this driver |\n"
            "| --- | --- | --- |\n"
        )
        text += "".join(
            f"| `{name}` | `{show(common[name].default)}` | `{show(value)}` |\n"
            for name, value in defaults.items()
        )
    return text


def tables() -> dict[str, str]:
    """Table name -> the generated markdown between its markers."""
    out = {}
    for name, specs in declared().items():
        driver = name.partition("camera_driver.")[2]
        out[name] = driver_block(driver, specs) if driver else table(specs)
    return out


def render(text: str, generated: dict[str, str], source: str = "") -> str:
    """``text`` with every marked block replaced by its generated table.

    Raises
    ------
    ValueError
        For a marker whose name no declaration has.
    """

    def fill(m: re.Match[str]) -> str:
        name = m.group(2)
        if name not in generated:
            raise ValueError(
                f"{source}: unknown parameter table {name!r}; known {sorted(generated)}"
            )
        return f"{m.group(1)}\n{generated[name]}\n{m.group(4)}"

    return _BLOCK.sub(fill, text)


def marked_files(docs: Path | None = None) -> list[Path]:
    """The docs/*.md files (default: this repository's) that hold a parameter table."""
    return [p for p in sorted((docs or DOCS).glob("*.md")) if _BLOCK.search(p.read_text())]


def stale_files(docs: Path | None = None) -> list[Path]:
    """The files whose tables differ from the declarations."""
    generated = tables()
    return [
        p for p in marked_files(docs) if render(p.read_text(), generated, p.name) != p.read_text()
    ]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="only report stale files (exit 1)")
    args = parser.parse_args(argv)
    if args.check:
        stale = stale_files()
        for path in stale:
            print(
                f"{path.relative_to(REPO)}: parameter tables are stale;"
                " run python scripts/gen_param_docs.py",
                file=sys.stderr,
            )
        return 1 if stale else 0
    generated = tables()
    for path in marked_files():
        old = path.read_text()
        new = render(old, generated, path.name)
        if new != old:
            path.write_text(new)
            print(f"updated {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
