"""Simulated pan/tilt camera: pinhole rendering of the world, hardware-like kinematics, truth."""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np

from saccade_ros.cameras.base import Frame, JointLimits, PanTiltState
from saccade_ros.cameras.world import Scenario, World, load_scenario

# body frame: x forward, y left, z up (REP-103); optical frame: x right, y down, z forward
_BODY_TO_OPTICAL = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def rotation(pan: float, tilt: float) -> np.ndarray:
    """Camera body -> world rotation, shape (3, 3): pan about +z, then tilt about +y (down)."""
    cp, sp, ct, st = math.cos(pan), math.sin(pan), math.cos(tilt), math.sin(tilt)
    Rz = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])
    return Rz @ Ry


def direction(pan: np.ndarray | float, tilt: np.ndarray | float) -> np.ndarray:
    """Unit world vectors of pan/tilt directions, shape (..., 3) (tilt positive = down)."""
    pan, tilt = np.asarray(pan, np.float64), np.asarray(tilt, np.float64)
    return np.stack(
        [np.cos(tilt) * np.cos(pan), np.cos(tilt) * np.sin(pan), -np.sin(tilt)], axis=-1
    )


@dataclass(frozen=True)
class PinholeModel:
    """An ideal pinhole camera; pixel (u, v) index coordinates, (0, 0) = top-left pixel centre.

    ``fx = (width/2) / tan(hfov/2)``, ``fy = (height/2) / tan(vfov/2)`` (pixels need not be
    square when hfov/vfov do not match the aspect ratio), principal point at the image centre.
    """

    width: int = 640
    height: int = 480
    hfov: float = math.radians(60.0)
    vfov: float = math.radians(45.0)

    def __post_init__(self) -> None:
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise ValueError(
                f"width and height must be in 16..4096 px, got {self.width}x{self.height}"
            )
        for name in ("hfov", "vfov"):
            v = getattr(self, name)
            if not (math.isfinite(v) and math.radians(5) <= v <= math.radians(120)):
                raise ValueError(f"{name} must be in [5°, 120°] (rad), got {v}")

    @property
    def K(self) -> np.ndarray:
        """Intrinsic matrix, shape (3, 3)."""
        fx = (self.width / 2) / math.tan(self.hfov / 2)
        fy = (self.height / 2) / math.tan(self.vfov / 2)
        return np.array(
            [[fx, 0.0, (self.width - 1) / 2], [0.0, fy, (self.height - 1) / 2], [0.0, 0.0, 1.0]]
        )

    def project(self, points: np.ndarray, pan: float, tilt: float) -> tuple[np.ndarray, np.ndarray]:
        """Project world points/directions into the image at pan/tilt.

        Parameters
        ----------
        points : array, shape (N, 3)

        Returns
        -------
        uv : array, shape (N, 2), pixel index coordinates (NaN behind the camera)
        in_front : array, shape (N,), bool
        """
        opt = (_BODY_TO_OPTICAL @ rotation(pan, tilt).T @ np.asarray(points, float).T).T
        in_front = opt[:, 2] > 1e-6
        with np.errstate(divide="ignore", invalid="ignore"):
            uvw = (self.K @ opt.T).T
            uv = uvw[:, :2] / uvw[:, 2:3]
        uv[~in_front] = np.nan
        return uv, in_front


#: Default joint range of the simulated camera: pan ±90°, tilt -30° (up) .. +30° (down).
SIM_LIMITS = JointLimits(
    pan_min=-math.pi / 2, pan_max=math.pi / 2, tilt_min=-math.pi / 6, tilt_max=math.pi / 6
)


