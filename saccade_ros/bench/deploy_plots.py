"""saccade-deploy, step 5: the latency and memory figures (matplotlib, PNG).

``deploy_latency.png``: per engine and setting, the median pre-processing, inference and
post-processing times as stacked bars (perception above, the planner below, each on its own
scale); ``deploy_memory.png``: peak RSS per engine and setting, and the total of each
system configuration.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

STAGE_COLOURS = (("pre_ms", "pre-processing", "#4c72b0"), ("inference_ms", "inference", "#dd8452"))
STAGE_COLOURS += (("post_ms", "post-processing", "#55a868"),)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: str | Path, title: str) -> Path:
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _stacked(
    ax, rows: Sequence[Mapping[str, Any]], title: str, unit: str = "ms", legend: bool = True
) -> None:
    labels = [r["label"] for r in rows]
    left = [0.0] * len(rows)
    for key, name, colour in STAGE_COLOURS:
        values = [float(r.get(key) or 0.0) for r in rows]
        ax.barh(labels, values, left=left, color=colour, label=name)
        left = [a + b for a, b in zip(left, values, strict=True)]
    for y, (_r, x) in enumerate(zip(rows, left, strict=True)):
        ax.text(x, y, f" {x:.3g} {unit}", va="center", fontsize=8)
    ax.set_xlim(0, max(left) * 1.25 if left and max(left) > 0 else 1)
    ax.invert_yaxis()
    ax.set_xlabel(f"median {unit} per {'frame' if 'erception' in title else 'decision'}")
    ax.set_title(title, fontsize=10)
    if legend:
        ax.legend(fontsize=8, loc="lower right")


def plot_latency(rows: Sequence[Mapping[str, Any]], path: str | Path, title: str = "") -> Path:
    """Stacked pre / inference / post bars per measured row; perception and planner apart."""
    plt = _pyplot()
    ok = [r for r in rows if "error" not in r and "total_ms" in r]
    perception = [r for r in ok if r["part"] == "perception"]
    planner = [r for r in ok if r["part"] == "planner"]
    heights = [max(1, len(perception)), max(1, len(planner))]
    fig, axes = plt.subplots(
        2, 1, figsize=(9, 1.2 + 0.45 * sum(heights)), height_ratios=heights, squeeze=True
    )
    _stacked(axes[0], perception, "Perception: latency per frame (median)")
    _stacked(axes[1], planner, "Planner: latency per decision (median)", legend=False)
    return _save(plt, fig, path, title)


def plot_memory(
    rows: Sequence[Mapping[str, Any]],
    configs: Sequence[Mapping[str, Any]],
    path: str | Path,
    title: str = "",
    chosen: str = "",
) -> Path:
    """Peak RSS per measured row, and the total of each configuration (``chosen`` marked)."""
    plt = _pyplot()
    ok = [r for r in rows if "error" not in r and "rss_mb" in r]
    fig, axes = plt.subplots(
        1, 2, figsize=(11, 1.5 + 0.32 * max(len(ok), len(configs))), squeeze=True
    )
    colours = {"perception": "#4c72b0", "planner": "#8172b3"}
    ax = axes[0]
    ax.barh([r["label"] for r in ok], [r["rss_mb"] for r in ok],
            color=[colours[r["part"]] for r in ok])  # fmt: skip
    for y, r in enumerate(ok):
        ax.text(r["rss_mb"], y, f" {r['rss_mb']:.0f}", va="center", fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("peak RSS, MB (fresh process)")
    ax.set_title("Per engine and setting", fontsize=10)
    ax = axes[1]
    names = [f"{c['config']}: {c['perception']} + {c['planner']}" for c in configs]
    ax.barh(names, [c["perception_mb"] for c in configs], color=colours["perception"],
            label="perception")  # fmt: skip
    ax.barh(names, [c["planner_mb"] for c in configs], left=[c["perception_mb"] for c in configs],
            color=colours["planner"], label="planner")  # fmt: skip
    for y, c in enumerate(configs):
        mark = "  <- chosen" if c["config"] == chosen else ""
        ax.text(c["memory_mb"], y, f" {c['memory_mb']:.0f}{mark}", va="center", fontsize=7)
    ax.invert_yaxis()
    ax.tick_params(axis="y", labelsize=7)
    ax.set_xlabel("MB")
    ax.set_title("Per configuration (perception + planner)", fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    return _save(plt, fig, path, title)
