"""Grid geometry: conventions, FOV footprints, boxes -> cells -> blocks, cell confidence."""

import math

import numpy as np
import pytest

from saccade_ros.detections import Detections
from saccade_ros.geometry import GridGeometry


def grid(K=6, L=4, W=3, H=3):
    return GridGeometry(-1.2, 1.2, -0.4, 0.8, K, L, W, H)


def test_from_fov_derives_grid_and_fov_size():
    g = GridGeometry.from_fov(
        -math.radians(90),
        math.radians(90),
        0.0,
        math.radians(60),
        math.radians(60),
        math.radians(45),
        block_pan=math.radians(20),
        block_tilt=math.radians(15),
    )
    assert (g.K, g.L, g.W, g.H) == (9, 4, 3, 3)
    g2 = GridGeometry.from_fov(-1.0, 1.0, 0.0, 1.0, 0.5, 0.5, K=8, L=4)
    assert (g2.K, g2.L, g2.W, g2.H) == (8, 4, 2, 2)
    # default: a block is a third of the FOV
    g3 = GridGeometry.from_fov(-1.5, 1.5, 0.0, 1.0, 1.0, 0.75)
    assert (g3.K, g3.L, g3.W, g3.H) == (9, 4, 3, 3)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(K=0), "K must be"),
        (dict(W=7), "W must be"),
        (dict(H=0), "H must be"),
    ],
)
def test_invalid_grid_says_what_is_wrong(kwargs, match):
    args = dict(K=6, L=4, W=3, H=3)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        grid(**args)
    with pytest.raises(ValueError, match="pan_min"):
        GridGeometry(1.0, -1.0, 0.0, 1.0, 2, 2, 1, 1)


def test_block_ids_follow_image_axes():
    g = grid()
    c = g.block_centres()
    # k grows with decreasing pan, l with increasing tilt, id = l*K + k
    assert c[0, 0] > c[1, 0] and c[0, 1] == c[1, 1]
    assert c[g.K, 1] > c[0, 1] and c[g.K, 0] == c[0, 0]
    assert np.all(c[:, 0] < g.pan_max) and np.all(c[:, 0] > g.pan_min)
    for b in range(g.num_blocks):
        assert g.nearest_fixation(*g.fixation_angles(b)) == b
    # out-of-range angles clamp to the nearest edge block
    assert g.nearest_fixation(10.0, -10.0) == 0
    assert g.nearest_fixation(-10.0, 10.0) == g.num_blocks - 1


def test_even_fov_points_between_blocks_and_stays_in_range():
    g = GridGeometry(-1.0, 1.0, 0.0, 1.0, 4, 4, 2, 2)
    pan, tilt = g.fixation_angles(0)
    assert pan == pytest.approx(1.0 - 0.5) and tilt == pytest.approx(0.25)
    for b in range(g.num_blocks):
        p, t = g.fixation_angles(b)
        assert -1.0 <= p <= 1.0 and 0.0 <= t <= 1.0
        assert g.nearest_fixation(p, t) == b


def test_fov_footprint_and_off_grid_cells():
    g = grid()
    fb = g.fov_blocks()
    assert fb.shape == (24, 9)
    # fixation (k=1,l=1): cells see k 0..2, l 0..2
    assert list(fb[7]) == [0, 1, 2, 6, 7, 8, 12, 13, 14]
    assert fb[7, g.centre_cell] == 7
    # corner fixation: only the 2x2 inside the grid is visible
    assert list(g.visible_blocks(0)) == [0, 1, 6, 7]
    assert (fb[0] == -1).sum() == 5


def test_boxes_map_to_cells_and_blocks():
    g = grid()
    det = Detections(
        np.array(
            [
                [0.45, 0.45, 0.55, 0.55],  # centre
                [0.0, 0.0, 0.1, 0.1],  # top-left cell
                [0.9, 0.9, 1.0, 1.0],  # bottom-right
            ],
            np.float32,
        ),
        np.array([0.9, 0.5, 0.7], np.float32),
        np.array([0, 0, 0], np.int32),
    )
    assert list(g.cells_of_points(det.centres())) == [4, 0, 8]
    assert list(g.box_blocks(det, 7)) == [7, 0, 14]
    # seen from the corner fixation the top-left cell is off the grid
    assert list(g.box_blocks(det, 0))[1] == -1