@dataclass(frozen=True)
class SimCameraConfig:
    """Settings of the simulated camera (radians, seconds).

    Attributes
    ----------
    camera : PinholeModel
    limits : JointLimits
        Default sim range: pan ±90°, tilt -30°..+30° (positive = down).
    pan_speed, tilt_speed : float
        rad/s, maximum joint speeds (constant-speed moves, each axis on its own).
    latency : float
        s, delay between ``command()`` and the start of the move.
    frame_rate : float
        Hz, frames are captured at ``t0 + k / frame_rate``.
    exposure : float
        s, shutter time: frames taken while moving are blurred over this interval.
    initial_pan, initial_tilt : float
        rad, start position (clamped to the limits).
    px_per_deg : float
        Resolution of the background panorama.
    map_step : int
        The pan/tilt -> panorama map is computed exactly every ``map_step`` pixels and
        interpolated in between (1 = exact at every pixel).
    """

    camera: PinholeModel = PinholeModel()
    limits: JointLimits = SIM_LIMITS
    pan_speed: float = math.radians(120.0)
    tilt_speed: float = math.radians(90.0)
    latency: float = 0.05
    frame_rate: float = 15.0
    exposure: float = 0.02
    initial_pan: float = 0.0
    initial_tilt: float = 0.0
    px_per_deg: float = 10.0
    map_step: int = 8

    def __post_init__(self) -> None:
        checks = {
            "pan_speed": (self.pan_speed, 1e-3, 50.0),
            "tilt_speed": (self.tilt_speed, 1e-3, 50.0),
            "latency": (self.latency, 0.0, 5.0),
            "frame_rate": (self.frame_rate, 0.1, 240.0),
            "exposure": (self.exposure, 0.0, 1.0),
            "initial_pan": (self.initial_pan, -math.pi, math.pi),
            "initial_tilt": (self.initial_tilt, -math.pi / 2, math.pi / 2),
            "px_per_deg": (self.px_per_deg, 1.0, 40.0),
        }
        for name, (value, lo, hi) in checks.items():
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"{name} must be in [{lo}, {hi}], got {value}")
        if not (isinstance(self.map_step, int) and 1 <= self.map_step <= 64):
            raise ValueError(f"map_step must be an integer in 1..64, got {self.map_step!r}")


