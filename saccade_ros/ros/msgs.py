"""Conversions between ROS messages and the package's plain types (the one place that knows both).

Every node and test encodes and decodes through these helpers. Decoders raise
:class:`MessageError` with a reason a user can act on; they never return half-valid data.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, TransformStamped
from sensor_msgs.msg import CameraInfo, Image, JointState, PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import ImageMarker

from saccade_ros.cameras.base import PanTiltState
from saccade_ros.detections import Detections
from saccade_ros.kinematics import Transform
from saccade_ros.pinhole import fov_from_intrinsics, intrinsics_from_fov

PAN_JOINT = "pan"
TILT_JOINT = "tilt"
DETECTION_FIELDS = ("x1", "y1", "x2", "y2", "score", "class_id")
MOVING_VELOCITY = 1e-3  # rad/s: a joint faster than this is moving

# bytes per pixel and channels of the image encodings the package understands
IMAGE_ENCODINGS: dict[str, tuple[int, int]] = {
    "rgb8": (3, 3),
    "bgr8": (3, 3),
    "rgba8": (4, 4),
    "bgra8": (4, 4),
    "mono8": (1, 1),
    "8UC1": (1, 1),
    "8UC3": (3, 3),
    "yuv422": (2, 2),  # UYVY byte order
    "uyvy": (2, 2),
    "yuv422_yuy2": (2, 2),  # YUYV byte order
    "yuyv": (2, 2),
}


class MessageError(ValueError):
    """A message that cannot be used, with the reason in the text."""


def stamp_to_sec(stamp: Time) -> float:
    """Convert a ``builtin_interfaces/Time`` to float seconds (unchecked: for input that
    decides anything, use :func:`checked_stamp_to_sec`)."""
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def checked_stamp_to_sec(stamp: Time, what: str = "header") -> float:
    """Convert a ``builtin_interfaces/Time`` of an incoming message to float seconds.

    Raises
    ------
    MessageError
        If ``nanosec`` is not below 1e9 (a malformed stamp: the fraction belongs in
        ``nanosec`` in [0, 999999999], whole seconds in ``sec``).
    """
    if not 0 <= stamp.nanosec < 1_000_000_000:
        raise MessageError(
            f"{what} stamp has nanosec {stamp.nanosec} (sec {stamp.sec}); nanosec must be in "
            "[0, 999999999], whole seconds go in sec"
        )
    return stamp_to_sec(stamp)


def sec_to_stamp(t: float) -> Time:
    """Convert float seconds (>= 0) to ``builtin_interfaces/Time``."""
    if not math.isfinite(t) or t < 0:
        raise MessageError(f"cannot make a ROS time from {t!r} s")
    sec = math.floor(t)
    nanosec = round((t - sec) * 1e9)
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=sec, nanosec=nanosec)


def make_header(t: float, frame_id: str = "") -> Header:
    """A header stamped at ``t`` seconds."""
    return Header(stamp=sec_to_stamp(t), frame_id=frame_id)


# --- detections (sensor_msgs/PointCloud2) ------------------------------------------------


def _detection_fields() -> list[PointField]:
    return [
        PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
        for i, name in enumerate(DETECTION_FIELDS)
    ]


def detections_to_msg(det: Detections, header: Header) -> PointCloud2:
    """Encode detections as a PointCloud2: one point per detection, float32 fields
    ``x1 y1 x2 y2 score class_id`` (normalised image coordinates), header copied."""
    n = len(det)
    table = np.empty((n, len(DETECTION_FIELDS)), dtype="<f4")
    table[:, 0:4] = det.xyxy
    table[:, 4] = det.score
    table[:, 5] = det.class_id
    msg = PointCloud2()
    msg.header = header
    msg.height = 1
    msg.width = n
    msg.fields = _detection_fields()
    msg.is_bigendian = False
    msg.point_step = 4 * len(DETECTION_FIELDS)
    msg.row_step = msg.point_step * n
    msg.data = table.tobytes()
    msg.is_dense = bool(np.all(np.isfinite(table)))
    return msg


#: Bytes of each PointField datatype (INT8 .. FLOAT64).
FIELD_SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}


def detections_from_msg(msg: PointCloud2) -> Detections:
    """Decode a detections PointCloud2 (any field order, padding or endianness).

    Strict: the layout must describe the data exactly, nothing is guessed.

    Raises
    ------
    MessageError
        If a field is missing, not a single float32, named twice, or shares bytes with
        another field; or the sizes disagree: ``data`` must be ``row_step x height`` bytes
        with ``width x point_step <= row_step < (width + 1) x point_step`` (row padding,
        if any, shorter than a point), and a cloud of 0 points must carry 0 bytes.
        Non-finite values are passed through: check ``Detections.valid_mask()``.
    """
    names = [f.name for f in msg.fields]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise MessageError(f"detections PointCloud2 names field(s) {twice} more than once")
    fields = {f.name: f for f in msg.fields}
    missing = [name for name in DETECTION_FIELDS if name not in fields]
    if missing:
        raise MessageError(
            f"detections PointCloud2 lacks field(s) {missing}; expected float32 fields "
            f"{list(DETECTION_FIELDS)}, got {sorted(fields)}"
        )
    for name in DETECTION_FIELDS:
        f = fields[name]
        if f.datatype != PointField.FLOAT32 or f.count != 1:
            raise MessageError(
                f"detections field {name!r} must be one FLOAT32 (datatype 7, count 1), "
                f"got datatype {f.datatype} count {f.count}"
            )
        if f.offset + 4 > msg.point_step:
            raise MessageError(
                f"detections field {name!r} at offset {f.offset} overruns point_step "
                f"{msg.point_step}"
            )
    for name in DETECTION_FIELDS:  # aliased fields would decode one value as two
        f = fields[name]
        for other in msg.fields:
            size = FIELD_SIZES.get(other.datatype, 1) * max(int(other.count), 1)
            overlap = f.offset < other.offset + size and other.offset < f.offset + 4
            if other.name != name and overlap:
                raise MessageError(
                    f"detections field {name!r} (offset {f.offset}, 4 bytes) overlaps field "
                    f"{other.name!r} (offset {other.offset}, {size} bytes)"
                )
    n = int(msg.height) * int(msg.width)
    data = bytes(msg.data) if not isinstance(msg.data, bytes | bytearray) else msg.data
    if n == 0:
        if len(data):
            raise MessageError(
                f"detections cloud of width {msg.width} x height {msg.height} = 0 points "
                f"carries {len(data)} bytes of data"
            )
        return Detections.empty()
    if msg.row_step < msg.width * msg.point_step:
        raise MessageError(
            f"detections row_step {msg.row_step} < width {msg.width} x point_step {msg.point_step}"
        )
    if msg.row_step >= (msg.width + 1) * msg.point_step:
        raise MessageError(
            f"detections row_step {msg.row_step} holds more than width {msg.width} points of "
            f"point_step {msg.point_step}: width and data disagree"
        )
    if len(data) != msg.row_step * msg.height:
        raise MessageError(
            f"detections data has {len(data)} bytes, expected row_step {msg.row_step} x "
            f"height {msg.height} = {msg.row_step * msg.height}"
        )
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype(
        {
            "names": list(DETECTION_FIELDS),
            "formats": [order + "f4"] * len(DETECTION_FIELDS),
            "offsets": [fields[name].offset for name in DETECTION_FIELDS],
            "itemsize": msg.point_step,
        }
    )
    rows = np.frombuffer(data, dtype=np.uint8).reshape(msg.height, msg.row_step)
    points = np.ascontiguousarray(rows[:, : msg.width * msg.point_step]).view(dtype).reshape(-1)
    xyxy = np.stack([points[k] for k in ("x1", "y1", "x2", "y2")], axis=1).astype(np.float32)
    score = points["score"].astype(np.float32)
    class_f = points["class_id"].astype(np.float64)
    bad_class = ~np.isfinite(class_f)
    class_id = np.where(bad_class, -1, np.round(np.nan_to_num(class_f))).astype(np.int32)
    # a non-finite class makes the row invalid through its score
    score = np.where(bad_class, np.float32(np.nan), score)
    return Detections(xyxy, score, class_id)


# --- joint states and commands ----------------------------------------------------------


def joint_state_to_msg(state: PanTiltState, frame_id: str = "") -> JointState:
    """Encode a pan/tilt state as JointState (names ``pan``, ``tilt``; rad, rad/s)."""
    msg = JointState()
    msg.header = make_header(state.stamp, frame_id)
    msg.name = [PAN_JOINT, TILT_JOINT]
    msg.position = [float(state.pan), float(state.tilt)]
    msg.velocity = [float(state.pan_velocity), float(state.tilt_velocity)]
    return msg


def pan_tilt_from_joint_state(
    msg: JointState, pan_joint: str = PAN_JOINT, tilt_joint: str = TILT_JOINT
) -> PanTiltState:
    """Decode the pan and tilt joints of a JointState, found by name (default ``pan`` and
    ``tilt``: the planner's ``pan_joint``/``tilt_joint``); other joints are ignored.

    Raises
    ------
    MessageError
        If either joint is missing, arrays disagree in length, a value is not finite, or
        the stamp is malformed (:func:`checked_stamp_to_sec`).
    """
    names = list(msg.name)
    if pan_joint not in names or tilt_joint not in names:
        raise MessageError(
            f"joint_states must name joints {pan_joint!r} and {tilt_joint!r}, got {names}; "
            "set aif_planner's pan_joint/tilt_joint to your driver's joint names"
        )
    if len(msg.position) != len(names):
        raise MessageError(f"joint_states has {len(names)} names but {len(msg.position)} positions")
    if len(msg.velocity) not in (0, len(names)):
        raise MessageError(
            f"joint_states has {len(names)} names but {len(msg.velocity)} velocities"
        )
    ip, it = names.index(pan_joint), names.index(tilt_joint)
    pan, tilt = float(msg.position[ip]), float(msg.position[it])
    if len(msg.velocity):
        vp, vt = float(msg.velocity[ip]), float(msg.velocity[it])
    else:
        vp = vt = 0.0
    values = {"pan": pan, "tilt": tilt, "pan velocity": vp, "tilt velocity": vt}
    bad = [k for k, v in values.items() if not math.isfinite(v)]
    if bad:
        raise MessageError(f"joint_states has non-finite {', '.join(bad)}: {values}")
    moving = abs(vp) > MOVING_VELOCITY or abs(vt) > MOVING_VELOCITY
    return PanTiltState(
        pan=pan,
        tilt=tilt,
        stamp=checked_stamp_to_sec(msg.header.stamp, "joint_states"),
        pan_velocity=vp,
        tilt_velocity=vt,
        moving=moving,
    )


def pan_tilt_cmd_to_msg(
    pan: float, tilt: float, t: float, pan_joint: str = PAN_JOINT, tilt_joint: str = TILT_JOINT
) -> JointTrajectory:
    """Encode an absolute pan/tilt target (rad) as a one-point JointTrajectory whose
    ``joint_names`` are ``[pan_joint, tilt_joint]``."""
    msg = JointTrajectory()
    msg.header = make_header(t)
    msg.joint_names = [pan_joint, tilt_joint]
    msg.points = [JointTrajectoryPoint(positions=[float(pan), float(tilt)])]
    return msg


def pan_tilt_from_cmd(
    msg: JointTrajectory, pan_joint: str = PAN_JOINT, tilt_joint: str = TILT_JOINT
) -> tuple[float, float]:
    """Decode the absolute pan/tilt target of a JointTrajectory (its last point) whose
    ``joint_names`` are ``pan_joint`` and ``tilt_joint`` in either order.

    Raises
    ------
    MessageError
        Wrong or missing joint names, no points, a length mismatch, or a non-finite value.
    """
    names = list(msg.joint_names)
    if sorted(names) != sorted([pan_joint, tilt_joint]):
        raise MessageError(
            f"pan_tilt_cmd joint_names must be exactly [{pan_joint!r}, {tilt_joint!r}], got {names}"
        )
    if not msg.points:
        raise MessageError("pan_tilt_cmd has no points; send one point with absolute positions")
    point = msg.points[-1]
    if len(point.positions) != len(names):
        raise MessageError(
            f"pan_tilt_cmd point has {len(point.positions)} positions for {len(names)} joints"
        )
    pan = float(point.positions[names.index(pan_joint)])
    tilt = float(point.positions[names.index(tilt_joint)])
    if not (math.isfinite(pan) and math.isfinite(tilt)):
        raise MessageError(f"pan_tilt_cmd has a non-finite target: pan={pan}, tilt={tilt}")
    return pan, tilt


# --- images -----------------------------------------------------------------------------


def image_to_msg(array: np.ndarray, encoding: str, header: Header) -> Image:
    """Encode an image array, shape (H, W, C) or (H, W), uint8, in ``encoding``."""
    if encoding not in IMAGE_ENCODINGS:
        raise MessageError(f"unsupported image encoding {encoding!r}")
    bpp, channels = IMAGE_ENCODINGS[encoding]
    arr = np.ascontiguousarray(array, dtype=np.uint8)
    expected_ndim = 2 if channels == 1 else 3
    if arr.ndim == 3 and channels == 1 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim != expected_ndim or (channels > 1 and arr.shape[2] != channels):
        raise MessageError(f"{encoding} image needs {channels} channel(s), got shape {arr.shape}")
    msg = Image()
    msg.header = header
    msg.height, msg.width = int(arr.shape[0]), int(arr.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = msg.width * bpp
    msg.data = arr.tobytes()
    return msg


def image_from_msg(msg: Image) -> tuple[np.ndarray, str]:
    """Decode an Image into an array in its own encoding (no colour conversion).

    Returns
    -------
    image : array, shape (H, W, C) uint8, or (H, W) for single-channel encodings
        A read-only view of the message data.
    encoding : str

    Raises
    ------
    MessageError
        Unsupported encoding, an empty image, or a data length that does not match
        ``height x step`` with ``step >= width x bytes-per-pixel``.
    """
    encoding = msg.encoding
    if encoding not in IMAGE_ENCODINGS:
        raise MessageError(
            f"unsupported image encoding {encoding!r}; supported: {sorted(IMAGE_ENCODINGS)}"
        )
    bpp, channels = IMAGE_ENCODINGS[encoding]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h == 0 or w == 0:
        raise MessageError(f"empty image ({w}x{h})")
    if step < w * bpp:
        raise MessageError(f"image step {step} < width {w} x {bpp} bytes per pixel ({encoding})")
    data = np.frombuffer(msg.data, dtype=np.uint8)
    if data.size != h * step:
        raise MessageError(
            f"image data has {data.size} bytes, expected height {h} x step {step} = {h * step}"
        )
    rows = data.reshape(h, step)[:, : w * bpp]
    image = rows.reshape(h, w) if channels == 1 else rows.reshape(h, w, channels)
    return image, encoding


# --- diagnostics ------------------------------------------------------------------------

DiagnosticValue = str | float | int | bool


def diagnostics_to_msg(
    t: float,
    statuses: Sequence[tuple[str, int, str, Mapping[str, DiagnosticValue]]],
    hardware_id: str = "",
) -> DiagnosticArray:
    """Build a DiagnosticArray from ``(name, level, message, values)`` tuples.

    ``level`` is 0 OK, 1 WARN, 2 ERROR, 3 STALE. Floats are written with 4 significant
    decimals, booleans as ``true``/``false``.
    """
    msg = DiagnosticArray()
    msg.header = make_header(t)
    for name, level, message, values in statuses:
        status = DiagnosticStatus()
        status.level = bytes([int(level)])
        status.name = name
        status.message = message
        status.hardware_id = hardware_id
        status.values = [KeyValue(key=k, value=_format_value(v)) for k, v in values.items()]
        msg.status.append(status)
    return msg


def _format_value(v: DiagnosticValue) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.4f}" if math.isfinite(v) else str(v)
    return str(v)


def diagnostics_from_msg(msg: DiagnosticArray) -> dict[str, dict[str, str]]:
    """Flatten a DiagnosticArray to ``{status name: {key: value, '_level', '_message'}}``."""
    out: dict[str, dict[str, str]] = {}
    for status in msg.status:
        level = status.level
        level_int = level[0] if isinstance(level, bytes | bytearray) else int(level)
        values = {kv.key: kv.value for kv in status.values}
        values["_level"] = str(level_int)
        values["_message"] = status.message
        out[status.name] = values
    return out


# --- the standard outputs beside the documented ones ---------------------------------------

#: The diagnostic aggregator's topic: absolute, whatever the node's namespace.
DIAGNOSTICS_TOPIC = "/diagnostics"


def diagnostic_status_name(namespace: str, node: str, component: str) -> str:
    """A status name as the diagnostic aggregator groups them: ``"<ns>/<node>: <component>"``
    (``"saccade/aif_planner: planner"``; ``"aif_planner: planner"`` in the root namespace)."""
    ns = namespace.strip("/")
    return f"{ns}/{node}: {component}" if ns else f"{node}: {component}"


def camera_info_to_msg(
    width: int, height: int, hfov: float, vfov: float, header: Header
) -> CameraInfo:
    """The ideal pinhole CameraInfo of a ``width`` x ``height`` image with these fields of view
    (rad): K from :func:`saccade_ros.pinhole.intrinsics_from_fov`, no distortion
    (``plumb_bob``, D = 0), R = I, P = [K | 0]; header as given (the image's)."""
    k = intrinsics_from_fov(width, height, hfov, vfov)
    msg = CameraInfo()
    msg.header = header
    msg.width, msg.height = int(width), int(height)
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = list(k.K)
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


def fov_from_camera_info(msg: CameraInfo) -> tuple[int, int, float, float]:
    """``(width, height, hfov, vfov)`` (px, px, rad, rad) of a CameraInfo, from K.

    Raises
    ------
    MessageError
        A zero image size or a K whose focal lengths are not finite and > 0 (an
        uncalibrated camera publishes K = 0).
    """
    width, height = int(msg.width), int(msg.height)
    k = [float(v) for v in msg.k]
    try:
        hfov, vfov = fov_from_intrinsics(width, height, k[0], k[4])
    except ValueError as exc:
        raise MessageError(f"camera_info is unusable for a field of view: {exc}") from exc
    return width, height, hfov, vfov


def _pixel_boxes(det: Detections, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """The valid rows' boxes clipped to the image, in pixels (continuous coordinates: 0 = the
    image's left/top edge, width/height = its right/bottom edge), and the rows' indices."""
    rows = np.flatnonzero(det.valid_mask())
    scale = np.array([width, height, width, height], np.float64)
    return np.clip(det.xyxy[rows].astype(np.float64), 0.0, 1.0) * scale, rows


def _class_name(class_id: int, names: Mapping[int, str] | Sequence[str] | None) -> str:
    try:
        return str(names[class_id]) if names is not None else str(class_id)
    except (IndexError, KeyError, TypeError):
        return str(class_id)


def detection2d_array_to_msg(
    det: Detections,
    header: Header,
    width: int,
    height: int,
    module,
    names: Mapping[int, str] | Sequence[str] | None = None,
):
    """Detections as a ``vision_msgs/Detection2DArray`` built from ``module``'s classes.

    ``module`` is ``vision_msgs.msg`` or anything with ``Detection2DArray``,
    ``Detection2D`` and ``ObjectHypothesisWithPose`` classes of that shape (the message
    package is optional). One Detection2D per valid row (invalid rows are left out), its
    header the image's; ``bbox`` in pixels of the ``width`` x ``height`` image (continuous
    coordinates, 0 = the left/top edge), axis-aligned (theta 0); one hypothesis whose
    ``class_id`` is the class name (``names[class_id]``, else the id as text) and ``score``
    the confidence; no pose, no tracking ``id``.
    """
    boxes, rows = _pixel_boxes(det, width, height)
    out = module.Detection2DArray()
    out.header = header
    detections = []
    for (x1, y1, x2, y2), i in zip(boxes, rows, strict=True):
        d = module.Detection2D()
        d.header = header
        d.bbox.center.position.x = float((x1 + x2) / 2.0)
        d.bbox.center.position.y = float((y1 + y2) / 2.0)
        d.bbox.center.theta = 0.0
        d.bbox.size_x = float(x2 - x1)
        d.bbox.size_y = float(y2 - y1)
        h = module.ObjectHypothesisWithPose()
        h.hypothesis.class_id = _class_name(int(det.class_id[i]), names)
        h.hypothesis.score = float(det.score[i])
        d.results = [h]
        detections.append(d)
    out.detections = detections
    return out


#: The detection boxes' colour in ``detections_markers`` (green, opaque).
MARKER_COLOUR = (0.0, 1.0, 0.0, 1.0)


def detection_markers_to_msg(
    det: Detections, header: Header, width: int, height: int, line_width: float = 2.0
) -> ImageMarker:
    """Every box of one image as ONE ``visualization_msgs/ImageMarker`` (``LINE_LIST``, four
    segments per box, pixels of the ``width`` x ``height`` image; ns ``detections``, id 0).

    Each image's marker replaces the previous one (same ns and id), so a viewer never keeps
    boxes of an older frame; no boxes gives a marker with no points. ImageMarker has no text
    type, so there are no labels (the boxes' classes are in ``detections_2d``).
    """
    boxes, _ = _pixel_boxes(det, width, height)
    m = ImageMarker()
    m.header = header
    m.ns = "detections"
    m.id = 0
    m.type = ImageMarker.LINE_LIST
    m.action = ImageMarker.ADD
    m.scale = float(line_width)
    m.outline_color = ColorRGBA(
        r=MARKER_COLOUR[0], g=MARKER_COLOUR[1], b=MARKER_COLOUR[2], a=MARKER_COLOUR[3]
    )
    m.filled = 0
    points = []
    for x1, y1, x2, y2 in boxes:
        corners = ((x1, y1), (x2, y1), (x2, y2), (x1, y2))
        for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
            points.append(Point(x=float(a[0]), y=float(a[1]), z=0.0))
            points.append(Point(x=float(b[0]), y=float(b[1]), z=0.0))
    m.points = points
    return m


def transforms_to_msg(transforms: Sequence[Transform], t: float, module):
    """Transforms as a ``tf2_msgs/TFMessage`` built from ``module``'s ``TFMessage`` class
    (``tf2_msgs.msg``, optional), every one stamped at ``t`` seconds."""
    stamp = sec_to_stamp(t)
    out = module.TFMessage()
    items = []
    for tr in transforms:
        ts = TransformStamped()
        ts.header = Header(stamp=stamp, frame_id=tr.parent)
        ts.child_frame_id = tr.child
        ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z = (
            float(v) for v in tr.translation
        )
        q = ts.transform.rotation
        q.x, q.y, q.z, q.w = (float(v) for v in tr.rotation)
        items.append(ts)
    out.transforms = items
    return out
