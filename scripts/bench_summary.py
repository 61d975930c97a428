#!/usr/bin/env python3
"""Regenerate benchmarks/README.md and the README's headline table from benchmarks/*/*.json.

python scripts/bench_summary.py          # rewrite the summary
python scripts/bench_summary.py --check  # exit 1 when the summary is stale
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from saccade_ros.bench import results  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check, exit 1 when stale")
    args = parser.parse_args()
    docs = results.load_all(REPO)
    path = REPO / results.RESULTS_DIR / results.SUMMARY_NAME
    readme = REPO / "README.md"
    if args.check:
        stale = []
        if (path.read_text() if path.exists() else "") != results.render_summary(docs):
            stale.append(path)
        text = readme.read_text()
        if results.with_headline(text, docs) != text:
            stale.append(readme)
        for p in stale:
            print(f"{p.relative_to(REPO)} is stale: run python scripts/bench_summary.py")
        return 1 if stale else 0
    results.write_summary(REPO)
    print(f"wrote {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