@dataclass(frozen=True)
class TargetTruth:
    """Where one world object is, as seen by the camera at ``stamp`` (for metrics only).

    Attributes
    ----------
    id, cls : str
    pan, tilt : float
        rad, direction of the object's centre.
    width, height : float
        rad, angular size of the object's box (when on the horizon).
    in_view : bool
        The object's centre projects inside the image.
    box : tuple of float or None
        The object's box clipped to the image, normalised ``x1, y1, x2, y2`` (as Detections);
        None when no part of it is in the image.
    visible_fraction : float
        Fraction of the box's image area inside the image.
    """

    id: str
    cls: str
    pan: float
    tilt: float
    width: float
    height: float
    in_view: bool
    box: tuple[float, float, float, float] | None
    visible_fraction: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (``class`` key for the class name)."""
        return {
            "id": self.id,
            "class": self.cls,
            "pan": self.pan,
            "tilt": self.tilt,
            "width": self.width,
            "height": self.height,
            "in_view": self.in_view,
            "box": None if self.box is None else [float(v) for v in self.box],
            "visible_fraction": self.visible_fraction,
        }


def truth_document(
    stamp: float,
    pan: float,
    tilt: float,
    targets: list[TargetTruth],
    scene_t: float | None = None,
) -> dict[str, Any]:
    """The ``sim/ground_truth`` JSON document (docs/cameras.md): for metrics only.

    ``{"stamp": s, "pan": rad, "tilt": rad, "scene_t": s, "targets": [{"id", "class", "pan",
    "tilt", "width", "height", "in_view", "box": [x1, y1, x2, y2] normalised or null,
    "visible_fraction"}]}``; ``scene_t`` (the scenario's clock: seconds since the camera's
    first frame) only when given.
    """
    doc = {
        "stamp": float(stamp),
        "pan": float(pan),
        "tilt": float(tilt),
        "targets": [t.to_dict() for t in targets],
    }
    if scene_t is not None:
        doc["scene_t"] = float(scene_t)
    return doc


class Kinematics:
    """Constant-speed pan/tilt joints with command latency, evaluated analytically.

    The state at any time after the oldest kept segment follows from the commands alone,
    so it does not depend on how often it is queried.
    """

    def __init__(self, config: SimCameraConfig, t0: float) -> None:
        self._cfg = config
        p, t = config.limits.clamp(config.initial_pan, config.initial_tilt)
        # segments: (start time, start pan, start tilt, target pan, target tilt)
        self._seg: list[tuple[float, float, float, float, float]] = [(t0, p, t, p, t)]

    def command(self, pan: float, tilt: float, now: float) -> tuple[float, float]:
        """Queue a move to the (clamped) target, starting at ``now + latency``; returns it."""
        if not (math.isfinite(pan) and math.isfinite(tilt) and math.isfinite(now)):
            raise ValueError(f"command needs finite pan, tilt, now; got {pan}, {tilt}, {now}")
        pan, tilt = self._cfg.limits.clamp(pan, tilt)
        t_start = max(now + self._cfg.latency, self._seg[-1][0])
        p0, t0_, _, _, _ = self._evaluate(t_start)
        self._seg.append((t_start, p0, t0_, pan, tilt))
        # keep two seconds of history for queries slightly in the past
        while len(self._seg) > 2 and self._seg[1][0] < now - 2.0:
            self._seg.pop(0)
        return pan, tilt

    def _evaluate(self, t: float) -> tuple[float, float, float, float, bool]:
        i = max(0, bisect.bisect_right(self._seg, t, key=lambda s: s[0]) - 1)
        ts, p0, t0, pg, tg = self._seg[i]
        dt = max(0.0, t - ts)

        def axis(x0: float, goal: float, vmax: float) -> tuple[float, float]:
            d = goal - x0
            step = vmax * dt
            if abs(d) <= step:
                return goal, 0.0
            return x0 + math.copysign(step, d), math.copysign(vmax, d)

        p, vp = axis(p0, pg, self._cfg.pan_speed)
        q, vq = axis(t0, tg, self._cfg.tilt_speed)
        return p, q, vp, vq, (vp != 0.0 or vq != 0.0)

    def state(self, t: float) -> PanTiltState:
        """Position (rad), velocity (rad/s) and ``moving`` at time ``t``."""
        p, q, vp, vq, moving = self._evaluate(t)
        return PanTiltState(p, q, t, vp, vq, moving)

    @property
    def target(self) -> tuple[float, float]:
        """The last commanded (clamped) target."""
        return self._seg[-1][3], self._seg[-1][4]


class Renderer:
    """Renders the world through a pinhole camera: background remap + perspective photo boards.

    The background map for a pan/tilt is computed on a coarse grid and interpolated, and
    cached until the camera moves; each object is warped with its own plane-to-image
    homography into only the pixels it covers.
    """

    def __init__(self, world: World, camera: PinholeModel, map_step: int = 8) -> None:
        self.world = world
        self.camera = camera
        self.map_step = int(map_step)
        W, H = camera.width, camera.height
        K = camera.K
        us = np.arange(0, W + map_step, map_step, dtype=np.float64)
        vs = np.arange(0, H + map_step, map_step, dtype=np.float64)
        self._grid_size = (len(us), len(vs))
        u, v = np.meshgrid(us, vs)
        opt = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
        self._rays_body = (opt @ _BODY_TO_OPTICAL).reshape(-1, 3)  # optical -> body (P^T)
        self._map_key: tuple[float, float] | None = None
        self._maps: tuple[np.ndarray, np.ndarray] | None = None
        fy = K[1, 1]
        # pre-scale photos (area filter) to about the size they appear, against aliasing
        self._sprites = []
        for spec, sprite in zip(world.objects, world.sprites, strict=True):
            target_h = 2.0 * math.tan(spec.height / 2) * fy * 1.5
            s = min(1.0, max(target_h, 8.0) / sprite.image.shape[0])
            img = sprite.image
            if s < 1.0:
                size = (max(2, round(img.shape[1] * s)), max(2, round(img.shape[0] * s)))
                img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
            sx, sy = img.shape[1] / sprite.image.shape[1], img.shape[0] / sprite.image.shape[0]
            bx0, by0, bx1, by1 = sprite.box
            alpha = np.full((*img.shape[:2], 1), 255, np.uint8)
            bgra = np.ascontiguousarray(np.concatenate([img, alpha], axis=2))
            self._sprites.append((bgra, (bx0 * sx, by0 * sy, bx1 * sx, by1 * sy)))

    # -- background ------------------------------------------------------------------------

    def _background_maps(self, pan: float, tilt: float) -> tuple[np.ndarray, np.ndarray]:
        key = (round(pan, 9), round(tilt, 9))
        if self._map_key == key and self._maps is not None:
            return self._maps
        pano_h, pano_w = self.world.panorama.shape[:2]
        d = self._rays_body @ rotation(pan, tilt).T
        # longitude relative to the camera heading is continuous over the image
        heading = np.array([math.cos(pan), math.sin(pan)])
        side = np.array([-math.sin(pan), math.cos(pan)])
        rel = np.arctan2(d[:, :2] @ side, d[:, :2] @ heading)
        lon = pan + rel
        elev = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
        # unwrapped panorama x; remap wraps it around (BORDER_WRAP)
        x = (math.pi - lon) * (pano_w / (2 * math.pi))  # column i is at lon = pi - i*res
        y = (math.pi / 2 - elev) * (pano_h / math.pi) - 0.5
        gw, gh = self._grid_size
        grid = np.dstack([x.reshape(gh, gw), y.reshape(gh, gw)]).astype(np.float32)
        # bilinear upsampling that puts grid node (i, j) exactly on pixel (i*step, j*step)
        step = float(self.map_step)
        up = np.array([[step, 0.0, 0.0], [0.0, step, 0.0]])
        size = (self.camera.width, self.camera.height)
        full = cv2.warpAffine(grid, up, size, flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE)  # fmt: skip
        self._maps = cv2.convertMaps(full, None, cv2.CV_16SC2)
        self._map_key = key
        return self._maps

    # -- objects -----------------------------------------------------------------------------

    def _board(self, i: int, pan_t: float, tilt_t: float, pan: float, tilt: float):
        """Homography sprite px -> image px of object ``i`` and its box corners in the image."""
        spec = self.world.objects[i]
        bgra, box = self._sprites[i]
        hs, ws = bgra.shape[:2]
        h = 2.0 * math.tan(spec.height / 2)
        w = h * ws / hs
        c = np.array([math.cos(pan_t), math.sin(pan_t), -math.tan(tilt_t)])
        r = np.array([math.sin(pan_t), -math.cos(pan_t), 0.0])  # board's right
        up = np.array([0.0, 0.0, 1.0])
        T = np.stack(
            [
                r * (w / ws),
                -up * (h / hs),
                c + r * w * (0.5 / ws - 0.5) + up * h * (0.5 - 0.5 / hs),
            ],
            axis=1,
        )
        M = _BODY_TO_OPTICAL @ rotation(pan, tilt).T @ T  # sprite px -> optical ray
        corners = np.array([[-0.5, -0.5, 1], [ws - 0.5, -0.5, 1], [ws - 0.5, hs - 0.5, 1],
                            [-0.5, hs - 0.5, 1]], float)  # fmt: skip
        z = (M @ corners.T)[2]
        if np.any(z <= 1e-3):
            return None
        Hm = self.camera.K @ M
        Hm = Hm / Hm[2, 2]
        bx0, by0, bx1, by1 = box
        bc = np.array([[bx0 - 0.5, by0 - 0.5, 1], [bx1 - 0.5, by0 - 0.5, 1],
                       [bx1 - 0.5, by1 - 0.5, 1], [bx0 - 0.5, by1 - 0.5, 1]], float)  # fmt: skip
        pc = (Hm @ corners.T).T
        pb = (Hm @ bc.T).T
        return Hm, pc[:, :2] / pc[:, 2:3], pb[:, :2] / pb[:, 2:3]

    def render(self, pan: float, tilt: float, t: float, blur_px: tuple[float, float] = (0, 0)):
        """Render the frame at camera pan/tilt and world time ``t``.

        Parameters
        ----------
        blur_px : (dx, dy)
            Image-space motion during the exposure, pixels; blurred along it when >= 1 px.

        Returns
        -------
        image : array, shape (height, width, 3), uint8 BGR
        """
        W, H = self.camera.width, self.camera.height
        mx, my = self._background_maps(pan, tilt)
        frame = cv2.remap(self.world.panorama, mx, my, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_WRAP)  # fmt: skip
        positions = self.world.positions(t)
        present = self.world.present(t)
        # paint far-to-near is meaningless on unit-distance boards; paint in scenario order
        for i in np.flatnonzero(present):
            b = self._board(i, positions[i, 0], positions[i, 1], pan, tilt)
            if b is None:
                continue
            Hm, pc, _ = b
            x0 = max(0, math.floor(pc[:, 0].min()))
            y0 = max(0, math.floor(pc[:, 1].min()))
            x1 = min(W, math.ceil(pc[:, 0].max()) + 1)
            y1 = min(H, math.ceil(pc[:, 1].max()) + 1)
            if x1 <= x0 or y1 <= y0:
                continue
            shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
            warped = cv2.warpPerspective(
                self._sprites[i][0], shift @ Hm, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0),
            )  # fmt: skip
            a = warped[:, :, 3:4].astype(np.float32) * np.float32(1 / 255)
            roi = frame[y0:y1, x0:x1]
            roi[:] = (roi * (1 - a) + warped[:, :, :3] * a).astype(np.uint8)
        return _motion_blur(frame, blur_px)

    def truth(self, pan: float, tilt: float, t: float) -> list[TargetTruth]:
        """Ground truth for every object present at world time ``t``, camera at pan/tilt
        (an object before its ``appear_s`` or after its ``disappear_s`` is not listed)."""
        W, H = self.camera.width, self.camera.height
        positions = self.world.positions(t)
        present = self.world.present(t)
        out = []
        for i, spec in enumerate(self.world.objects):
            if not present[i]:
                continue
            pt, tt = float(positions[i, 0]), float(positions[i, 1])
            bgra, (bx0, by0, bx1, by1) = self._sprites[i]
            hs = bgra.shape[0]
            height = 2 * math.atan((by1 - by0) / hs * math.tan(spec.height / 2))
            width = 2 * math.atan((bx1 - bx0) / hs * math.tan(spec.height / 2))
            uv, front = self.camera.project(direction(pt, tt)[None], pan, tilt)
            cu, cv_ = float(uv[0, 0]), float(uv[0, 1])
            in_view = bool(front[0]) and -0.5 <= cu < W - 0.5 and -0.5 <= cv_ < H - 0.5
            b = self._board(i, pt, tt, pan, tilt)
            box, frac = None, 0.0
            if b is not None:
                pb = b[2]
                ex0, ey0 = (pb[:, 0].min() + 0.5) / W, (pb[:, 1].min() + 0.5) / H
                ex1, ey1 = (pb[:, 0].max() + 0.5) / W, (pb[:, 1].max() + 0.5) / H
                cx0, cy0 = max(ex0, 0.0), max(ey0, 0.0)
                cx1, cy1 = min(ex1, 1.0), min(ey1, 1.0)
                area = (ex1 - ex0) * (ey1 - ey0)
                if cx1 > cx0 and cy1 > cy0 and area > 0:
                    box = (float(cx0), float(cy0), float(cx1), float(cy1))
                    frac = float((cx1 - cx0) * (cy1 - cy0) / area)
            out.append(TargetTruth(spec.id, spec.cls, pt, tt, width, height, in_view, box, frac))
        return out


def _motion_blur(frame: np.ndarray, blur_px: tuple[float, float]) -> np.ndarray:
    """Blur ``frame`` along the image-space motion ``(dx, dy)`` pixels (a line kernel)."""
    dx, dy = (min(abs(v), 81.0) * (1 if v >= 0 else -1) for v in blur_px)
    length = math.hypot(dx, dy)
    if length < 1.0:
        return frame
    if abs(dy) < 1.0:
        return cv2.blur(frame, (max(1, round(abs(dx))), 1))
    if abs(dx) < 1.0:
        return cv2.blur(frame, (1, max(1, round(abs(dy)))))
    # diagonal: average up to 9 shifted copies, each pre-blurred along the dominant axis
    taps = min(9, math.ceil(length))
    seg = length / taps
    box = (max(1, round(seg * abs(dx) / length)), max(1, round(seg * abs(dy) / length)))
    pre = cv2.blur(frame, box) if box != (1, 1) else frame
    pad = math.ceil(max(abs(dx), abs(dy)) / 2) + 1
    padded = cv2.copyMakeBorder(pre, pad, pad, pad, pad, cv2.BORDER_REFLECT)
    h, w = frame.shape[:2]
    acc = np.zeros(frame.shape, np.uint16)
    for s in np.linspace(-0.5, 0.5, taps) * (taps - 1) / taps if taps > 1 else [0.0]:
        ox, oy = pad + round(s * dx), pad + round(s * dy)
        acc += padded[oy : oy + h, ox : ox + w]
    return (acc // taps).astype(np.uint8)


class SimPanTiltCamera:
    """A simulated pan/tilt camera implementing ``PanTiltCamera``, driven by ``now``.

    The first call fixes the clock origin ``t0`` (world time 0). Frames exist at
    ``t0 + k / frame_rate``; ``read_frame(now)`` returns the newest one not yet returned,
    rendered at its capture time. Ground truth comes from ``ground_truth``, which is not part
    of ``PanTiltCamera``: only metrics may use it, never the planner.

    Deterministic: the same world, seed, config and sequence of calls give the same frames.
    """

    def __init__(self, world: World, config: SimCameraConfig | None = None) -> None:
        self.config = config or SimCameraConfig()
        self.limits: JointLimits = self.config.limits
        self.world = world
        self.renderer = Renderer(world, self.config.camera, self.config.map_step)
        self._t0: float | None = None
        self._kin: Kinematics | None = None
        self._last_k = -1
        self._frames_from: float | None = None  # frame k is captured at this + k / frame_rate

    @classmethod
    def from_scenario(
        cls, scenario: str | Scenario, config: SimCameraConfig | None = None,
        seed: int | None = None,
    ) -> SimPanTiltCamera:  # fmt: skip
        """Build from a scenario name/path (``config/scenarios``) or a ``Scenario``."""
        config = config or SimCameraConfig()
        sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
        return cls(World(sc, seed=seed, px_per_deg=config.px_per_deg), config)

    def _start(self, now: float) -> Kinematics:
        if self._kin is None:
            if not math.isfinite(now):
                raise ValueError(f"now must be finite, got {now}")
            self._t0 = float(now)
            self._kin = Kinematics(self.config, self._t0)
        return self._kin

    def read_state(self, now: float) -> PanTiltState:
        """Pan/tilt state at ``now``."""
        return self._start(now).state(now)

    def command(self, pan: float, tilt: float, now: float) -> None:
        """Start a move to the absolute target (clamped again), after the command latency."""
        self._start(now).command(pan, tilt, now)

    @property
    def target(self) -> tuple[float, float]:
        """The last commanded target (rad, clamped), or the start position."""
        if self._kin is None:
            return self.limits.clamp(self.config.initial_pan, self.config.initial_tilt)
        return self._kin.target

    def read_frame(self, now: float) -> Frame | None:
        """The newest frame captured at or before ``now`` that was not returned yet."""
        kin = self._start(now)
        assert self._t0 is not None
        origin = self._t0 if self._frames_from is None else self._frames_from
        k = math.floor((now - origin) * self.config.frame_rate + 1e-9)
        if k <= self._last_k:
            return None
        self._last_k = k
        t_cap = origin + k / self.config.frame_rate
        s = kin.state(t_cap)
        K = self.config.camera.K
        e = self.config.exposure
        # pan + (turning left) moves the scene right in the image; tilt + (down) moves it up
        blur = (s.pan_velocity * e * K[0, 0], -s.tilt_velocity * e * K[1, 1])
        image = self.renderer.render(s.pan, s.tilt, t_cap - self._t0, blur)
        return Frame(image=image, stamp=t_cap, encoding="bgr8")

    def set_frame_rate(self, frame_rate: float) -> None:
        """Capture at ``frame_rate`` (Hz) from the last frame on: the next frame is one new
        period after it (a running camera's schedule stays exact, none is repeated).

        Raises
        ------
        ValueError
            Outside the config's range, naming it.
        """
        config = replace(self.config, frame_rate=float(frame_rate))
        if self._t0 is not None and self._last_k >= 0:
            origin = self._t0 if self._frames_from is None else self._frames_from
            self._frames_from = origin + self._last_k / self.config.frame_rate
            self._last_k = 0
        self.config = config

    def scene_time(self, stamp: float) -> float:
        """The scenario's clock at ``stamp``: seconds since the camera's first frame (what
        ``appear_s``, ``disappear_s`` and waypoints count from)."""
        self._start(stamp)
        assert self._t0 is not None
        return float(stamp) - self._t0

    def ground_truth(self, stamp: float) -> list[TargetTruth]:
        """Every present object's truth at ``stamp`` (the caller's clock), camera where it
        was then.

        For metrics and tests only: it is not part of ``PanTiltCamera`` on purpose.
        """
        kin = self._start(stamp)
        assert self._t0 is not None
        s = kin.state(stamp)
        return self.renderer.truth(s.pan, s.tilt, stamp - self._t0)

    def close(self) -> None:
        """Nothing to release."""


def sim_config_from_params(params: Mapping[str, Any]) -> SimCameraConfig:
    """Build a ``SimCameraConfig`` from plain parameter values (the node's names)."""
    return SimCameraConfig(
        camera=PinholeModel(
            int(params["width"]), int(params["height"]), float(params["hfov"]),
            float(params["vfov"]),
        ),
        limits=JointLimits(
            float(params["pan_min"]), float(params["pan_max"]), float(params["tilt_min"]),
            float(params["tilt_max"]),
        ),
        pan_speed=float(params["pan_speed"]),
        tilt_speed=float(params["tilt_speed"]),
        latency=float(params["latency"]),
        frame_rate=float(params["frame_rate"]),
        exposure=float(params.get("exposure", 0.02)),
        initial_pan=float(params["initial_pan"]),
        initial_tilt=float(params["initial_tilt"]),
    )  # fmt: skip


def make_camera(params: Mapping[str, Any]) -> SimPanTiltCamera:
    """Driver factory entry (``saccade_ros.cameras.registry``): the sim from node parameters.

    Uses the common parameters of ``sim_config_from_params`` plus ``scenario`` (name or YAML
    path), ``seed`` (-1: the scenario's own seed) and ``exposure``.
    """
    seed = int(params.get("seed", -1))
    if seed < -1:
        raise ValueError(f"seed must be >= 0, or -1 for the scenario's seed; got {seed}")
    scenario = str(params.get("scenario", "one_person"))
    return SimPanTiltCamera.from_scenario(
        scenario, sim_config_from_params(params), seed=None if seed == -1 else seed
    )
