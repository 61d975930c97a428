"""Benchmark results as data: the files under benchmarks/ and the summary generated from them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from saccade_ros.bench import results

REPO = Path(__file__).resolve().parents[1]
REQUIRED = ("benchmark", "title", "date", "machine", "versions", "command", "columns", "rows")


def test_write_results_stamps_machine_versions_and_command(tmp_path):
    doc = results.Results(
        benchmark="demo",
        title="Demo",
        columns=[("case", "case"), ("ms", "median ms")],
        rows=[{"case": "a", "ms": 1.23456, "hidden": 3}, {"case": "b", "ms": float("nan")}],
        notes=["a note"],
    )
    path = results.write_results(doc, tmp_path, argv=[str(REPO / "scripts" / "x.py"), "--quick"])
    stored = json.loads(path.read_text())
    assert path.parent.parent == tmp_path / "benchmarks"
    assert stored["machine"]["cores"] >= 1 and stored["machine"]["cpu"]
    assert stored["versions"]["numpy"]
    assert stored["command"].endswith("x.py --quick") and str(tmp_path) not in stored["command"]
    assert stored["rows"][1]["ms"] is None  # NaN is not valid JSON
    summary = (tmp_path / "benchmarks" / "README.md").read_text()
    assert "| case | median ms |" in summary and "| a | 1.23 |" in summary
    assert "| b | - |" in summary and "- a note" in summary and "hidden" not in summary


def test_benchmark_name_must_be_a_file_name(tmp_path):
    doc = results.Results(benchmark="../x", title="x", columns=[], rows=[])
    try:
        results.write_results(doc, tmp_path)
    except ValueError as exc:
        assert "benchmark name" in str(exc)
    else:
        raise AssertionError("a path-like benchmark name was accepted")


def test_committed_results_are_complete_and_the_summary_is_current():
    docs = results.load_all(REPO)
    assert docs, "benchmarks/ holds no results"
    for doc in docs:
        missing = [k for k in REQUIRED if not doc.get(k)]
        assert not missing, f"{doc['_path']} lacks {missing}"
        assert doc["machine"].get("cpu") and doc["machine"].get("cores")
        assert doc["_path"].startswith(f"benchmarks/{doc['machine']['id']}/")
        absolute = [t for t in doc["command"].split() if t.startswith("/")]
        assert not absolute, f"{doc['_path']}: absolute paths in the command {absolute}"
    out = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "bench_summary.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stdout + out.stderr
