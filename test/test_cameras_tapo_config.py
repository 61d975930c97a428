"""Tapo settings from camera_driver parameters: defaults, validation naming the parameter."""

from __future__ import annotations

import pytest

from saccade_ros.cameras.tapo_config import tapo_config_from_params


def test_config_from_params_and_secrets_stay_out_of_repr():
    params = {
        "tapo.host": "192.168.1.50",
        "pan_min": -2.0,
        "pan_max": 2.0,
        "tilt_min": -0.4,
        "tilt_max": 0.5,
        "latency": 0.6,
        "tapo.control_password": "cloud-secret",
        "tapo.rtsp_user": "cam",
        "tapo.rtsp_password": "rtsp-secret",
        "tapo.stream_quality": "sd",
    }
    cfg = tapo_config_from_params(params)
    assert cfg.rtsp.path == "stream2" and cfg.rtsp.user == "cam"
    assert cfg.limits.pan_max == 2.0 and cfg.move_latency == 0.6
    assert cfg.control_user == "admin" and cfg.calibrate_on_start is True
    assert "secret" not in repr(cfg)


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ({"tapo.host": ""}, "parameter tapo.host is empty"),
        ({"tapo.min_step": -1.0}, "parameter tapo.min_step must be in"),
        ({"latency": -1.0}, "parameter latency must be in"),
        ({"tapo.stream_quality": "uhd"}, "'hd' or 'sd'"),
        ({"tapo.rtsp_transport": "http"}, "parameter tapo.rtsp_transport must be"),
        ({"tapo.rtsp_timeout": 0.0}, "parameter tapo.rtsp_timeout must be"),
    ],
)
def test_invalid_parameters_are_named(override, match):
    with pytest.raises(ValueError, match=match):
        tapo_config_from_params({"tapo.host": "192.168.1.50", **override})
