"""docs/parameters.md holds every declared parameter, as scripts/gen_param_docs.py writes it."""

from __future__ import annotations

import importlib.util
import re
import shutil
from pathlib import Path

import pytest

pytest.importorskip("rclpy")  # the declarations live in the node modules

REPO = Path(__file__).resolve().parents[1]
PARAMETERS_MD = REPO / "docs" / "parameters.md"
NODES = ("aif_planner", "yolo_detector", "camera_driver")


@pytest.fixture(scope="module")
def gen():
    path = REPO / "scripts" / "gen_param_docs.py"
    spec = importlib.util.spec_from_file_location("gen_param_docs", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _block(name: str) -> str:
    m = re.search(
        rf"<!-- params:{re.escape(name)} -->(.*?)<!-- /params:", PARAMETERS_MD.read_text(), re.S
    )
    assert m, f"docs/parameters.md has no table {name!r}"
    return m.group(1)


def test_docs_tables_are_up_to_date(gen):
    stale = [str(p.relative_to(REPO)) for p in gen.stale_files()]
    assert not stale, f"{stale}: run python scripts/gen_param_docs.py"
    assert PARAMETERS_MD in gen.marked_files()
    for name in gen.declared():  # every node and registered driver has its table there
        _block(name)


@pytest.mark.parametrize("table", [*NODES, "camera_driver.sim", "camera_driver.tapo",
                                   "camera_driver.locobot"])  # fmt: skip
def test_every_declared_parameter_has_a_row_with_its_type_and_default(gen, table):
    rows = {}
    for line in _block(table).splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if len(cells) == 6 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = cells
    specs = gen.declared()[table]
    assert sorted(rows) == sorted(s.name for s in specs)
    for s in specs:
        assert rows[s.name][1] == s.type, s.name
        assert rows[s.name][2] == f"`{gen.show(s.default)}`", s.name


@pytest.mark.parametrize("driver", ["tapo", "locobot"])
def test_each_driver_table_names_its_defaults_of_the_common_parameters(gen, driver):
    from saccade_ros.cameras import registry

    text = _block(f"camera_driver.{driver}")
    for name, value in registry.driver_defaults(driver).items():
        assert re.search(rf"\| `{name}` \| `[^`]*` \| `{re.escape(gen.show(value))}` \|", text), (
            name
        )


def test_check_names_a_stale_file_and_write_fixes_it(gen, tmp_path, monkeypatch, capsys):
    docs = tmp_path / "docs"
    docs.mkdir()
    shutil.copy(PARAMETERS_MD, docs / "parameters.md")
    (docs / "other.md").write_text("no tables here\n")
    text = (docs / "parameters.md").read_text()
    (docs / "parameters.md").write_text(
        text.replace("| `frame_rate` | double |", "| `fps` | double |")
    )
    monkeypatch.setattr(gen, "DOCS", docs)
    monkeypatch.setattr(gen, "REPO", tmp_path)
    assert gen.main(["--check"]) == 1
    assert "docs/parameters.md: parameter tables are stale" in capsys.readouterr().err
    assert gen.main([]) == 0
    assert (docs / "parameters.md").read_text() == text
    assert gen.main(["--check"]) == 0


def test_an_unknown_table_name_is_an_error(gen):
    with pytest.raises(ValueError, match=r"unknown parameter table 'camera_driver\.webcam'"):
        gen.render(
            "<!-- params:camera_driver.webcam -->\n<!-- /params:camera_driver.webcam -->",
            gen.tables(),
            "x.md",
        )
