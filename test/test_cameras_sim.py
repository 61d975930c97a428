"""The simulated pan/tilt camera: kinematics, projection against ground truth, scenarios."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from saccade_ros.cameras.base import JointLimits, PanTiltCamera
from saccade_ros.cameras.sim import (
    PinholeModel,
    Renderer,
    SimCameraConfig,
    SimPanTiltCamera,
    sim_config_from_params,
    truth_document,
)
from saccade_ros.cameras.world import (
    Scenario,
    ScenarioError,
    World,
    find_scenario,
    load_scenario,
    parse_scenario,
)

SHIPPED = ("empty_room", "one_person", "two_people_walking", "clutter")
LOW_RES = 4.0  # px/deg panoramas keep these tests fast


def make_cam(objects=(), background="plain", seed=0, **config) -> SimPanTiltCamera:
    sc = parse_scenario({"name": "t", "seed": seed, "background": background,
                         "objects": list(objects)})  # fmt: skip
    cfg = SimCameraConfig(px_per_deg=LOW_RES, **config)
    return SimPanTiltCamera(World(sc, px_per_deg=LOW_RES), cfg)


def test_sim_is_a_pan_tilt_camera():
    cam: PanTiltCamera = make_cam()
    for name in ("read_frame", "read_state", "command", "close"):
        assert callable(getattr(cam, name))
    assert isinstance(cam.limits, JointLimits)
    assert not hasattr(PanTiltCamera, "ground_truth")  # truth is not part of the interface


# ----------------------------------------------------------------------------- kinematics


def test_move_has_latency_then_constant_speed_then_settles():
    cam = make_cam(latency=0.1, pan_speed=1.0, tilt_speed=0.5)
    cam.read_state(10.0)
    cam.command(0.5, -0.2, 10.0)
    s = cam.read_state(10.09)  # still in the latency
    assert (s.pan, s.tilt, s.moving) == (0.0, 0.0, False)
    s = cam.read_state(10.3)  # 0.2 s into the move
    assert s.moving
    assert s.pan == pytest.approx(0.2) and s.pan_velocity == pytest.approx(1.0)
    assert s.tilt == pytest.approx(-0.1) and s.tilt_velocity == pytest.approx(-0.5)
    s = cam.read_state(10.55)  # tilt arrived at 10.5, pan arrives at 10.6
    assert s.moving and s.tilt == pytest.approx(-0.2) and s.tilt_velocity == 0.0
    s = cam.read_state(10.61)
    assert not s.moving and (s.pan, s.tilt) == pytest.approx((0.5, -0.2))
    assert s.pan_velocity == 0.0 and s.tilt_velocity == 0.0


@pytest.mark.parametrize(
    ("target", "expected"),
    [((5.0, 0.0), (math.pi / 2, 0.0)), ((-5.0, -5.0), (-math.pi / 2, -math.pi / 6)),
     ((0.1, 2.0), (0.1, math.pi / 6))],
)  # fmt: skip
def test_commands_are_clamped_and_never_leave_the_limits(target, expected):
    cam = make_cam(latency=0.0, pan_speed=3.0, tilt_speed=3.0)
    cam.command(*target, 0.0)
    assert cam.target == pytest.approx(expected)
    lim = cam.limits
    for t in np.linspace(0.0, 2.0, 41):
        s = cam.read_state(float(t))
        assert lim.pan_min <= s.pan <= lim.pan_max and lim.tilt_min <= s.tilt <= lim.tilt_max
    assert (s.pan, s.tilt) == pytest.approx(expected)


def test_non_finite_command_is_refused():
    cam = make_cam()
    with pytest.raises(ValueError, match="finite"):
        cam.command(float("nan"), 0.0, 0.0)
    assert cam.read_state(1.0).pan == 0.0


def test_new_command_mid_move_turns_from_where_the_camera_is():
    cam = make_cam(latency=0.0, pan_speed=1.0)
    cam.command(1.0, 0.0, 0.0)
    cam.command(0.0, 0.0, 0.4)  # at pan 0.4, going back
    assert cam.read_state(0.5).pan == pytest.approx(0.3)
    assert cam.read_state(0.5).pan_velocity == pytest.approx(-1.0)
    assert cam.read_state(0.81).pan == 0.0 and not cam.read_state(0.81).moving


def test_state_does_not_depend_on_how_often_it_is_read():
    dense, sparse = make_cam(), make_cam()
    for cam in (dense, sparse):
        cam.read_state(0.0)
    for i in range(200):  # dense reads every 5 ms
        dense.read_state(i * 0.005)
        if i == 20:
            dense.command(0.7, 0.2, 0.1)
            sparse.command(0.7, 0.2, 0.1)
    for t in (0.12, 0.3, 0.6, 0.99):
        assert dense.read_state(t) == sparse.read_state(t)


# ----------------------------------------------------------------------------- frames


def test_frames_follow_the_frame_rate_and_are_stamped_at_capture():
    cam = make_cam(frame_rate=10.0, camera=PinholeModel(160, 120))
    f0 = cam.read_frame(5.0)
    assert f0 is not None and f0.stamp == 5.0 and f0.image.shape == (120, 160, 3)
    assert f0.encoding == "bgr8" and f0.image.dtype == np.uint8
    assert cam.read_frame(5.05) is None  # next frame is at 5.1
    f1 = cam.read_frame(5.17)
    assert f1 is not None and f1.stamp == pytest.approx(5.1)
    f3 = cam.read_frame(5.35)  # 5.2 was skipped: only the newest frame is returned
    assert f3 is not None and f3.stamp == pytest.approx(5.3)


def test_frames_taken_while_moving_are_blurred():
    cam = make_cam(background="room", latency=0.0, frame_rate=20.0, exposure=0.03)
    still = cam.read_frame(0.0)
    cam.command(1.5, 0.3, 0.0)
    moving = cam.read_frame(0.1)
    assert cam.read_state(0.1).moving
    settled = [cam.read_frame(t) for t in (3.0, 3.05)]

    def sharpness(img):
        return cv2.Laplacian(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.CV_64F).var()

    assert sharpness(moving.image) < 0.5 * sharpness(still.image)
    assert sharpness(settled[1].image) > 0.8 * sharpness(still.image)
    unblurred = cam.renderer.render(cam.read_state(3.05).pan, cam.read_state(3.05).tilt, 3.05)
    np.testing.assert_array_equal(settled[1].image, unblurred)


# ----------------------------------------------------------------------------- rendering


def _changed_box(with_obj: np.ndarray, without: np.ndarray) -> tuple[float, float, float, float]:
    diff = np.abs(with_obj.astype(np.int16) - without.astype(np.int16)).max(axis=2) > 12
    ys, xs = np.nonzero(diff)
    h, w = diff.shape
    return xs.min() / w, ys.min() / h, (xs.max() + 1) / w, (ys.max() + 1) / h


@pytest.mark.parametrize(
    ("hfov_deg", "vfov_deg", "cam_pan_deg", "cam_tilt_deg"),
    [(60, 45, 20, 5), (60, 45, 30, -5), (60, 45, 5, 12), (100, 75, 55, 20)],
)
def test_projection_puts_the_target_where_ground_truth_says(
    hfov_deg, vfov_deg, cam_pan_deg, cam_tilt_deg
):
    obj = {"id": "cup", "source": "coffee", "pan_deg": 20.0, "tilt_deg": 5.0, "height_deg": 16}
    camera = PinholeModel(320, 240, math.radians(hfov_deg), math.radians(vfov_deg))
    cam = make_cam([obj], camera=camera)
    empty = make_cam([], camera=camera)
    pan, tilt = math.radians(cam_pan_deg), math.radians(cam_tilt_deg)
    img = cam.renderer.render(pan, tilt, 0.0)
    bg = empty.renderer.render(pan, tilt, 0.0)
    (truth,) = cam.renderer.truth(pan, tilt, 0.0)
    assert truth.box is not None and truth.in_view
    assert truth.pan == pytest.approx(math.radians(20.0))
    assert truth.tilt == pytest.approx(math.radians(5.0))
    got = _changed_box(img, bg)
    tol = (2.5 / 320, 2.5 / 240, 2.5 / 320, 2.5 / 240)
    for g, t, e in zip(got, truth.box, tol, strict=True):
        assert abs(g - t) <= e, f"rendered box {got} vs truth {truth.box}"


def test_image_axes_follow_the_pan_tilt_conventions():
    # pan positive = target to the camera's left; tilt positive = below the horizon
    obj = {"id": "c", "source": "coffee", "pan_deg": 10.0, "tilt_deg": 8.0, "height_deg": 8}
    cam = make_cam([obj], camera=PinholeModel(320, 240))
    (t,) = cam.renderer.truth(0.0, 0.0, 0.0)
    cx, cy = (t.box[0] + t.box[2]) / 2, (t.box[1] + t.box[3]) / 2
    assert cx < 0.5 and cy > 0.5
    # pointing the camera at the target centres it
    (t,) = cam.renderer.truth(math.radians(10.0), math.radians(8.0), 0.0)
    assert ((t.box[0] + t.box[2]) / 2, (t.box[1] + t.box[3]) / 2) == pytest.approx(
        (0.5, 0.5), abs=1e-3
    )


def test_wide_fov_is_a_perspective_projection_not_a_crop():
    obj = {"id": "c", "source": "coffee", "pan_deg": 0.0, "tilt_deg": 0.0, "height_deg": 10}
    cam = make_cam([obj], camera=PinholeModel(400, 300, math.radians(100), math.radians(80)))
    (centre,) = cam.renderer.truth(0.0, 0.0, 0.0)
    (edge,) = cam.renderer.truth(math.radians(40.0), 0.0, 0.0)
    w_centre = centre.box[2] - centre.box[0]
    w_edge = edge.box[2] - edge.box[0]
    # pinhole: a target 40° off-axis spans ~ 1/cos²(40°) = 1.7x the pixels of a centred one
    assert w_edge / w_centre == pytest.approx(1 / math.cos(math.radians(40)) ** 2, rel=0.08)


def test_ground_truth_out_of_view_and_partly_in_view():
    obj = {"id": "p", "source": "astronaut", "pan_deg": 0.0, "tilt_deg": 0.0, "height_deg": 20}
    cam = make_cam([obj], camera=PinholeModel(320, 240))
    (far,) = cam.renderer.truth(math.radians(90.0), 0.0, 0.0)
    assert not far.in_view and far.box is None and far.visible_fraction == 0.0
    (part,) = cam.renderer.truth(math.radians(-33.0), 0.0, 0.0)  # target near the left edge
    assert part.box is not None and part.box[0] == 0.0 and 0.0 < part.visible_fraction < 1.0
    d = part.to_dict()
    assert d["class"] == "person" and d["id"] == "p" and len(d["box"]) == 4


def test_ground_truth_follows_the_camera_state():
    obj = {"id": "c", "source": "coffee", "pan_deg": 45.0, "tilt_deg": 0.0, "height_deg": 10}
    cam = make_cam([obj], latency=0.0, pan_speed=1.0)
    cam.read_state(0.0)
    assert not cam.ground_truth(0.0)[0].in_view
    cam.command(math.radians(45.0), 0.0, 0.0)
    assert cam.ground_truth(1.0)[0].in_view
    assert cam.ground_truth(1.0)[0].box is not None


def test_interpolated_background_map_matches_the_exact_one():
    sc = parse_scenario({"name": "t", "background": "room"})
    world = World(sc, px_per_deg=LOW_RES)
    camera = PinholeModel(320, 240, math.radians(90), math.radians(70))
    pan, tilt = math.radians(37.0), math.radians(25.0)
    coarse = Renderer(world, camera, map_step=8)._background_maps(pan, tilt)
    exact = Renderer(world, camera, map_step=1)._background_maps(pan, tilt)
    xy_coarse = cv2.convertMaps(*coarse, cv2.CV_32FC1)
    xy_exact = cv2.convertMaps(*exact, cv2.CV_32FC1)
    err = np.hypot(xy_coarse[0] - xy_exact[0], xy_coarse[1] - xy_exact[1])
    assert err.max() < 0.25  # panorama pixels


def test_ground_truth_json_is_what_the_run_report_reads():
    samples = pytest.importorskip("saccade_ros.run.samples")
    obj = {"id": "p", "source": "camera", "pan_deg": 5.0, "tilt_deg": 0.0, "height_deg": 20}
    cam = make_cam([obj, {"id": "c", "source": "coffee", "pan_deg": 90, "height_deg": 10}])
    cam.read_state(3.0)
    doc = truth_document(3.0, 0.0, 0.0, cam.ground_truth(3.0))
    sample = samples.truth_from_json(json.dumps(doc))
    assert sample.stamp == 3.0 and [t.id for t in sample.targets] == ["p", "c"]
    assert sample.targets[0].cls == "person" and sample.targets[0].in_view
    assert sample.targets[1].box is None and not sample.targets[1].in_view
    assert math.isnan(sample.scene_t)  # not given


def test_ground_truth_carries_the_scenario_clock_for_a_monitor_that_joins_late():
    from saccade_ros.run.metrics import scene_start_s
    from saccade_ros.run.samples import RunSamples, truth_from_json

    cam = make_cam([{"id": "p", "source": "camera", "pan_deg": 5.0, "height_deg": 20}])
    cam.read_state(100.0)  # the camera's first frame
    late = [  # the monitor's first truth message is the frame at 103 s
        truth_from_json(json.dumps(truth_document(t, 0.0, 0.0, [], cam.scene_time(t))))
        for t in (103.0, 103.5)
    ]
    assert [s.scene_t for s in late] == [3.0, 3.5]
    run = RunSamples(t0=99.0, t_end=110.0)
    run.truth.extend(late)
    assert scene_start_s(run) == 1.0  # 1 s after the run began, not 4


# ----------------------------------------------------------------------------- world, seeds


def test_same_seed_and_calls_give_identical_frames():
    frames = []
    for _ in range(2):
        cam = SimPanTiltCamera.from_scenario(
            "two_people_walking", SimCameraConfig(camera=PinholeModel(160, 120), px_per_deg=4)
        )
        seq = []
        for i in range(12):
            t = 100.0 + i * 0.1
            if i == 3:
                cam.command(-0.5, 0.1, t)
            f = cam.read_frame(t)
            seq.append((f.stamp, f.image))
        frames.append(seq)
    for (sa, a), (sb, b) in zip(*frames, strict=True):
        assert sa == sb
        np.testing.assert_array_equal(a, b)


def test_seed_changes_the_room():
    sc = load_scenario("empty_room")
    a = World(sc, seed=1, px_per_deg=LOW_RES).panorama
    b = World(sc, seed=2, px_per_deg=LOW_RES).panorama
    assert a.shape == b.shape and np.mean(a != b) > 0.5


def test_motion_is_deterministic_whatever_the_query_pattern():
    sc = load_scenario("two_people_walking")
    w1, w2 = World(sc, px_per_deg=LOW_RES), World(sc, px_per_deg=LOW_RES)
    dense = [w1.positions(t) for t in np.arange(0.0, 30.0, 0.013)]
    assert len(dense) > 100
    for t in (3.0, 17.5, 29.9, 14.0):  # w2 jumps there (and back, within its 20 s window)
        i = round(t / 0.013)
        np.testing.assert_allclose(w2.positions(i * 0.013), dense[i], atol=1e-12)


def test_random_walk_stays_in_bounds_and_moves():
    obj = {"id": "w", "source": "camera", "pan_deg": 0.0, "tilt_deg": 0.0, "height_deg": 20,
           "motion": {"type": "random_walk", "speed_deg": 20.0, "pan_range_deg": [-10, 10],
                      "tilt_range_deg": [-5, 5]}}  # fmt: skip
    w = make_cam([obj]).world
    pos = np.array([w.positions(t)[0] for t in np.arange(0.0, 60.0, 0.05)])
    assert np.all(np.abs(pos[:, 0]) <= math.radians(10) + 1e-12)
    assert np.all(np.abs(pos[:, 1]) <= math.radians(5) + 1e-12)
    assert np.ptp(pos[:, 0]) > math.radians(10)  # it really wanders


def test_a_clock_jump_does_not_stall_the_random_walk():
    obj = {
        "id": "w",
        "source": "camera",
        "pan_deg": 0.0,
        "height_deg": 20,
        "motion": {"type": "random_walk", "speed_deg": 5.0, "pan_range_deg": [-10, 10]},
    }
    w = make_cam([obj]).world
    w.positions(1.0)
    p = w.positions(1.7e9)[0]  # e.g. sim time starting at 0, then the real clock
    assert abs(p[0]) <= math.radians(10) and np.isfinite(p).all()


def test_crossing_moves_at_its_speed_and_bounces():
    obj = {
        "id": "x",
        "source": "camera",
        "pan_deg": -20.0,
        "tilt_deg": 0.0,
        "height_deg": 20,
        "motion": {"type": "crossing", "speed_deg": 10.0, "pan_range_deg": [-20, 20]},
    }
    w = make_cam([obj]).world
    deg = [math.degrees(w.positions(t)[0, 0]) for t in (0.0, 1.0, 4.0, 5.0)]
    assert deg == pytest.approx([-20.0, -10.0, 20.0, 10.0])


# ----------------------------------------------------------------------------- scenarios


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_load(name):
    sc = load_scenario(name)
    assert isinstance(sc, Scenario) and sc.name == name
    assert find_scenario(name).name == f"{name}.yaml"
    assert load_scenario(str(find_scenario(name))) == sc


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ([1, 2], "must be a mapping"),
        ({"objetcs": []}, "unknown key(s) ['objetcs']"),
        ({"background": "forest"}, "background must be one of"),
        ({"seed": -1}, "seed must be a non-negative integer"),
        ({"objects": {"a": 1}}, "objects must be a list"),
        ({"objects": [{"source": "dog"}]}, "objects[0].source must be one of"),
        ({"objects": [{"source": "camera", "pan_deg": "left"}]}, "objects[0].pan_deg must be a"),
        ({"objects": [{"source": "camera", "pan_deg": 400}]}, "pan_deg must be finite and in"),
        ({"objects": [{"source": "camera", "height_deg": 0}]}, "height_deg must be finite"),
        ({"objects": [{"source": "camera", "motion": {"type": "walk"}}]}, "motion.type must be"),
        ({"objects": [{"source": "camera", "motion": {"type": "crossing"}}]}, "non-zero"),
        ({"objects": [{"source": "camera", "motion": {"type": "crossing", "speed_deg": 5,
                                                      "pan_range_deg": [10, -10]}}]},
         "pan_range_deg must have min < max"),
        ({"objects": [{"source": "camera", "id": "a"}, {"source": "coffee", "id": "a"}]},
         "duplicated: ['a']"),
    ],
)  # fmt: skip
def test_bad_scenarios_get_clear_errors(data, message):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data, "my.yaml")
    assert message in str(err.value) and "my.yaml" in str(err.value)


def test_unknown_scenario_name_lists_the_known_ones(tmp_path):
    with pytest.raises(ScenarioError, match="one_person"):
        load_scenario("no_such_scenario")
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(str(tmp_path / "missing.yaml"))
    bad = tmp_path / "bad.yaml"
    bad.write_text("objects: [\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(str(bad))


def test_config_validation_names_the_parameter():
    with pytest.raises(ValueError, match="pan_speed"):
        SimCameraConfig(pan_speed=0.0)
    with pytest.raises(ValueError, match="hfov"):
        PinholeModel(hfov=math.radians(170))
    params = {"width": 64, "height": 48, "hfov": 1.0, "vfov": 0.8, "pan_min": -1.0,
              "pan_max": 1.0, "tilt_min": -0.5, "tilt_max": 0.5, "pan_speed": 2.0,
              "tilt_speed": 1.0, "latency": 0.0, "frame_rate": 30.0, "exposure": 0.0,
              "initial_pan": 0.0, "initial_tilt": 0.0}  # fmt: skip
    cfg = sim_config_from_params(params)
    assert cfg.limits == JointLimits(-1.0, 1.0, -0.5, 0.5) and cfg.camera.width == 64


# ----------------------------------------------------------------------------- detector


@pytest.fixture(scope="module")
def ssd():
    detector = pytest.importorskip("saccade_ros.perception.detector")
    try:
        return detector.Detector(detector.DetectorConfig(backend="ssd", score_threshold=0.05))
    except Exception as exc:  # the packaged model is missing: not this module's concern
        pytest.skip(f"SSD detector unavailable: {exc}")


def _iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


@pytest.fixture(scope="module")
def one_person():
    return SimPanTiltCamera.from_scenario("one_person")  # full resolution, as the node runs


@pytest.mark.parametrize("offset_deg", [(0, 0), (-10, 5), (12, -4)])
def test_ssd_finds_the_person_where_ground_truth_says(ssd, one_person, offset_deg):
    cam = one_person
    (person,) = cam.world.objects
    pan, tilt = person.pan + math.radians(offset_deg[0]), person.tilt + math.radians(offset_deg[1])
    det, _ = ssd.detect(cam.renderer.render(pan, tilt, 0.0), "bgr8")
    (truth,) = cam.renderer.truth(pan, tilt, 0.0)
    strong = det.select(det.score >= 0.5)
    assert len(strong) >= 1, f"no person >= 0.5 (scores {det.score})"
    assert max(_iou(b, truth.box) for b in strong.xyxy) > 0.5


@pytest.mark.parametrize("offset_deg", [(0, 0), (12, -4)])
def test_ssd_finds_the_other_person_photo_too(ssd, offset_deg):
    """The ``camera`` photo (clutter, two_people_walking) is a person to the SSD as well."""
    cam = SimPanTiltCamera.from_scenario("clutter")
    (person,) = [o for o in cam.world.objects if o.cls == "person"]
    assert person.source == "camera"
    pan, tilt = cam.limits.clamp(
        person.pan + math.radians(offset_deg[0]), person.tilt + math.radians(offset_deg[1])
    )
    det, _ = ssd.detect(cam.renderer.render(pan, tilt, 0.0), "bgr8")
    truth = next(t for t in cam.renderer.truth(pan, tilt, 0.0) if t.id == person.id)
    strong = det.select(det.score >= 0.5)
    assert len(strong) >= 1, f"no person >= 0.5 (scores {det.score})"
    assert max(_iou(b, truth.box) for b in strong.xyxy) > 0.5


def test_ssd_sees_nobody_in_the_empty_room(ssd):
    cam = SimPanTiltCamera.from_scenario("empty_room")
    for pan_deg in range(-90, 91, 45):
        for tilt_deg in (-30, 0, 30):
            pan, tilt = math.radians(pan_deg), math.radians(tilt_deg)
            det, _ = ssd.detect(cam.renderer.render(pan, tilt, 0.0), "bgr8")
            assert not np.any(det.score >= 0.5), f"false person at {pan_deg, tilt_deg}: {det.score}"


def test_ssd_ignores_the_clutter_distractors(ssd):
    cam = SimPanTiltCamera.from_scenario("clutter")
    distractors = [o for o in cam.world.objects if o.cls != "person"]
    assert len(distractors) >= 4
    for o in distractors:
        pan, tilt = cam.limits.clamp(o.pan, o.tilt)
        det, _ = ssd.detect(cam.renderer.render(pan, tilt, 0.0), "bgr8")
        assert not np.any(det.score >= 0.5), f"false person at {o.id}: {det.score}"


# ----------------------------------------------------------------------------- registry


def test_registry_builds_the_sim_and_explains_bad_drivers(monkeypatch):
    from saccade_ros.cameras import registry

    params = {"width": 64, "height": 48, "hfov": 1.0, "vfov": 0.8, "pan_min": -1.0,
              "pan_max": 1.0, "tilt_min": -0.5, "tilt_max": 0.5, "pan_speed": 2.0,
              "tilt_speed": 1.0, "latency": 0.0, "frame_rate": 30.0, "exposure": 0.0,
              "initial_pan": 0.0, "initial_tilt": 0.0, "scenario": "empty_room",
              "seed": 3}  # fmt: skip
    cam = registry.make_camera("sim", params)
    assert cam.limits == JointLimits(-1.0, 1.0, -0.5, 0.5) and cam.world.seed == 3
    assert cam.read_frame(0.0).image.shape == (48, 64, 3)
    assert registry.driver_parameters("sim") == ()
    with pytest.raises(ValueError, match="seed must be >= 0"):
        registry.make_camera("sim", {**params, "seed": -2})
    with pytest.raises(ValueError, match=r"driver must be one of \['locobot', 'sim', 'tapo'\]"):
        registry.make_camera("webcam", params)
    monkeypatch.setitem(registry.DRIVERS, "gone", "saccade_ros.cameras.no_such_module")
    with pytest.raises(ValueError, match=r"cannot import saccade_ros\.cameras\.no_such_module"):
        registry.make_camera("gone", params)
    monkeypatch.setitem(registry.DRIVERS, "bad", "saccade_ros.cameras.base")
    with pytest.raises(ValueError, match="has no make_camera"):
        registry.make_camera("bad", params)
