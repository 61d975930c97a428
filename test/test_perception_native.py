"""The C parts' build and the letterbox's exact 2x downscale in C (halve.c)."""

from __future__ import annotations

import numpy as np
import pytest
from onnx import TensorProto
from perception_models import end2end_model

from saccade_ros.perception import native
from saccade_ros.perception.detector import Detector, DetectorConfig
from saccade_ros.perception.engines import EngineConfig
from saccade_ros.perception.preprocess import letterbox

needs_cc = pytest.mark.skipif(
    native.find_compiler() is None, reason="no C compiler to build the C downscale"
)

CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}


@pytest.fixture
def cache(tmp_path):
    return tmp_path / "native"


def _frame(encoding: str, hw=(720, 1280), seed=0) -> np.ndarray:
    c = CHANNELS[encoding]
    shape = (*hw, c) if c > 1 else hw
    frame = np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)
    frame.reshape(-1)[:256] = np.arange(256)  # every grey level
    return frame


@needs_cc
@pytest.mark.parametrize("portable", [False, True], ids=["simd", "portable"])
@pytest.mark.parametrize(
    ("channels", "order", "hw"),
    [
        (3, (2, 1, 0), (720, 1280)),
        (3, (0, 1, 2), (6, 2 * 16 + 2)),  # one SIMD block and a remainder of one pixel
        (3, (1,), (9, 2 * 47 + 1)),  # an odd source row and column are not read
        (4, (2, 1, 0), (10, 30)),
        (1, (0,), (8, 70)),
    ],
)
def test_halve_gives_the_rounded_mean_of_each_2x2_block(cache, channels, order, hw, portable):
    halve, note = native.load_halve(cache)
    assert note == "" and halve is not None
    image = np.random.default_rng(channels).integers(0, 256, (*hw, channels), dtype=np.uint8)
    want = native.halve_reference(image, order)
    got = np.zeros_like(want)
    assert halve(image, order, got, portable)
    np.testing.assert_array_equal(got, want)
    # the rounding: 1 + 1 + 2 + 2 = 6 -> 1.5 rounds up to 2; 1 + 1 + 1 + 2 = 5 -> 1.25 to 1
    block = np.array([[[1], [1]], [[2], [2]]], np.uint8).repeat(channels, axis=2)
    assert native.halve_reference(block, (0,))[0, 0, 0] == 2
    one = np.zeros((1, 1, 1), np.uint8)
    assert halve(block, (0,), one, portable) and one[0, 0, 0] == 2
    block[1, 1] = 1
    assert halve(block, (0,), one, portable) and one[0, 0, 0] == 1


@needs_cc
@pytest.mark.parametrize("encoding", sorted(CHANNELS))
def test_the_letterbox_with_the_c_downscale_is_the_numpy_letterbox(cache, encoding):
    halve, _ = native.load_halve(cache)
    for hw in ((720, 1280), (1440, 2560), (480, 640), (721, 1281)):
        frame = _frame(encoding, hw)
        a, info_a = letterbox(frame, encoding, (640, 640), dtype=np.uint8)
        b, info_b = letterbox(frame, encoding, (640, 640), dtype=np.uint8, halve=halve)
        np.testing.assert_array_equal(a, b)
        assert info_a == info_b


@needs_cc
def test_frames_in_another_memory_layout_fall_back_to_numpy(cache):
    halve, _ = native.load_halve(cache)
    wide = _frame("bgr8", (720, 2560))
    frame = wide[:, ::2]  # pixels not packed: the C code cannot read it
    out = np.zeros((3, 360, 640), np.uint8)
    assert not halve(frame, (2, 1, 0), out)
    assert not out.any()  # nothing written
    a, _ = letterbox(np.ascontiguousarray(frame), "bgr8", (640, 640), dtype=np.uint8)
    b, _ = letterbox(frame, "bgr8", (640, 640), dtype=np.uint8, halve=halve)
    np.testing.assert_array_equal(a, b)


def test_without_a_compiler_the_letterbox_stays_in_numpy(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(native, "find_compiler", lambda: None)
    halve, note = native.load_halve(tmp_path / "native")
    assert halve is None and "no C compiler" in note and "apt install gcc" in note
    rows = [[8.0, 8.0, 24.0, 24.0, 0.9, 0]]
    model = end2end_model(tmp_path / "m.onnx", rows, input_type=TensorProto.UINT8)
    det = Detector(DetectorConfig(backend="onnx", model_path=str(model), engine=EngineConfig()))
    assert det.input_dtype == np.uint8 and det.halve is None and "no C compiler" in det.halve_note
    found, _ = det.detect(_frame("bgr8"), "bgr8")  # 1280x720: the numpy letterbox
    assert len(found) == 1


@needs_cc
def test_a_build_that_computes_wrong_values_is_never_kept(cache, monkeypatch):
    real = native.halve_reference
    monkeypatch.setattr(native, "halve_reference", lambda image, order: real(image, order) ^ 1)
    halve, note = native.load_halve(cache)
    assert halve is None and "wrong results" in note
    assert not list(cache.glob("halve-*.so"))  # nothing left for the next start to trust
    monkeypatch.undo()
    halve, note = native.load_halve(cache)
    assert halve is not None and note == ""


@pytest.fixture(scope="module")
def neon_halve(tmp_path_factory):
    """halve.c built for aarch64 (the Jetson's NEON path) and loaded in an emulated CPU."""
    import aarch64_emulator

    if not aarch64_emulator.have_toolchain():
        pytest.skip("ziglang, unicorn and pyelftools (requirements-test.txt) are not installed")
    out = tmp_path_factory.mktemp("aarch64")
    elf = aarch64_emulator.build(native.HALVE_SOURCE, "saccade_halve", out)
    return aarch64_emulator.Aarch64Function(elf, "saccade_halve")


@pytest.mark.parametrize(("hw", "order"), [((4, 64), (2, 1, 0)), ((6, 2 * 37 + 1), (0, 2))])
def test_the_neon_downscale_matches_numpy_on_an_emulated_aarch64_cpu(neon_halve, hw, order):
    image = np.random.default_rng(hw[1]).integers(0, 256, (*hw, 3), dtype=np.uint8)
    image.reshape(-1)[:256] = np.arange(256)
    want = native.halve_reference(image, order)
    k, oh, ow = want.shape
    geometry = np.array([image.strides[0], 3, oh, ow, k, oh * ow, ow], np.uint64)
    for portable in (0, 1):
        dst = np.zeros(want.size, np.uint8)
        used_simd, (_src, _geo, _order, got) = neon_halve.call(
            image.reshape(-1), geometry, np.asarray(order, np.int32), dst, portable
        )
        assert used_simd == (0 if portable else 1)  # 1: the NEON loop ran
        np.testing.assert_array_equal(got[: want.size].reshape(want.shape), want)
        assert (got[want.size :] == 0xA5).all()  # nothing written past the end
