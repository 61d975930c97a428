"""The simulated world: scenario YAML, a procedural panoramic room and photo targets that move."""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from saccade_ros.resources import config_dirs, find_yaml

#: Image sources from scikit-image's bundled sample data, by scenario name.
#: ``crop`` is (x0, y0, x1, y1) in the original image (None = whole image) and ``box`` the
#: object's tight box inside the crop, (x0, y0, x1, y1) in crop pixels (None = whole crop).
#: The people are head-and-torso crops: the packaged SSD person detector finds them far more
#: reliably than the full photos (measured over a grid of view offsets, docs/cameras.md).
SOURCES: dict[str, dict[str, Any]] = {
    "astronaut": {"loader": "astronaut", "cls": "person", "crop": (0, 0, 372, 360),
                  "box": (14, 8, 366, 360)},
    "camera": {"loader": "camera", "cls": "person", "crop": (0, 60, 330, 420),
               "box": (0, 4, 330, 360)},
    "coffee": {"loader": "coffee", "cls": "cup", "crop": None, "box": None},
    "chelsea": {"loader": "chelsea", "cls": "cat", "crop": None, "box": None},
    "rocket": {"loader": "rocket", "cls": "rocket", "crop": None, "box": None},
    "coins": {"loader": "coins", "cls": "coins", "crop": None, "box": None},
    "moon": {"loader": "moon", "cls": "moon", "crop": None, "box": None},
}  # fmt: skip

MOTION_TYPES = ("static", "random_walk", "crossing", "waypoints")
BACKGROUND_STYLES = ("room", "plain")
_RANDOM_WALK_DT = 0.05  # s, step of the random-walk integrator
_RANDOM_WALK_TAU = 2.0  # s, velocity correlation time of the random walk
_RANDOM_WALK_WINDOW = 400  # steps kept (20 s) for queries slightly in the past
_RANDOM_WALK_MAX_CATCHUP = 6000  # steps (5 min) integrated at most to catch up a clock jump


class ScenarioError(ValueError):
    """A scenario file or mapping is invalid; the message names the field and the fix."""


@dataclass(frozen=True)
class MotionSpec:
    """How an object moves.

    Attributes
    ----------
    kind : str
        ``static``, ``random_walk`` (smooth random velocity, reflected at the bounds),
        ``crossing`` (constant pan speed between ``pan_range`` ends) or ``waypoints``
        (linear interpolation between timed points).
    speed : float
        rad/s: RMS speed of a random walk, or the crossing speed (sign = initial direction;
        positive = increasing pan, i.e. moving left in the image).
    pan_range, tilt_range : tuple of float
        rad, (min, max) bounds of the motion.
    wrap : bool
        Crossing only: jump back to the start at the end (True) or bounce (False).
    waypoints : tuple of (t_s, pan, tilt)
        Waypoints only: points in s, rad, rad, at least two, times strictly increasing
        from >= 0. Before the first time the object waits at the first point; after the last
        it stays at the last point, or with ``loop`` starts again from the first.
    loop : bool
        Waypoints only: repeat the path with period ``t_last - t_first``.
    """

    kind: str = "static"
    speed: float = 0.0
    pan_range: tuple[float, float] = (-math.pi / 2, math.pi / 2)
    tilt_range: tuple[float, float] = (-math.pi / 6, math.pi / 6)
    wrap: bool = False
    waypoints: tuple[tuple[float, float, float], ...] = ()
    loop: bool = False


@dataclass(frozen=True)
class ObjectSpec:
    """One object in the world: a photograph on an upright board facing the camera.

    Attributes
    ----------
    id : str
    source : str
        A key of ``SOURCES``; its ``cls`` is the object's class (``person`` for people).
    pan, tilt : float
        rad, direction of the board's centre at time 0 (tilt positive = below the horizon).
    height : float
        rad, angle the board subtends when it is on the horizon (the board stands at unit
        distance and is ``2*tan(height/2)`` tall).
    flip : bool
        Mirror the photo left-right.
    motion : MotionSpec
    appear, disappear : float
        s of world time: the object is in the world (drawn, and listed in the ground truth)
        for ``appear <= t < disappear``; 0 and inf = always.
    """

    id: str
    source: str
    pan: float
    tilt: float
    height: float
    flip: bool = False
    motion: MotionSpec = field(default_factory=MotionSpec)
    appear: float = 0.0
    disappear: float = math.inf

    def present(self, t: float) -> bool:
        """Whether the object is in the world at time ``t`` (s)."""
        return self.appear <= t < self.disappear

    @property
    def cls(self) -> str:
        """The object's class name (``person`` for the people sources)."""
        return str(SOURCES[self.source]["cls"])


