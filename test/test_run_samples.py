"""Recorded run samples: the ground-truth JSON the simulator publishes, parsed."""

from __future__ import annotations

import pytest

from saccade_ros.run.samples import truth_from_json


def test_truth_json_parses_and_rejects_garbage():
    ts = truth_from_json(
        '{"stamp": 1.5, "pan": 0.1, "tilt": 0.2, "targets": [{"id": "a", "class": "person",'
        ' "pan": 0.3, "tilt": 0.0, "in_view": true, "box": [0.1, 0.2, 0.3, 0.4]}]}'
    )
    assert ts.stamp == 1.5 and ts.targets[0].box == (0.1, 0.2, 0.3, 0.4)
    with pytest.raises(ValueError, match="malformed ground truth"):
        truth_from_json('{"pan": 0}')
