"""Benchmark results as data: one JSON file per benchmark and machine, and their summary.

Every benchmark script ends with :func:`write_results`, which stores what it measured
together with the date, the machine (CPU model, cores, architecture), the versions of the
packages that matter and the exact command, under ``benchmarks/<machine>/<name>.json``, and
then regenerates ``benchmarks/README.md`` from all the files found there (one section per
benchmark and machine). The tree keeps the current result per machine; older results are
in git's history.

A results document::

    {"benchmark": "planner", "title": "...", "date": "2026-12-21T18:00:00+00:00",
     "machine": {"id": "amd-epyc-2c", "cpu": "AMD EPYC", "cores": 2, "arch": "x86_64", ...},
     "versions": {"python": "3.11.7", "numpy": "2.4.6", ...},
     "command": "python scripts/bench_planner.py --quick",
     "columns": [["impl", "backend"], ["median_ms", "median ms"], ...],
     "rows": [{"impl": "numpy", "median_ms": 0.04, ...}, ...],
     "notes": ["one line each"]}

``columns`` names the row keys shown in the summary table and their headings, in order;
rows may carry more keys than are shown.
"""

from __future__ import annotations

import importlib.metadata
import json
import math
import os
import platform
import re
import shlex
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

#: Where results live, relative to the repository root.
RESULTS_DIR = "benchmarks"
SUMMARY_NAME = "README.md"
#: The repository README's table of headline figures sits between these markers.
HEADLINE_START, HEADLINE_END = "<!-- headline -->", "<!-- /headline -->"


@dataclass(frozen=True)
class Headline:
    """One figure of the README's headline table: a value from one row of one benchmark."""

    label: str
    benchmark: str
    where: Mapping[str, Any]
    key: str
    unit: str


#: The README's headline figures, in order.
HEADLINES: tuple[Headline, ...] = (
    Headline(
        "Planner step (numpy, 10 x 10 grid, 3 x 3 FOV), median",
        "planner",
        {"grid": "10x10/3x3", "mode": "search", "impl": "numpy"},
        "median_ms",
        "ms",
    ),
    Headline(
        "Planner step against jitted pymdp on the same model, same run",
        "planner",
        {"grid": "10x10/3x3", "mode": "search", "impl": "numpy"},
        "speedup_vs_pymdp",
        "x faster",
    ),
    Headline(
        "`aif_planner` node, peak memory",
        "planner",
        {"impl": "aif_planner node (numpy)"},
        "peak_rss_mb",
        "MB",
    ),
    Headline(
        "`yolo_detector` node, YOLOv10n INT8 on ONNX Runtime, 1 thread, 1280x720 frame to"
        " detections, median",
        "detector",
        {"row": "node-int8", "frame": "1280x720"},
        "total_ms",
        "ms",
    ),
    Headline(
        "The same node against PyTorch eager (Ultralytics predict), same run",
        "detector",
        {"row": "node-int8", "frame": "1280x720"},
        "vs_pytorch",
        "x faster",
    ),
    Headline(
        "`yolo_detector` node (YOLOv10n INT8, 1280x720), peak memory",
        "detector",
        {"row": "node-int8", "frame": "1280x720"},
        "rss_mb",
        "MB",
    ),
    Headline(
        "`saccade-deploy`'s choice here: perception engine (planner: numpy)",
        "deploy",
        {"part": "system", "chosen": True, "planner": "numpy"},
        "perception",
        "",
    ),
    Headline(
        "`saccade-deploy`'s choice: detector rate measured alone (the agent caps it at"
        " the camera's 15 Hz)",
        "deploy",
        {"part": "system", "chosen": True},
        "perception_hz",
        "Hz",
    ),
    Headline(
        "`saccade-deploy`'s choice: perception rate `saccade-agent` reached with it (20 s)",
        "deploy",
        {"part": "system", "chosen": True},
        "agent_hz",
        "Hz",
    ),
    Headline(
        "`saccade-deploy`'s choice: detector + planner memory",
        "deploy",
        {"part": "system", "chosen": True},
        "memory_mb",
        "MB",
    ),
    Headline(
        "Whole agent on the sim camera (SSD detector): perception rate",
        "agent",
        {"single_process": False},
        "perception_hz",
        "Hz",
    ),
    Headline(
        "Whole agent: capture to pan/tilt command, median",
        "agent",
        {"single_process": False},
        "image_to_command_median_ms",
        "ms",
    ),
    Headline(
        "Whole agent, all processes, peak memory (`--single-process`)",
        "agent",
        {"single_process": True},
        "rss_max_mb",
        "MB",
    ),
    *(
        Headline(
            f"Function, {what}: {label}",
            "function",
            {"scenario": scenario, "policy": policy},
            key,
            unit,
        )
        for scenario, what, key, unit in (
            ("walker", "a person walking at 10°/s, fraction of the time centred", "centred", ""),
            ("far_corner", "a person at the corner of the range, time to find", "find_s", "s"),
            ("late_arrival", "a person coming in after 20 s, time to find", "find_s", "s"),
        )
        for policy, label in (
            ("default", "the agent"),
            ("centre_on_detection", "the centre-on-detection baseline"),
        )
    ),
)