@dataclass(frozen=True)
class Scenario:
    """A world description, as loaded from ``config/scenarios/<name>.yaml``."""

    name: str
    description: str = ""
    seed: int = 0
    background: str = "room"
    objects: tuple[ObjectSpec, ...] = ()


# ----------------------------------------------------------------------------- scenario YAML


def _require_mapping(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{where} must be a mapping, got {type(value).__name__}")
    return value


def _check_keys(value: Mapping[str, Any], allowed: Sequence[str], where: str) -> None:
    unknown = sorted(set(value) - set(allowed))
    if unknown:
        raise ScenarioError(
            f"{where}: unknown key(s) {unknown}; allowed keys are {sorted(allowed)}"
        )


def _number(value: Any, where: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(f"{where} must be a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x) or not lo <= x <= hi:
        raise ScenarioError(f"{where} must be finite and in [{lo}, {hi}], got {value!r}")
    return x


def _range_deg(value: Any, where: str, lo: float, hi: float) -> tuple[float, float]:
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 2:
        raise ScenarioError(f"{where} must be a list [min, max] in degrees, got {value!r}")
    a = _number(value[0], f"{where}[0]", lo, hi)
    b = _number(value[1], f"{where}[1]", lo, hi)
    if not a < b:
        raise ScenarioError(f"{where} must have min < max, got {value!r}")
    return math.radians(a), math.radians(b)


#: Keys a motion may have besides ``type``: a path of waypoints, or a speed and bounds.
_PATH_KEYS = ("waypoints", "loop")
_SPEED_KEYS = ("speed_deg", "pan_range_deg", "tilt_range_deg", "wrap")


def _parse_waypoints(value: Any, where: str) -> tuple[tuple[float, float, float], ...]:
    """``[[t_s, pan_deg, tilt_deg], ...]`` -> rows ``(t_s, pan, tilt)`` in s and rad."""
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) < 2:
        raise ScenarioError(
            f"{where} must be a list of at least two [t_s, pan_deg, tilt_deg] points, got {value!r}"
        )
    rows = []
    for i, point in enumerate(value):
        at = f"{where}[{i}]"
        if not isinstance(point, Sequence) or isinstance(point, str) or len(point) != 3:
            raise ScenarioError(f"{at} must be [t_s, pan_deg, tilt_deg], got {point!r}")
        t = _number(point[0], f"{at} t_s", 0.0, 1e6)
        if rows and not t > rows[-1][0]:
            raise ScenarioError(
                f"{at} t_s must be later than the point before ({rows[-1][0]:g} s), got {t:g}"
            )
        pan = math.radians(_number(point[1], f"{at} pan_deg", -180, 180))
        rows.append((t, pan, math.radians(_number(point[2], f"{at} tilt_deg", -80, 80))))
    return tuple(rows)


def _parse_motion(value: Any, where: str) -> MotionSpec:
    if value is None:
        return MotionSpec()
    m = _require_mapping(value, where)
    kind = m.get("type", "static")
    if kind not in MOTION_TYPES:
        raise ScenarioError(f"{where}.type must be one of {list(MOTION_TYPES)}, got {kind!r}")
    keys = _PATH_KEYS if kind == "waypoints" else _SPEED_KEYS
    _check_keys(m, ("type", *keys), f"{where} (type {kind})")
    if kind == "waypoints":
        if "waypoints" not in m:
            raise ScenarioError(f"{where}.waypoints is required for motion type 'waypoints'")
        loop = m.get("loop", False)
        if not isinstance(loop, bool):
            raise ScenarioError(f"{where}.loop must be true or false, got {loop!r}")
        return MotionSpec(kind, waypoints=_parse_waypoints(m["waypoints"], f"{where}.waypoints"),
                          loop=loop)  # fmt: skip
    speed = math.radians(_number(m.get("speed_deg", 0.0), f"{where}.speed_deg", -360, 360))
    pan_range = _range_deg(m.get("pan_range_deg", [-90, 90]), f"{where}.pan_range_deg", -180, 180)
    tilt_range = _range_deg(m.get("tilt_range_deg", [-30, 30]), f"{where}.tilt_range_deg", -80, 80)
    wrap = m.get("wrap", False)
    if not isinstance(wrap, bool):
        raise ScenarioError(f"{where}.wrap must be true or false, got {wrap!r}")
    if kind != "static" and speed == 0.0:
        raise ScenarioError(f"{where}.speed_deg must be non-zero for motion type {kind!r}")
    return MotionSpec(kind, speed, pan_range, tilt_range, wrap)


def _parse_object(value: Any, where: str, index: int) -> ObjectSpec:
    o = _require_mapping(value, where)
    _check_keys(o, ("id", "source", "pan_deg", "tilt_deg", "height_deg", "flip", "motion",
                    "appear_s", "disappear_s"), where)  # fmt: skip
    source = o.get("source")
    if source not in SOURCES:
        raise ScenarioError(f"{where}.source must be one of {sorted(SOURCES)}, got {source!r}")
    flip = o.get("flip", False)
    if not isinstance(flip, bool):
        raise ScenarioError(f"{where}.flip must be true or false, got {flip!r}")
    motion = _parse_motion(o.get("motion"), f"{where}.motion")
    pan = math.radians(_number(o.get("pan_deg", 0.0), f"{where}.pan_deg", -180, 180))
    tilt = math.radians(_number(o.get("tilt_deg", 0.0), f"{where}.tilt_deg", -80, 80))
    if motion.kind == "waypoints":
        given = sorted({"pan_deg", "tilt_deg"} & set(o))
        if given:
            raise ScenarioError(
                f"{where}: {given} cannot be given with motion type 'waypoints' (the "
                "waypoints say where the object is); remove them"
            )
        pan, tilt = motion.waypoints[0][1], motion.waypoints[0][2]
    appear = _number(o.get("appear_s", 0.0), f"{where}.appear_s", 0.0, 1e6)
    disappear = math.inf
    if o.get("disappear_s") is not None:
        disappear = _number(o["disappear_s"], f"{where}.disappear_s", 0.0, 1e6)
        if not disappear > appear:
            raise ScenarioError(
                f"{where}.disappear_s ({disappear:g}) must be later than appear_s ({appear:g})"
            )
    return ObjectSpec(
        id=str(o.get("id", f"{source}_{index}")),
        source=str(source),
        pan=pan,
        tilt=tilt,
        height=math.radians(_number(o.get("height_deg", 20.0), f"{where}.height_deg", 0.5, 120)),
        flip=flip,
        motion=motion,
        appear=appear,
        disappear=disappear,
    )


def parse_scenario(data: Any, label: str = "scenario") -> Scenario:
    """Validate a scenario mapping (the parsed YAML) and turn it into a ``Scenario``.

    Angles in the YAML are degrees (keys end in ``_deg``); the result is in radians.

    Raises
    ------
    ScenarioError
        With ``label`` and the offending field in the message.
    """
    d = _require_mapping(data, label)
    _check_keys(d, ("name", "description", "seed", "background", "objects"), label)
    seed = d.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{label}: seed must be a non-negative integer, got {seed!r}")
    background = d.get("background", "room")
    if background not in BACKGROUND_STYLES:
        raise ScenarioError(
            f"{label}: background must be one of {list(BACKGROUND_STYLES)}, got {background!r}"
        )
    objects_raw = d.get("objects", []) or []
    if not isinstance(objects_raw, list):
        raise ScenarioError(f"{label}: objects must be a list, got {type(objects_raw).__name__}")
    objects = tuple(
        _parse_object(o, f"{label}: objects[{i}]", i) for i, o in enumerate(objects_raw)
    )
    ids = [o.id for o in objects]
    duplicates = sorted({i for i in ids if ids.count(i) > 1})
    if duplicates:
        raise ScenarioError(f"{label}: object ids must be unique, duplicated: {duplicates}")
    return Scenario(
        name=str(d.get("name", label)),
        description=str(d.get("description", "")),
        seed=seed,
        background=str(background),
        objects=objects,
    )


def scenario_dirs() -> list[Path]:
    """Folders searched for ``<name>.yaml``: the source tree's, then every installed share."""
    return config_dirs("scenarios")


def find_scenario(name_or_path: str) -> Path:
    """Resolve a scenario name (``one_person``) or a YAML path to an existing file."""
    return find_yaml(name_or_path, scenario_dirs(), "scenario", ScenarioError)


def load_scenario(name_or_path: str) -> Scenario:
    """Load and validate a scenario by name (searched in ``scenario_dirs()``) or path."""
    import yaml

    path = find_scenario(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError(f"scenario {path}: not valid YAML: {exc}") from exc
    return parse_scenario(data, label=str(path))


# ----------------------------------------------------------------------------- images


@dataclass(frozen=True)
class Sprite:
    """A photo to place in the world.

    Attributes
    ----------
    image : array, shape (h, w, 3), uint8 BGR
    box : tuple of float
        The object's tight box inside ``image``, (x0, y0, x1, y1) in pixels (edges).
    """

    image: np.ndarray
    box: tuple[float, float, float, float]

    @property
    def aspect(self) -> float:
        """Width / height of the image."""
        return self.image.shape[1] / self.image.shape[0]


def _read_sample(loader: str) -> np.ndarray:
    """A scikit-image sample image as BGR uint8, read straight from its bundled file.

    Reading the file with OpenCV avoids importing scikit-image (and with it SciPy, PIL and
    imageio: about 40 MB of resident memory in the camera process); ``skimage.data`` is
    the fallback when the file is not where this version of scikit-image keeps it.
    """
    files = {"astronaut": "astronaut.png", "camera": "camera.png", "coffee": "coffee.png",
             "chelsea": "chelsea.png", "rocket": "rocket.jpg", "coins": "coins.png",
             "moon": "moon.png"}  # fmt: skip
    spec = importlib.util.find_spec("skimage")
    for root in (spec.submodule_search_locations or []) if spec else []:
        path = Path(root) / "data" / files[loader]
        if path.is_file():
            img = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if img is not None:
                return img
    from skimage import data as skdata

    img = np.asarray(getattr(skdata, loader)())
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    return np.ascontiguousarray(img[:, :, 2::-1])  # RGB(A) -> BGR


def load_sprite(source: str, flip: bool = False) -> Sprite:
    """Load a ``SOURCES`` photo (scikit-image's bundled sample data) as a BGR crop."""
    info = SOURCES[source]
    img = _read_sample(info["loader"])
    if info["crop"] is not None:
        x0, y0, x1, y1 = info["crop"]
        img = img[y0:y1, x0:x1]
    h, w = img.shape[:2]
    box = info["box"] if info["box"] is not None else (0, 0, w, h)
    bx0, by0, bx1, by1 = (float(v) for v in box)
    if flip:
        img = img[:, ::-1]
        bx0, bx1 = w - bx1, w - bx0
    return Sprite(np.ascontiguousarray(img), (bx0, by0, bx1, by1))


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], scale: int) -> np.ndarray:
    """Low-frequency noise in about [-1, 1], shape ``shape``, features ~``scale`` px."""
    small = rng.standard_normal((max(2, shape[0] // scale), max(2, shape[1] // scale)))
    return cv2.resize(small.astype(np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)


def make_panorama(style: str, seed: int, px_per_deg: float = 10.0) -> np.ndarray:
    """Render the equirectangular background of the whole sphere.

    Column x is longitude (= pan) from +180° at x=0 down to -180° (pan grows to the left, as
    seen by the camera); row y is elevation from +90° (up) at y=0 to -90°.

    Returns
    -------
    panorama : array, shape (round(180*px_per_deg), round(360*px_per_deg), 3), uint8 BGR
    """
    rng = np.random.default_rng(seed)
    H, W = round(180 * px_per_deg), round(360 * px_per_deg)
    lon = np.linspace(math.pi, -math.pi, W, endpoint=False, dtype=np.float32)
    elev = np.linspace(math.pi / 2, -math.pi / 2, H, endpoint=False, dtype=np.float32)
    elev = elev - np.float32(math.pi / (2 * H))  # pixel centres
    pano = np.empty((H, W, 3), np.uint8)
    if style == "plain":
        pano[:] = 128
    else:
        _paint_room(pano, lon, elev, rng)
    # texture: low-frequency shading plus fine grain (a tiled patch), added in row blocks
    # so that no full-size float temporaries are needed
    grain = rng.normal(0.0, 3.0, (256, W)).astype(np.float32)
    shading = 10.0 * _smooth_noise(rng, (H, W), 48)
    for r0 in range(0, H, 256):
        r1 = min(H, r0 + 256)
        tex = (shading[r0:r1] + grain[: r1 - r0]).astype(np.int16)[:, :, None]
        pano[r0:r1] = np.clip(pano[r0:r1] + tex, 0, 255).astype(np.uint8)
    _release_free_heap()
    return pano


def _release_free_heap() -> None:
    """Give the painting's freed temporaries back to the OS (glibc ``malloc_trim``).

    The row-block temporaries above land in the C heap and stay resident after they are
    freed (about 20 MB here); trimming matters for the single-process agent's memory budget.
    A no-op where the C library has no ``malloc_trim``.
    """
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _paint_room(pano: np.ndarray, lon: np.ndarray, elev: np.ndarray, rng: np.random.Generator):
    """Paint walls (with doors, windows, posters), a plank floor and a lit ceiling in place."""
    _H, _W = pano.shape[:2]
    radius, cam_h, room_h = 3.0, 1.3, 2.7  # m: wall distance, camera height, ceiling height
    tan_e = np.tan(elev)[:, None].astype(np.float32)
    height = cam_h + radius * tan_e  # height (m) on the wall seen along each row
    floor = (height < 0.0)[:, 0]
    ceiling = (height > room_h)[:, 0]
    wall = ~(floor | ceiling)

    # walls: 5 segments of random width and muted colour, darker corners
    edges = np.sort(rng.uniform(-math.pi, math.pi, 5))
    colours = rng.uniform(110, 215, (5, 3)) * np.array([1.0, 0.97, 0.92])
    seg = np.searchsorted(edges, lon) % 5
    wall_rgb = colours[seg].astype(np.float32)  # (W, 3)
    dist_to_edge = np.min(np.abs(np.angle(np.exp(1j * (lon[:, None] - edges[None, :])))), axis=1)
    wall_rgb *= (1.0 - 0.35 * np.exp(-((dist_to_edge / 0.02) ** 2)))[:, None]
    rows = np.nonzero(wall)[0]
    shade = (0.85 + 0.15 * (height[rows, 0] / room_h)).astype(np.float32)
    for b0 in range(0, rows.size, 128):
        r = rows[b0 : b0 + 128]
        pano[r] = (shade[b0 : b0 + 128, None, None] * wall_rgb[None, :, :]).astype(np.uint8)

    def wall_rect(lon_c: float, width_m: float, z0: float, z1: float, colour) -> None:
        cols = np.nonzero(np.abs(np.angle(np.exp(1j * (lon - lon_c)))) < width_m / (2 * radius))[0]
        rws = np.nonzero((height[:, 0] >= z0) & (height[:, 0] <= z1))[0]
        if cols.size and rws.size:  # rows are contiguous (height grows with elevation)
            pano[rws[0] : rws[-1] + 1, cols] = colour

    for _ in range(2):  # doors: brown panels with a lighter frame
        c = rng.uniform(-math.pi, math.pi)
        wall_rect(c, 1.05, 0.0, 2.12, (60, 70, 80))
        wall_rect(c, 0.9, 0.0, 2.05, tuple(rng.uniform(40, 110, 3) * (0.6, 0.8, 1.0)))
    for _ in range(3):  # windows: bright sky with mullions
        c = rng.uniform(-math.pi, math.pi)
        wall_rect(c, 1.4, 0.85, 2.15, (235, 235, 235))
        wall_rect(c, 1.25, 0.92, 2.08, (235, 200, 150))
        wall_rect(c, 0.05, 0.92, 2.08, (235, 235, 235))
    for _ in range(6):  # posters: flat colour blocks with stripes
        c = rng.uniform(-math.pi, math.pi)
        w, z0 = rng.uniform(0.4, 0.9), rng.uniform(1.0, 1.6)
        wall_rect(c, w, z0, z0 + rng.uniform(0.4, 0.8), tuple(rng.uniform(30, 230, 3)))
        wall_rect(c, w * 0.8, z0 + 0.1, z0 + 0.2, tuple(rng.uniform(30, 230, 3)))
    sk = np.nonzero(wall & (height[:, 0] < 0.1))[0]
    if sk.size:
        pano[sk[0] : sk[-1] + 1] = (70, 70, 75)

    # floor: planks along the x axis of the floor plane; ceiling: light with bright panels.
    # Both are computed in row blocks to keep the temporaries small.
    base = np.array([55, 95, 140], np.float32)  # BGR wood
    tones = rng.uniform(0.75, 1.15, 257).astype(np.float32)
    cos_l, sin_l = np.cos(lon)[None, :], np.sin(lon)[None, :]
    for rows, kind in ((np.nonzero(floor)[0], "floor"), (np.nonzero(ceiling)[0], "ceiling")):
        for b0 in range(0, rows.size, 128):
            r = rows[b0 : b0 + 128]
            if kind == "floor":
                d = np.float32(cam_h) / np.maximum(-tan_e[r], 1e-3)  # horizontal distance, m
            else:
                d = np.float32(room_h - cam_h) / np.maximum(tan_e[r], 1e-3)
            x, y = d * cos_l, d * sin_l
            if kind == "floor":
                plank = np.floor(y / 0.18).astype(np.int64)
                joint = np.floor(x / 1.2 + 0.37 * plank).astype(np.int64)
                f = tones[(plank * 31 + joint * 17) % 257]
                f += 0.06 * np.sin(x * 23.0 + 3.0 * np.sin(y * 7.0))
                gap = np.abs(y / 0.18 - np.round(y / 0.18)) < 0.04
                f *= np.where(gap, np.float32(0.5), np.float32(1.0))
                pano[r] = (f[:, :, None] * base).astype(np.uint8)
            else:
                lit = (np.abs((x % 2.0) - 1.0) < 0.3) & (np.abs((y % 2.0) - 1.0) < 0.3)
                pano[r] = np.where(lit[:, :, None], np.uint8(251), np.uint8(227))


# ----------------------------------------------------------------------------- motion


class _Track:
    """Position of one object over time (seconds since the world started)."""

    def __init__(self, spec: ObjectSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        m = spec.motion
        self._rng = rng
        if m.kind == "random_walk":
            self._sigma = abs(m.speed) * math.sqrt(2.0 / _RANDOM_WALK_TAU)
            self._n0 = 0  # index of the first kept step
            self._pos = [np.array([spec.pan, spec.tilt], np.float64)]
            self._vel = np.zeros(2)

    def position(self, t: float) -> tuple[float, float]:
        """Pan/tilt (rad) of the object's centre at time ``t`` (s, clamped to >= 0)."""
        m, s = self.spec.motion, self.spec
        t = max(0.0, t)
        if m.kind == "static":
            return s.pan, s.tilt
        if m.kind == "crossing":
            return self._crossing(t), s.tilt
        if m.kind == "waypoints":
            return self._waypoints(t)
        return self._random_walk(t)

    def _waypoints(self, t: float) -> tuple[float, float]:
        m = self.spec.motion
        times, pan, tilt = np.asarray(m.waypoints, np.float64).T
        if m.loop and t > times[-1]:
            t = times[0] + (t - times[0]) % (times[-1] - times[0])
        return float(np.interp(t, times, pan)), float(np.interp(t, times, tilt))

    def _crossing(self, t: float) -> float:
        m, s = self.spec.motion, self.spec
        lo, hi = m.pan_range
        span = hi - lo
        start = min(max(s.pan, lo), hi) - lo
        if m.wrap:
            return lo + (start + m.speed * t) % span
        # bounce: unfold onto a circle of length 2*span
        u = (start + m.speed * t) % (2 * span)
        return lo + (u if u <= span else 2 * span - u)

    def _random_walk(self, t: float) -> tuple[float, float]:
        m = self.spec.motion
        k = t / _RANDOM_WALK_DT
        n = math.floor(k)
        lo = np.array([m.pan_range[0], m.tilt_range[0]])
        hi = np.array([m.pan_range[1], m.tilt_range[1]])
        dt = _RANDOM_WALK_DT
        if n + 1 - (self._n0 + len(self._pos)) > _RANDOM_WALK_MAX_CATCHUP:
            # a clock jump (e.g. a simulated clock arriving): continue from here, not from 0
            self._pos = [self._pos[-1]]
            self._n0 = n
        while self._n0 + len(self._pos) <= n + 1:
            self._vel += (-self._vel / _RANDOM_WALK_TAU) * dt + self._sigma * math.sqrt(
                dt
            ) * self._rng.standard_normal(2)
            p = self._pos[-1] + self._vel * dt
            below, above = p < lo, p > hi  # reflect at the bounds
            p = np.where(below, 2 * lo - p, np.where(above, 2 * hi - p, p))
            self._vel = np.where(below | above, -self._vel, self._vel)
            self._pos.append(np.clip(p, lo, hi))
            if len(self._pos) > _RANDOM_WALK_WINDOW:
                drop = len(self._pos) - _RANDOM_WALK_WINDOW
                del self._pos[:drop]
                self._n0 += drop
        i = n - self._n0
        if i < 0:  # older than the kept window: the oldest kept position
            p = self._pos[0]
        else:
            a = k - n
            p = (1 - a) * self._pos[i] + a * self._pos[i + 1]
        return float(p[0]), float(p[1])


class World:
    """A scenario made concrete: background panorama, object photos and their motion.

    Time ``t`` is seconds since the world started (the simulated camera maps its clock to it).
    Deterministic: the same scenario and seed give the same panorama and trajectories,
    whatever the order and spacing of the queries.

    Parameters
    ----------
    scenario : Scenario
    seed : int or None
        Overrides ``scenario.seed`` when given.
    px_per_deg : float
        Panorama resolution (10 matches a 640 px, 60° camera).
    """

    def __init__(self, scenario: Scenario, seed: int | None = None, px_per_deg: float = 10.0):
        if not 1.0 <= px_per_deg <= 40.0:
            raise ValueError(f"px_per_deg must be in [1, 40], got {px_per_deg}")
        self.scenario = scenario
        self.seed = scenario.seed if seed is None else int(seed)
        self.px_per_deg = float(px_per_deg)
        self.panorama = make_panorama(scenario.background, self.seed, px_per_deg)
        self.objects: tuple[ObjectSpec, ...] = scenario.objects
        self.sprites: tuple[Sprite, ...] = tuple(
            load_sprite(o.source, o.flip) for o in scenario.objects
        )
        self._tracks = [
            _Track(o, np.random.default_rng([self.seed, i])) for i, o in enumerate(self.objects)
        ]

    def positions(self, t: float) -> np.ndarray:
        """Object centres at time ``t``.

        Returns
        -------
        pan_tilt : array, shape (N, 2), float64, rad
        """
        if not self._tracks:
            return np.zeros((0, 2))
        return np.array([tr.position(t) for tr in self._tracks], np.float64)

    def present(self, t: float) -> np.ndarray:
        """Which objects are in the world at time ``t`` (``appear <= t < disappear``).

        Returns
        -------
        present : array, shape (N,), bool
        """
        return np.array([o.present(t) for o in self.objects], bool)