def test_cell_confidence_is_max_target_score_per_cell():
    g = grid()
    det = Detections(
        np.array(
            [
                [0.4, 0.4, 0.6, 0.6],
                [0.45, 0.45, 0.5, 0.5],
                [0.4, 0.4, 0.6, 0.6],  # other class, higher score: ignored
                [0.0, 0.0, 0.2, 0.2],
                [np.nan, 0, 0.1, 0.1],  # invalid: skipped
                [1.5, 1.5, 1.8, 1.8],  # outside the image: skipped
            ],
            np.float32,
        ),
        np.array([0.6, 0.8, 0.99, 0.3, 0.9, 0.9], np.float32),
        np.array([0, 0, 2, 0, 0, 0], np.int32),
    )
    conf = g.cell_confidence(det, (0,))
    expected = np.zeros(9)
    expected[4] = 0.8
    expected[0] = 0.3
    np.testing.assert_allclose(conf, expected, atol=1e-6)
    conf2 = g.cell_confidence(det, (0, 2))
    assert conf2[4] == pytest.approx(0.99, abs=1e-6)
    assert np.all(g.cell_confidence(Detections.empty()) == 0)


def test_wider_camera_fov_than_model_leaves_border_outside_cells():
    g = GridGeometry(-1.2, 1.2, -0.4, 0.8, 6, 4, 3, 3, hfov=1.6, vfov=1.2)
    # block is 0.4 rad, 3 cells = 1.2 rad of a 1.6 rad image: x < 0.125 is outside
    cells = g.cells_of_points(np.array([[0.05, 0.5], [0.2, 0.5], [0.5, 0.5]]))
    assert list(cells) == [-1, 3, 4]


@pytest.mark.parametrize("W, H", [(3, 3), (2, 2), (3, 2)])
def test_pose_at_a_fixation_maps_boxes_like_the_nominal_cells(W, H):
    g = GridGeometry(-1.2, 1.2, -0.4, 0.8, 6, 4, W, H)
    xy = np.random.default_rng(0).uniform(0.01, 0.99, size=(200, 2))
    for fixation in (0, 7, 23):
        pose = g.fixation_angles(fixation)
        nominal = g.fov_blocks()[fixation][g.cells_of_points(xy)]
        assert np.array_equal(g.blocks_of_points(xy, *pose), nominal)
        cells = g.cells_of_blocks(g.blocks_of_points(xy, *pose), fixation)
        assert np.array_equal(cells, np.where(nominal >= 0, g.cells_of_points(xy), -1))


def test_boxes_are_placed_by_the_pose_at_capture():
    g = grid()  # blocks 0.4 x 0.3 rad, FOV 3 x 3 = image
    pan, tilt = g.fixation_angles(7)
    pose = (pan - 0.45 * g.block_pan, tilt)  # still nearest fixation 7, offset toward k = 2
    assert g.nearest_fixation(*pose) == 7
    det = Detections(
        np.array([[0.6, 0.4, 0.64, 0.6], [0.93, 0.4, 0.97, 0.6]], np.float32),
        np.array([0.8, 0.7], np.float32),
        np.array([0, 0], np.int32),
    )
    # nominally both lie in the middle row, cells 4 and 5 ...
    assert list(g.cells_of_points(det.centres())) == [4, 5]
    # ... but from the offset pose the first falls on block 8 (cell 5) and the second on
    # block 9, outside fixation 7's FOV, so it is dropped
    assert list(g.blocks_of_points(det.centres(), *pose)) == [8, 9]
    conf = g.cell_confidence(det, (0,), pose)
    expected = np.zeros(9)
    expected[5] = 0.8
    np.testing.assert_allclose(conf, expected, atol=1e-6)
    assert list(g.blocks_of_points(np.array([[0.5, 0.5]]), 10.0, 0.0)) == [-1]  # off grid


@pytest.mark.parametrize("pan", [1e308, -1e308, 1e300, -1e300])
def test_absurd_finite_angles_clamp_instead_of_overflowing(pan):
    g = grid()
    block = g.nearest_fixation(pan, 1e308)
    k, row = g.block_kl(block)
    assert row == g.L - 1 and k == (0 if pan > 0 else g.K - 1)
    assert np.all(g.blocks_of_points(np.array([[0.5, 0.5]]), pan, 0.0) == -1)


@pytest.mark.parametrize(
    "pan, tilt, problem",
    [
        (0.0, 0.0, None),
        (1.2 + 0.49, -0.4 - 0.49, None),  # overshoot within the tolerance
        (1e308, 0.0, "pan 1e+308 rad is outside the joint limits [-1.2000, 1.2000]"),
        (-1e308, 0.0, "pan -1e+308 rad is outside"),
        (100.0, 0.0, "pan 100 rad is outside the joint limits"),
        (0.0, 1.31, "tilt 1.31 rad is outside the joint limits [-0.4000, 0.8000]"),
        (math.nan, 0.0, "pan nan is non-finite"),
        (0.0, math.inf, "tilt inf is non-finite"),
    ],
)
def test_pose_problem_names_the_value_and_the_limits(pan, tilt, problem):
    found = grid().pose_problem(pan, tilt, tolerance=0.5)
    if problem is None:
        assert found is None
    else:
        assert problem in found and ("tolerance 0.5 rad" in found or "non-finite" in found)
