#!/usr/bin/env python3
"""Regenerate benchmarks/README.md from the results files under benchmarks/ (no measuring).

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
    want = results.render_summary(results.load_all(REPO))
    path = REPO / results.RESULTS_DIR / results.SUMMARY_NAME
    if args.check:
        have = path.read_text() if path.exists() else ""
        if have != want:
            print(f"{path.relative_to(REPO)} is stale: run python scripts/bench_summary.py")
            return 1
        return 0
    results.write_summary(REPO)
    print(f"wrote {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
