"""The run folder: metrics.json and summary.png even for an empty run; the config explained."""

from __future__ import annotations

import math

import pytest

from saccade_ros.run.report import ReportConfig, write_report
from saccade_ros.run.samples import RunSamples

CFG = ReportConfig()


def test_empty_run_still_writes_a_report(tmp_path):
    m = write_report(RunSamples(t0=0.0, t_end=1.0), CFG, tmp_path)
    assert m["saccades"] == 0 and m["final_coverage"] is None
    assert m["latency"]["image_to_command_ms"]["median"] is None
    assert (tmp_path / "summary.png").exists()


def test_bad_config_is_explained():
    with pytest.raises(ValueError, match="pan_min < pan_max"):
        ReportConfig(pan_min=1.0, pan_max=0.0)
    with pytest.raises(ValueError, match="match_iou"):
        ReportConfig(match_iou=0.0)
    assert math.isfinite(ReportConfig().centre_fraction)
