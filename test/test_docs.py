"""The user documentation: an entry-page README, links that resolve, no machine paths."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
#: Absolute paths of one particular machine (a user's machine has none of them).
MACHINE_PATH = re.compile(r"(?<![\w.~])/(?:work|root|home/\w+|Users/\w+|opt/pypi)\b")
#: Words that narrate how the work was done instead of describing the package.
NARRATIVE = re.compile(
    r"\b(?:this|last|earlier|previous|next|ninth|eighth|seventh|sixth) session\b|"
    r"\bthe issue (?:asked|says|wanted|measured)\b|\bin this sitting\b",
    re.IGNORECASE,
)
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def tracked_text_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, timeout=30)
    paths = [REPO / p for p in out.stdout.splitlines()]
    return [
        p
        for p in paths
        if p.suffix in {".py", ".md", ".sh", ".txt", ".yaml", ".xml", ".cfg", ".toml", ".ini"}
        and p.exists()
    ]


def test_readme_is_an_entry_page_with_the_two_commands_first():
    text = (REPO / "README.md").read_text()
    lines = text.splitlines()
    assert len(lines) <= 250, f"README.md has {len(lines)} lines (at most 250)"
    first_screen = "\n".join(lines[:40])
    assert "bash scripts/setup_env.sh && .venv/bin/saccade-agent --profile sim" in first_screen
    assert "bash scripts/test.sh" in first_screen
    assert "docs/img/run_frame.png" in first_screen


def test_ci_runs_exactly_the_readme_test_command():
    ci = (REPO / ".ci" / "run").read_text()
    assert "bash scripts/test.sh" in ci


def test_no_absolute_paths_of_a_machine_in_the_tree():
    hits = []
    for path in tracked_text_files():
        if path.name == Path(__file__).name:
            continue
        for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if MACHINE_PATH.search(line):
                hits.append(f"{path.relative_to(REPO)}:{n}: {line.strip()[:100]}")
    assert not hits, "machine paths:\n" + "\n".join(hits)


def test_docs_describe_the_package_not_how_it_was_built():
    hits = []
    for path in DOCS:
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if NARRATIVE.search(line):
                hits.append(f"{path.relative_to(REPO)}:{n}: {line.strip()[:100]}")
    assert not hits, "process narrative:\n" + "\n".join(hits)


def test_relative_links_resolve():
    broken = []
    for path in [*DOCS, REPO / "benchmarks" / "README.md"]:
        for target in LINK.findall(path.read_text()):
            if re.match(r"[a-z]+:", target):
                continue  # http(s), mailto
            if not (path.parent / target).exists():
                broken.append(f"{path.relative_to(REPO)} -> {target}")
    assert not broken, "broken links:\n" + "\n".join(broken)