#: Packages whose versions are recorded with every result when installed.
DEFAULT_PACKAGES = (
    "numpy",
    "onnxruntime",
    "onnx",
    "opencv-python-headless",
    "ai-edge-litert",
    "torch",
    "ultralytics",
    "jax",
    "inferactively-pymdp",
    "ros-jazzy-rclpy",
)


def cpu_model() -> str:
    """The CPU's model name as the kernel reports it (``platform.processor()`` elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith(("model name", "hardware", "cpu model")):
                name = line.split(":", 1)[1].strip()
                if name:
                    return re.sub(r"\s+", " ", name)
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine_info() -> dict[str, Any]:
    """CPU model, usable cores, architecture and OS, plus a short id for the folder name."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    cpu = cpu_model()
    slug = re.sub(r"[^a-z0-9]+", "-", re.sub(r"\(r\)|\(tm\)|processor|cpu", "", cpu.lower()))
    slug = re.sub(r"-+", "-", slug).strip("-")[:40] or "unknown"
    return {
        "id": f"{slug}-{cores}c",
        "cpu": cpu,
        "cores": cores,
        "arch": platform.machine(),
        "os": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(),
    }


def package_versions(packages: Iterable[str] = DEFAULT_PACKAGES) -> dict[str, str]:
    """Installed versions of ``packages`` (missing ones are left out)."""
    out = {"python": platform.python_version()}
    for name in packages:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return out


def command_line(argv: Sequence[str] | None = None, repo: Path | None = None) -> str:
    """The command that produced a result, with the script path relative to the repository."""
    argv = list(sys.argv if argv is None else argv)
    if argv and repo is not None:
        try:
            argv[0] = str(Path(argv[0]).resolve().relative_to(repo.resolve()))
        except ValueError:
            argv[0] = Path(argv[0]).name
    return " ".join(["python", *map(shlex.quote, argv)])


@dataclass
class Results:
    """What one benchmark run measured; :func:`write_results` stores it."""

    benchmark: str
    title: str
    columns: list[tuple[str, str]]
    rows: list[dict[str, Any]]
    notes: list[str] = field(default_factory=list)
    command: str = ""
    date: str = ""
    machine: dict[str, Any] = field(default_factory=dict)
    versions: dict[str, str] = field(default_factory=dict)

    def to_document(self) -> dict[str, Any]:
        return {
            "benchmark": self.benchmark,
            "title": self.title,
            "date": self.date,
            "machine": self.machine,
            "versions": self.versions,
            "command": self.command,
            "columns": [list(c) for c in self.columns],
            "rows": [_jsonable(r) for r in self.rows],
            "notes": list(self.notes),
        }


