"""The run's summary.png (matplotlib): fixation trajectory, coverage, entropy, detections."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from saccade_ros.run.samples import RunSamples

if TYPE_CHECKING:  # report.py imports this module
    from saccade_ros.run.report import ReportConfig


def plot_summary(s: RunSamples, metrics: dict, cfg: ReportConfig, path: str | Path) -> Path:
    """Save the summary PNG: fixation trajectory, coverage, entropy, detections over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    t0 = s.t0
    ax = axes[0]
    if s.joints:
        jt = np.array([[j.stamp - t0, j.pan, j.tilt] for j in s.joints])
        ax.plot(jt[:, 0], np.degrees(jt[:, 1]), label="pan")
        ax.plot(jt[:, 0], np.degrees(jt[:, 2]), label="tilt")
    if s.truth:
        ids = sorted({tg.id for ts in s.truth for tg in ts.targets})
        for tid in ids:
            pts = [
                (ts.stamp - t0, tg.pan)
                for ts in s.truth
                for tg in ts.targets
                if tg.id == tid and tg.cls in cfg.target_classes
            ]
            if pts:
                p = np.array(pts)
                ax.plot(p[:, 0], np.degrees(p[:, 1]), "--", lw=1, label=f"{tid} pan (truth)")
    ax.set_ylabel("angle (deg)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=7)
    ax.set_title("fixation trajectory")
    cov = np.array(metrics["coverage_over_time"]).reshape(-1, 2)
    axes[1].plot(cov[:, 0], cov[:, 1] * 100, color="tab:green")
    axes[1].set_ylabel("blocks covered (%)")
    axes[1].set_ylim(0, 105)
    ent = np.array([[p.arrival - t0, p.belief_entropy_bits] for p in s.planner]).reshape(-1, 2)
    axes[2].plot(ent[:, 0], ent[:, 1], color="tab:purple")
    axes[2].set_ylabel("belief entropy (bits)")
    if s.detections:
        dt = np.array([[d.stamp - t0, len(d.detections)] for d in s.detections])
        axes[3].step(dt[:, 0], dt[:, 1], where="post", color="tab:orange", label="detections")
    if s.truth:
        iv = np.array(
            [
                [
                    ts.stamp - t0,
                    sum(tg.in_view and tg.cls in cfg.target_classes for tg in ts.targets),
                ]
                for ts in s.truth
            ]
        )
        axes[3].step(
            iv[:, 0],
            iv[:, 1],
            where="post",
            color="tab:blue",
            alpha=0.6,
            label="targets in view (truth)",
        )
    axes[3].set_ylabel("count")
    axes[3].set_xlabel("time (s)")
    if axes[3].get_legend_handles_labels()[0]:
        axes[3].legend(loc="upper right", fontsize=7)
    fig.suptitle(
        f"saccades {metrics['saccades']}, final coverage {metrics['final_coverage']}, "
        f"first target detection {metrics['time_to_first_target_detection_s']} s"
    )
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
