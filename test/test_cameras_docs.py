"""The README parameter tables of camera_driver and its drivers match the declared parameters."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
_TYPES = {bool: "bool", int: "int", float: "double", str: "string"}


def _section(name: str) -> str:
    text = README.read_text()
    m = re.search(rf"<!-- section:{name} -->(.*?)<!-- /section:{name} -->", text, re.S)
    assert m, f"README has no section {name!r}"
    return m.group(1)


def _rows(text: str) -> dict[str, tuple[str, str]]:
    """Parameter-table rows: name -> (type, default); ``a``, ``b`` rows are split."""
    rows: dict[str, tuple[str, str]] = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 4 or not cells[0].startswith("`") or cells[1] not in _TYPES.values():
            continue
        names = [n.strip().strip("`") for n in cells[0].split(",")]
        defaults = [d.strip() for d in cells[2].split(",")] if len(names) > 1 else [cells[2]]
        assert len(defaults) == len(names), line
        for name, default in zip(names, defaults, strict=True):
            assert name not in rows, f"{name} documented twice"
            rows[name] = (cells[1], default.strip("`"))
    return rows


def _same_default(documented: str, declared: object) -> bool:
    if isinstance(declared, bool):
        return documented == str(declared).lower()
    if isinstance(declared, float):
        return math.isclose(float(documented), declared, abs_tol=5e-5)
    if isinstance(declared, int):
        return int(documented) == declared
    return documented == (declared or '""')


def _declared(driver: str | None) -> dict[str, object]:
    from saccade_ros.cameras import registry
    from saccade_ros.nodes.camera_driver import PARAMETERS

    if driver is None:
        return {s.name: s.default for s in PARAMETERS}
    return {f"{driver}.{p.name}": p.default for p in registry.driver_parameters(driver)}


@pytest.mark.parametrize(("section", "driver"), [("camera", None), ("hardware", "tapo"),
                                                 ("hardware", "locobot")])  # fmt: skip
def test_readme_tables_list_every_parameter_with_its_type_and_default(section, driver):
    pytest.importorskip("rclpy")
    documented = _rows(_section(section))
    if driver is not None:
        documented = {k: v for k, v in documented.items() if k.startswith(f"{driver}.")}
    declared = _declared(driver)
    assert sorted(documented) == sorted(declared)
    for name, default in declared.items():
        doc_type, doc_default = documented[name]
        assert doc_type == _TYPES[type(default)], (name, doc_type)
        assert _same_default(doc_default, default), (name, doc_default, default)


@pytest.mark.parametrize("driver", ["tapo", "locobot"])
def test_readme_names_each_driver_default_of_the_common_parameters(driver):
    pytest.importorskip("rclpy")
    from saccade_ros.cameras import registry

    text = _section("hardware")
    missing = [name for name in registry.driver_defaults(driver) if f"`{name}`" not in text]
    assert not missing, f"README 'hardware' does not mention {driver}'s defaults for {missing}"
