"""Tapo camera settings: the frozen ``TapoConfig``, the driver's parameters and their parsing.

``PARAMETERS`` and ``COMMON_DEFAULTS`` are the registry contract
(:mod:`saccade_ros.cameras.registry`); :func:`tapo_config_from_params` turns camera_driver
parameter values into a validated ``TapoConfig``, naming the parameter on an invalid value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from saccade_ros.cameras.base import JointLimits
from saccade_ros.cameras.rtsp import RtspConfig, tapo_path
from saccade_ros.params_spec import ParamSpec

#: Default soft limits: pan ±160° (a C200/C210 turns about ±170°), tilt ±30° around level.
TAPO_LIMITS = JointLimits(
    pan_min=-math.radians(160.0),
    pan_max=math.radians(160.0),
    tilt_min=-math.radians(30.0),
    tilt_max=math.radians(30.0),
)


@dataclass(frozen=True)
class TapoConfig:
    """Settings of a Tapo pan/tilt camera (radians, seconds).

    Attributes
    ----------
    host : str
        Camera IP address.
    control_user, control_password : str
        Login for pan/tilt (pytapo). Current firmware: user ``admin`` and the password of
        the TP-Link (Tapo app) cloud account; "Third-Party Compatibility" must be on in the
        app (Me > Tapo Lab > Third-Party Compatibility). Older firmware also accepts the
        camera account.
    rtsp_user, rtsp_password : str
        The camera account for the video stream (Tapo app > camera > Advanced settings >
        Camera account).
    stream_quality : str
        ``hd`` (``/stream1``) or ``sd`` (``/stream2``).
    limits : JointLimits
        Soft limits; targets are clamped into them. Keep them a few degrees inside the
        mechanical range so that normal moves never hit an end stop.
    pan_speed, tilt_speed : float
        rad/s, motor speeds of the move-time model.
    move_latency : float
        s, from sending ``moveMotor`` to the start of the motion.
    settle_time : float
        s, after the modelled end of a move during which the state still says ``moving``.
    min_step : float
        rad; an axis whose remaining error is below this is not moved (the motor ignores or
        overshoots tiny steps). Moves are also rounded to whole degrees.
    calibrate_on_start : bool
        Run the calibration sweep at start-up so that the estimate starts at home.
    rezero_on_end_stop : bool
        On error -64304 (end stop), run the calibration sweep and retry the target once.
    calibration_time : float
        s the calibration sweep takes (state says ``moving``; commands wait).
    home_pan, home_tilt : float
        rad, where the camera points after calibration, in the package convention; also
        the assumed start position without ``calibrate_on_start``.
    invert_pan, invert_tilt : bool
        Flip an axis (camera mounted upside down).
    retry_initial, retry_max : float
        s, backoff for reconnecting to an unreachable camera / retrying a busy motor.
    rtsp : RtspConfig
        Derived stream settings (built by :func:`tapo_config_from_params`).
    """

    host: str
    control_user: str = "admin"
    control_password: str = field(default="", repr=False)
    rtsp_user: str = ""
    rtsp_password: str = field(default="", repr=False)
    stream_quality: str = "hd"
    limits: JointLimits = TAPO_LIMITS
    pan_speed: float = math.radians(30.0)
    tilt_speed: float = math.radians(20.0)
    move_latency: float = 0.4
    settle_time: float = 0.3
    min_step: float = math.radians(2.0)
    calibrate_on_start: bool = True
    rezero_on_end_stop: bool = True
    calibration_time: float = 25.0
    home_pan: float = 0.0
    home_tilt: float = 0.0
    invert_pan: bool = False
    invert_tilt: bool = False
    retry_initial: float = 1.0
    retry_max: float = 30.0
    rtsp: RtspConfig | None = None

    def __post_init__(self) -> None:
        if not self.host:
            raise ValueError("host must be the camera's IP address, got an empty string")
        tapo_path(self.stream_quality)  # validates hd/sd
        checks = {
            "pan_speed": (self.pan_speed, 1e-3, 10.0),
            "tilt_speed": (self.tilt_speed, 1e-3, 10.0),
            "move_latency": (self.move_latency, 0.0, 10.0),
            "settle_time": (self.settle_time, 0.0, 10.0),
            "min_step": (self.min_step, 0.0, math.radians(20.0)),
            "calibration_time": (self.calibration_time, 0.0, 120.0),
            "home_pan": (self.home_pan, -math.pi, math.pi),
            "home_tilt": (self.home_tilt, -math.pi / 2, math.pi / 2),
            "retry_initial": (self.retry_initial, 0.01, 600.0),
            "retry_max": (self.retry_max, 0.01, 3600.0),
        }
        for name, (value, lo, hi) in checks.items():
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"{name} must be in [{lo:g}, {hi:g}], got {value}")
        if self.retry_max < self.retry_initial:
            raise ValueError(
                f"retry_max ({self.retry_max}) must be >= retry_initial ({self.retry_initial})"
            )
        if self.rtsp is None:
            object.__setattr__(
                self,
                "rtsp",
                RtspConfig(
                    host=self.host,
                    user=self.rtsp_user,
                    password=self.rtsp_password,
                    path=tapo_path(self.stream_quality),
                ),
            )


# -- the parameters (saccade_ros.cameras.registry) ------------------------------------------

#: The driver's own parameters, declared by camera_driver as ``tapo.<name>``.
PARAMETERS = (
    ParamSpec("host", "", "camera IP address (Tapo app > camera > Device info)"),
    ParamSpec("control_user", "admin", "pan/tilt login user (pytapo): admin"),
    ParamSpec(
        "control_password",
        "",
        "pan/tilt login password: your TP-Link (Tapo app) account password; empty = "
        "environment variable TAPO_CONTROL_PASSWORD",
    ),
    ParamSpec("rtsp_user", "", "camera account user (Advanced settings > Camera account)"),
    ParamSpec(
        "rtsp_password",
        "",
        "camera account password; empty = environment variable TAPO_RTSP_PASSWORD",
    ),
    ParamSpec("stream_quality", "hd", "hd (/stream1) or sd (/stream2)", choices=("hd", "sd")),
    ParamSpec("rtsp_port", 554, "RTSP port"),
    ParamSpec("rtsp_transport", "tcp", "RTSP transport", choices=("tcp", "udp")),
    ParamSpec("rtsp_timeout", 5.0, "s, FFmpeg open/read timeout before a reconnect"),
    ParamSpec("frame_latency", 0.0, "s, subtracted from the arrival time to estimate capture time"),
    ParamSpec("resize", True, "resize frames to width x height (False: native size)"),
    ParamSpec("min_step", math.radians(2.0), "rad, smallest move sent to the motor"),
    ParamSpec("settle_time", 0.3, "s, still 'moving' after the modelled end of a move"),
    ParamSpec("calibrate_on_start", True, "run the calibration sweep at start-up"),
    ParamSpec("rezero_on_end_stop", True, "calibrate and retry when a move hits an end stop"),
    ParamSpec("calibration_time", 25.0, "s, duration of the calibration sweep"),
    ParamSpec("home_pan", 0.0, "rad, pan after calibration (package convention)"),
    ParamSpec("home_tilt", 0.0, "rad, tilt after calibration (package convention)"),
    ParamSpec("invert_pan", False, "flip pan (camera mounted upside down)"),
    ParamSpec("invert_tilt", False, "flip tilt (camera mounted upside down)"),
)

#: camera_driver's common parameters with Tapo defaults (registry ``COMMON_DEFAULTS``): the
#: soft limits, the move-time model and a 16:9 C200/C210 picture, as in config/tapo.yaml.
COMMON_DEFAULTS: Mapping[str, Any] = MappingProxyType(
    {
        "width": 640,
        "height": 360,
        "hfov": 1.2,
        "vfov": 0.7,
        "pan_min": TAPO_LIMITS.pan_min,
        "pan_max": TAPO_LIMITS.pan_max,
        "tilt_min": TAPO_LIMITS.tilt_min,
        "tilt_max": TAPO_LIMITS.tilt_max,
        "pan_speed": TapoConfig.pan_speed,
        "tilt_speed": TapoConfig.tilt_speed,
        "latency": TapoConfig.move_latency,
        "publish_ground_truth": False,
    }
)

# Config field -> node parameter, so that errors name what the user must change.
_PARAM_NAMES = {
    "pan_speed": "pan_speed",
    "tilt_speed": "tilt_speed",
    "move_latency": "latency",
    **{p.name: f"tapo.{p.name}" for p in PARAMETERS},
}


def tapo_config_from_params(params: Mapping[str, Any]) -> TapoConfig:
    """Build a ``TapoConfig`` from the camera_driver parameters (``tapo.*`` + common ones).

    Raises ``ValueError`` naming the parameter for an invalid value.
    """

    def p(name: str) -> Any:
        key = f"tapo.{name}"
        if key in params:
            return params[key]
        return next(d.default for d in PARAMETERS if d.name == name)

    try:
        host = str(p("host")).strip()
        if not host:
            raise ValueError(
                "parameter tapo.host is empty: set it to the camera's IP address (Tapo app > "
                "camera > Device info), e.g. in config/tapo.yaml"
            )
        limits = JointLimits(
            float(params.get("pan_min", TAPO_LIMITS.pan_min)),
            float(params.get("pan_max", TAPO_LIMITS.pan_max)),
            float(params.get("tilt_min", TAPO_LIMITS.tilt_min)),
            float(params.get("tilt_max", TAPO_LIMITS.tilt_max)),
        )
        quality = str(p("stream_quality"))
        rtsp = RtspConfig(
            host=host,
            user=str(p("rtsp_user")),
            password=str(p("rtsp_password")),
            port=int(p("rtsp_port")),
            path=tapo_path(quality),
            transport=str(p("rtsp_transport")),
            read_timeout=float(p("rtsp_timeout")),
            open_timeout=float(p("rtsp_timeout")),
            latency=float(p("frame_latency")),
        )
        d = TapoConfig(host=host)
        return TapoConfig(
            host=host,
            control_user=str(p("control_user")),
            control_password=str(p("control_password")),
            rtsp_user=rtsp.user,
            rtsp_password=rtsp.password,
            stream_quality=quality,
            limits=limits,
            pan_speed=float(params.get("pan_speed", d.pan_speed)),
            tilt_speed=float(params.get("tilt_speed", d.tilt_speed)),
            move_latency=float(params.get("latency", d.move_latency)),
            settle_time=float(p("settle_time")),
            min_step=float(p("min_step")),
            calibrate_on_start=bool(p("calibrate_on_start")),
            rezero_on_end_stop=bool(p("rezero_on_end_stop")),
            calibration_time=float(p("calibration_time")),
            home_pan=float(p("home_pan")),
            home_tilt=float(p("home_tilt")),
            invert_pan=bool(p("invert_pan")),
            invert_tilt=bool(p("invert_tilt")),
            rtsp=rtsp,
        )
    except ValueError as err:
        text = str(err)
        first = text.split(" ", 1)[0]
        if first in _PARAM_NAMES and not text.startswith("parameter"):
            text = f"parameter {_PARAM_NAMES[first]}{text[len(first) :]}"
        elif first in ("read_timeout", "open_timeout"):
            text = f"parameter tapo.rtsp_timeout{text[len(first) :]}"
        elif first in ("latency",):
            text = f"parameter tapo.frame_latency{text[len(first) :]}"
        elif first in ("port", "transport"):
            text = f"parameter tapo.rtsp_{first}{text[len(first) :]}"
        raise ValueError(text) from None