def _jsonable(row: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in row.items():
        if hasattr(value, "item") and not isinstance(value, (list, dict, str)):
            value = value.item()  # numpy scalars
        if isinstance(value, float) and not math.isfinite(value):
            value = None
        out[str(key)] = value
    return out


def write_results(
    results: Results,
    repo: Path,
    *,
    argv: Sequence[str] | None = None,
    packages: Iterable[str] = DEFAULT_PACKAGES,
    machine: Mapping[str, Any] | None = None,
) -> Path:
    """Stamp ``results`` (date, machine, versions, command), store it and refresh the summary.

    Returns the JSON file written: ``<repo>/benchmarks/<machine id>/<benchmark>.json``.
    """
    if not re.fullmatch(r"[a-z0-9_\-]+", results.benchmark):
        raise ValueError(f"benchmark name {results.benchmark!r}: use a-z, 0-9, '_' and '-'")
    results.date = results.date or datetime.now(UTC).isoformat(timespec="seconds")
    results.machine = dict(machine) if machine is not None else (results.machine or machine_info())
    results.versions = results.versions or package_versions(packages)
    results.command = results.command or command_line(argv, repo)
    folder = repo / RESULTS_DIR / results.machine["id"]
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{results.benchmark}.json"
    path.write_text(json.dumps(results.to_document(), indent=1, sort_keys=False) + "\n")
    write_summary(repo)
    return path


def load_all(repo: Path) -> list[dict[str, Any]]:
    """Every results document under ``benchmarks/``, sorted by benchmark then machine."""
    docs = []
    for path in sorted((repo / RESULTS_DIR).glob("*/*.json")):
        doc = json.loads(path.read_text())
        doc["_path"] = path.relative_to(repo).as_posix()
        docs.append(doc)
    return sorted(docs, key=lambda d: (d.get("benchmark", ""), d.get("machine", {}).get("id", "")))


def format_value(value: Any) -> str:
    """A table cell: floats to 3 significant figures (at least 0 decimals), None as '-'."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if value == 0:
            return "0"
        digits = max(0, 2 - math.floor(math.log10(abs(value))))
        return f"{value:.{digits}f}"
    return str(value).replace("|", "\\|")


def markdown_table(columns: Sequence[Sequence[str]], rows: Sequence[Mapping[str, Any]]) -> str:
    """A GitHub markdown table of ``rows`` restricted to ``columns`` ``[(key, heading), ...]``."""
    head = "| " + " | ".join(h for _, h in columns) + " |"
    rule = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(format_value(r.get(k)) for k, _ in columns) + " |" for r in rows]
    return "\n".join([head, rule, *body])


def render_summary(docs: Sequence[Mapping[str, Any]]) -> str:
    """The markdown summary of all results documents (what ``benchmarks/README.md`` holds)."""
    lines = [
        "# Benchmark results",
        "",
        "Generated from the JSON files beside this page by the benchmark scripts",
        "(`python scripts/bench_summary.py` regenerates it); do not edit by hand.",
        "Each file holds one benchmark's latest result on one machine: its date, CPU,",
        "package versions and the command that produced it.",
        "",
    ]
    for doc in docs:
        m = doc.get("machine", {})
        lines += [
            f"## {doc.get('title') or doc.get('benchmark')} — {m.get('id', '?')}",
            "",
            f"{m.get('cpu', '?')}, {m.get('cores', '?')} cores, {m.get('arch', '?')};"
            f" {doc.get('date', '?')[:10]}; [`{doc.get('_path', '')}`]({_rel(doc)})",
            "",
            f"`{doc.get('command', '')}`",
            "",
            markdown_table(doc.get("columns", []), doc.get("rows", [])),
            "",
        ]
        for note in doc.get("notes", []):
            lines.append(f"- {note}")
        if doc.get("notes"):
            lines.append("")
        versions = doc.get("versions", {})
        if versions:
            lines += ["Versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()), ""]
    return "\n".join(lines).rstrip() + "\n"


def _rel(doc: Mapping[str, Any]) -> str:
    path = str(doc.get("_path", ""))
    prefix = RESULTS_DIR + "/"
    return path[len(prefix) :] if path.startswith(prefix) else path


def headline_value(docs: Sequence[Mapping[str, Any]], h: Headline) -> tuple[Any, Mapping] | None:
    """``(value, document)`` of headline ``h`` from the newest matching result, or None."""
    for doc in sorted(docs, key=lambda d: d.get("date", ""), reverse=True):
        if doc.get("benchmark") != h.benchmark:
            continue
        for row in doc.get("rows", []):
            if all(row.get(k) == v for k, v in h.where.items()) and row.get(h.key) is not None:
                return row[h.key], doc
    return None


def render_headline(docs: Sequence[Mapping[str, Any]]) -> str:
    """The README's headline table (figures that have no result yet are left out)."""
    lines = ["| figure | value | measured on |", "|---|---|---|"]
    for h in HEADLINES:
        found = headline_value(docs, h)
        if found is None:
            continue
        value, doc = found
        m = doc.get("machine", {})
        where = f"{m.get('cpu', '?')}, {m.get('cores', '?')} cores, {doc.get('date', '')[:10]}"
        shown = f"{format_value(value)} {h.unit}".strip()
        lines.append(f"| {h.label} | {shown} | {where} |")
    lines += [
        "",
        f"Every figure is written by a benchmark script into `{RESULTS_DIR}/` with the date,"
        " CPU, package versions and command: all results in"
        f" [{RESULTS_DIR}/README.md]({RESULTS_DIR}/README.md).",
    ]
    return "\n".join(lines)


def with_headline(readme: str, docs: Sequence[Mapping[str, Any]]) -> str:
    """``readme`` with the text between the headline markers replaced by the current table."""
    start, end = readme.find(HEADLINE_START), readme.find(HEADLINE_END)
    if start < 0 or end < start:
        return readme
    head = readme[: start + len(HEADLINE_START)]
    return head + "\n" + render_headline(docs) + "\n" + readme[end:]


def write_summary(repo: Path) -> Path:
    """Regenerate ``benchmarks/README.md`` and the README's headline table from the results."""
    docs = load_all(repo)
    path = repo / RESULTS_DIR / SUMMARY_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render_summary(docs))
    readme = repo / "README.md"
    if readme.exists():
        text = readme.read_text()
        new = with_headline(text, docs)
        if new != text:
            readme.write_text(new)
    return path


def latest(repo: Path, benchmark: str) -> dict[str, Any] | None:
    """The newest results document of ``benchmark`` on any machine (None when there is none)."""
    docs = [d for d in load_all(repo) if d.get("benchmark") == benchmark]
    return max(docs, key=lambda d: d.get("date", "")) if docs else None
