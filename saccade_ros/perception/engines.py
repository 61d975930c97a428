"""Inference engines: ONNX Runtime (TensorRT -> CUDA -> CPU chosen at run time) and LiteRT."""

from __future__ import annotations

import json
import logging
import os
import platform
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_LOG = logging.getLogger(__name__)

#: Short provider names accepted in configs, mapped to ONNX Runtime's names.
PROVIDER_NAMES = {
    "tensorrt": "TensorrtExecutionProvider",
    "cuda": "CUDAExecutionProvider",
    "cpu": "CPUExecutionProvider",
}
#: The order tried by ``providers=("auto",)``.
AUTO_ORDER = ("tensorrt", "cuda", "cpu")
GRAPH_OPTIMIZATION_LEVELS = ("disable", "basic", "extended", "all")


#: ONNX input types an image model may declare -> the numpy dtype fed to it. uint8 inputs are
#: the INT8 exports of scripts/export_yolo.py: grey levels, the input quantisation removed.
_ORT_INPUT_DTYPES = {
    "tensor(float)": np.dtype(np.float32),
    "tensor(float16)": np.dtype(np.float16),
    "tensor(uint8)": np.dtype(np.uint8),
}


def _load_hint(exc: Exception) -> str:
    """What to do about an error ``onnxruntime.InferenceSession`` raised for a model file."""
    import onnxruntime as ort

    text = str(exc)
    if "NOT_IMPLEMENTED" not in text:
        return "Is it a complete, valid .onnx file? Re-export it with scripts/export_yolo.py"
    hint = (
        f"This onnxruntime ({ort.__version__}) has no kernel for an operator of the model, for"
        " the type it is used with; a newer onnxruntime may have it."
    )
    if "SpaceToDepth" in text:  # the INT8 export's 2x2-block stem, on uint8 pixels
        hint += (
            " scripts/export_yolo.py's INT8 models read their first convolution's input as 2x2"
            " pixel blocks (SpaceToDepth on uint8), which needs onnxruntime >= 1.28: upgrade it,"
            " or re-export with --no-space-to-depth (the same outputs, 1-2 ms slower at 1 thread)"
        )
    return hint


class ModelError(ValueError):
    """A model file that is missing, unreadable, corrupt or of the wrong kind."""


#: Metadata key scripts/export_yolo.py writes into INT8 models: bits of their int8 weights.
WEIGHT_BITS_KEY = "saccade_int8_weight_bits"
#: x86 CPU features whose INT8 dot products accumulate in 32 bits (no saturating pair sums).
_INT8_DOT_FLAGS = ("avx512_vnni", "avx_vnni", "amx_int8")


def cpu_flags() -> tuple[str, str]:
    """``(machine, feature flags)`` of this CPU; flags from /proc/cpuinfo ("" where unknown)."""
    machine = platform.machine().lower()
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith(("flags", "Features")):
                    return machine, line.split(":", 1)[1].strip()
    except OSError:
        pass
    return machine, ""


def int8_pair_sums_saturate(machine: str, flags: str) -> bool:
    """Whether ONNX Runtime's uint8 x int8 kernels on this CPU add pairs of products in
    saturating 16-bit arithmetic: x86 without VNNI (AVX2, AVX-512 before Cascade Lake)."""
    if machine not in ("x86_64", "amd64", "i386", "i686") or not flags:
        return False
    have = set(flags.split())
    return not any(f in have for f in _INT8_DOT_FLAGS)


def user_cache_dir() -> Path:
    """The package's cache folder: ``$XDG_CACHE_HOME/saccade_ros`` (default ``~/.cache``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "saccade_ros"


@dataclass(frozen=True)
class EngineConfig:
    """Run-time settings of an inference engine.

    Attributes
    ----------
    providers : tuple of str
        ONNX Runtime execution providers in priority order, short (``tensorrt``, ``cuda``,
        ``cpu``) or full names; ``("auto",)`` tries TensorRT -> CUDA -> CPU and uses those the
        installed onnxruntime has.
    threads : int
        Intra-op CPU threads; 0 lets the runtime use all cores.
    graph_optimization : str
        ONNX Runtime graph optimisation level: ``disable``, ``basic``, ``extended``, ``all``.
    trt_fp16 : bool
        Let TensorRT build FP16 engines.
    trt_cache_dir : str
        Folder for TensorRT engine caches (``""``: ``<user cache>/tensorrt``); the first run on
        a Jetson builds the engine (minutes), later runs load it.
    device_id : int
        GPU index for the CUDA/TensorRT providers.
    memory_pattern : bool
        ONNX Runtime's memory-pattern planning. Off by default: with the CPU arena it costs
        ~24 MB of peak RSS on YOLOv10n 640 for no measurable speed-up on CPU.
    """

    providers: tuple[str, ...] = ("auto",)
    threads: int = 0
    graph_optimization: str = "all"
    trt_fp16: bool = True
    trt_cache_dir: str = ""
    device_id: int = 0
    memory_pattern: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "providers", tuple(str(p) for p in self.providers))
        if not self.providers:
            raise ValueError("providers must not be empty; use ['auto'] or e.g. ['cuda', 'cpu']")
        known = {*PROVIDER_NAMES, *PROVIDER_NAMES.values(), "auto"}
        for p in self.providers:
            if p not in known and not p.endswith("ExecutionProvider"):
                raise ValueError(
                    f"unknown execution provider {p!r}; use auto, tensorrt, cuda, cpu or a full"
                    " onnxruntime provider name"
                )
        if self.threads < 0:
            raise ValueError(f"threads must be >= 0 (0 = all cores), got {self.threads}")
        if self.graph_optimization not in GRAPH_OPTIMIZATION_LEVELS:
            raise ValueError(
                f"graph_optimization must be one of {GRAPH_OPTIMIZATION_LEVELS},"
                f" got {self.graph_optimization!r}"
            )
        if self.device_id < 0:
            raise ValueError(f"device_id must be >= 0, got {self.device_id}")


def resolve_providers(
    requested: Sequence[str], available: Sequence[str]
) -> tuple[list[str], list[str]]:
    """Turn a provider request into the list an ORT session gets, keeping only available ones.

    Parameters
    ----------
    requested : sequence of str
        As :attr:`EngineConfig.providers`.
    available : sequence of str
        ``onnxruntime.get_available_providers()``.

    Returns
    -------
    providers : list of str
        Full provider names in priority order; CPU is always appended last as a fallback.
    skipped : list of str
        Requested providers the installed onnxruntime does not have.
    """
    wanted: list[str] = []
    for p in requested:
        if p == "auto":
            names = [PROVIDER_NAMES[a] for a in AUTO_ORDER]
        else:
            names = [PROVIDER_NAMES.get(p, p)]
        wanted.extend(n for n in names if n not in wanted)
    chosen = [n for n in wanted if n in available]
    skipped = [n for n in wanted if n not in available and "auto" not in requested]
    if "CPUExecutionProvider" not in chosen:
        chosen.append("CPUExecutionProvider")
    return chosen, skipped


def _check_file(path: str | os.PathLike, suffixes: tuple[str, ...], what: str) -> Path:
    p = Path(path).expanduser()
    if not str(path):
        raise ModelError(f"no {what} model file given; set model_path (docs/perception.md)")
    if not p.is_file():
        raise ModelError(
            f"{what} model file {p} does not exist; check model_path or create it with"
            " scripts/export_yolo.py"
        )
    if p.suffix.lower() not in suffixes:
        raise ModelError(
            f"{what} model file {p} should end in {' or '.join(suffixes)}; pick the backend that"
            " matches the file (onnx for .onnx, tflite for .tflite)"
        )
    if p.stat().st_size == 0:
        raise ModelError(
            f"{what} model file {p} is empty; re-export it with scripts/export_yolo.py"
        )
    return p


class OrtEngine:
    """An ONNX Runtime session for a one-input image model.

    Parameters
    ----------
    path : str or Path
        ``.onnx`` file.
    config : EngineConfig

    Attributes
    ----------
    input_name : str
    input_shape : tuple
        As declared by the model (symbolic dims are strings).
    providers : list of str
        The providers the session really uses, in order.
    metadata : dict str -> str
        The model's ``metadata_props`` (Ultralytics writes ``names``, ``imgsz``, ``end2end``).
    saturation_warning : str
        Set (and logged) when an 8-bit INT8 export runs on the CPU provider of an x86 CPU
        without VNNI, whose INT8 kernels can clip (see :func:`int8_pair_sums_saturate`).
    """

    name = "onnxruntime"

    def __init__(self, path: str | os.PathLike, config: EngineConfig | None = None) -> None:
        import onnxruntime as ort

        config = config or EngineConfig()
        self.path = _check_file(path, (".onnx",), "ONNX")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = config.threads
        opts.inter_op_num_threads = 1
        opts.enable_mem_pattern = config.memory_pattern
        opts.add_session_config_entry("session.use_device_allocator_for_initializers", "1")
        opts.graph_optimization_level = {
            "disable": ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
            "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
            "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
            "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
        }[config.graph_optimization]
        chosen, skipped = resolve_providers(config.providers, ort.get_available_providers())
        for s in skipped:
            _LOG.warning("execution provider %s is not in this onnxruntime build; skipped", s)
        providers: list = []
        for name in chosen:
            if name == "TensorrtExecutionProvider":
                cache = Path(config.trt_cache_dir or user_cache_dir() / "tensorrt").expanduser()
                cache.mkdir(parents=True, exist_ok=True)
                opts_trt = {
                    "device_id": config.device_id,
                    "trt_fp16_enable": config.trt_fp16,
                    "trt_engine_cache_enable": True,
                    "trt_engine_cache_path": str(cache),
                }
                providers.append((name, opts_trt))
            elif name == "CUDAExecutionProvider":
                providers.append((name, {"device_id": config.device_id}))
            else:
                providers.append(name)
        try:
            self.session = ort.InferenceSession(str(self.path), opts, providers=providers)
        except Exception as exc:
            raise ModelError(
                f"could not load ONNX model {self.path}: {exc}. {_load_hint(exc)}"
            ) from exc
        inputs = self.session.get_inputs()
        if len(inputs) != 1:
            raise ModelError(
                f"ONNX model {self.path} has {len(inputs)} inputs; an image model with one"
                " input (1, 3, H, W) is expected"
            )
        self.input_name = inputs[0].name
        self.input_shape = tuple(inputs[0].shape)
        self.input_type = inputs[0].type
        if self.input_type not in _ORT_INPUT_DTYPES:
            raise ModelError(
                f"ONNX model {self.path} takes {self.input_type} images; float, float16 or"
                " uint8 (grey levels) inputs are supported. Re-export it with"
                " scripts/export_yolo.py"
            )
        self.input_dtype = _ORT_INPUT_DTYPES[self.input_type]
        self.output_names = [o.name for o in self.session.get_outputs()]
        self.providers = list(self.session.get_providers())
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)
        self.saturation_warning = ""
        if (
            self.providers[0] == "CPUExecutionProvider"
            and self.metadata.get(WEIGHT_BITS_KEY) == "8"
        ):
            if int8_pair_sums_saturate(*cpu_flags()):
                self.saturation_warning = (
                    f"{self.path.name} has 8-bit INT8 weights, and this CPU has no VNNI: ONNX"
                    " Runtime's INT8 kernels here add pairs of products in saturating 16-bit"
                    " arithmetic, which can clip convolution sums (worst on bright images) and"
                    " cost accuracy. Re-export for this CPU with scripts/export_yolo.py"
                    " --reduce-range (7-bit weights: no overflow), or use the fp32 model"
                )
                _LOG.warning("%s", self.saturation_warning)

    def boxes_normalised(self, layout_kind: str) -> bool:
        """ONNX exports give boxes in input pixels in every layout."""
        return False

    def static_input_hw(self) -> tuple[int, int] | None:
        """Input ``(height, width)`` when the model fixes them, else None."""
        if len(self.input_shape) == 4 and all(isinstance(d, int) for d in self.input_shape[2:]):
            return int(self.input_shape[2]), int(self.input_shape[3])
        return None

    def run(self, tensor: np.ndarray) -> list[np.ndarray]:
        """Run the model on an NCHW tensor; returns all outputs.

        ``tensor`` should be of :attr:`input_dtype` (the detector's letterbox makes it so); a
        float32 tensor given to a float16 model is converted. uint8 models take grey levels
        0..255, not [0, 1] values, so a float tensor for them is an error.
        """
        if tensor.dtype != self.input_dtype:
            if self.input_dtype == np.uint8:
                raise ValueError(
                    f"{self.path.name} takes uint8 grey levels; letterbox with dtype=np.uint8"
                )
            tensor = tensor.astype(self.input_dtype)
        return self.session.run(self.output_names, {self.input_name: tensor})


def _tflite_metadata(path: Path) -> dict:
    """Ultralytics appends a zip holding ``metadata.json`` to its TFLite files."""
    if not zipfile.is_zipfile(path):
        return {}
    try:
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
            if not names:
                return {}
            text = z.read(names[0]).decode("utf-8")
    except (zipfile.BadZipFile, OSError, UnicodeDecodeError):
        return {}
    try:
        meta = json.loads(text)
    except json.JSONDecodeError:
        import ast

        try:
            meta = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            return {}
    return meta if isinstance(meta, dict) else {}


class LiteRtEngine:
    """A LiteRT (TFLite) interpreter for a one-input image model (``ai-edge-litert``).

    NHWC inputs are fed from the NCHW tensor the preprocessing makes; int8/uint8 inputs and
    outputs are (de)quantised with the model's own scale and zero point. Box units vary by
    exporter: onnx2tf exports (NHWC input) of Ultralytics < 8.4 normalise the boxes to the
    input size in every layout, 8.4's ``saved_model`` route does not; litert-torch exports
    (NCHW input, Ultralytics >= 8.4) normalise the one-to-many ``[1, 4+nc, N]`` output but
    give the end-to-end ``[1, K, 6]`` output in input pixels. The detector therefore reads them
    from the warm-up output; ``boxes_normalised`` is the fallback convention.
    """

    name = "litert"

    def __init__(self, path: str | os.PathLike, config: EngineConfig | None = None) -> None:
        config = config or EngineConfig()
        self.path = _check_file(path, (".tflite",), "TFLite")
        try:
            from ai_edge_litert.interpreter import Interpreter
        except ImportError as exc:
            raise ModelError(
                f"backend tflite needs the optional package ai-edge-litert to run {self.path}:"
                " pip install ai-edge-litert==2.3.0 (or use backend onnx)"
            ) from exc
        try:
            self.interpreter = Interpreter(
                model_path=str(self.path), num_threads=config.threads or os.cpu_count() or 1
            )
            self.interpreter.allocate_tensors()
        except Exception as exc:
            raise ModelError(
                f"could not load TFLite model {self.path}: {exc}. Is it a complete .tflite file?"
            ) from exc
        ins = self.interpreter.get_input_details()
        if len(ins) != 1:
            raise ModelError(f"TFLite model {self.path} has {len(ins)} inputs; one is expected")
        self._in = ins[0]
        self._outs = self.interpreter.get_output_details()
        self.input_shape = tuple(int(d) for d in self._in["shape"])
        self.nhwc = len(self.input_shape) == 4 and self.input_shape[3] == 3
        self.input_dtype = np.dtype(np.float32)  # run() quantises int8/uint8 inputs itself
        self.providers = ["LiteRT CPU"]
        self.metadata = {k: str(v) for k, v in _tflite_metadata(self.path).items()}

    def boxes_normalised(self, layout_kind: str) -> bool:
        """The exporters' convention: are the boxes of a ``layout_kind`` output in [0, 1]?

        Only the fallback: the detector reads the units from the model's warm-up output
        (``decoders.box_units``), because Ultralytics 8.4's ``saved_model`` route gives NHWC
        files with pixel boxes where older versions normalised them.
        """
        return self.nhwc or layout_kind != "end2end"

    def static_input_hw(self) -> tuple[int, int] | None:
        """Input ``(height, width)``."""
        if len(self.input_shape) != 4:
            return None
        return self.input_shape[1:3] if self.nhwc else self.input_shape[2:4]

    def run(self, tensor: np.ndarray) -> list[np.ndarray]:
        """Run the model on an NCHW float32 tensor; returns float32 outputs."""
        x = np.transpose(tensor, (0, 2, 3, 1)) if self.nhwc else tensor
        dtype = self._in["dtype"]
        if dtype in (np.int8, np.uint8):
            scale, zero = self._in["quantization"]
            info = np.iinfo(dtype)
            x = np.clip(np.rint(x / scale + zero), info.min, info.max)
        self.interpreter.set_tensor(self._in["index"], np.ascontiguousarray(x, dtype=dtype))
        self.interpreter.invoke()
        outs = []
        for d in self._outs:
            y = self.interpreter.get_tensor(d["index"])
            if d["dtype"] in (np.int8, np.uint8):
                scale, zero = d["quantization"]
                y = (y.astype(np.float32) - zero) * scale
            outs.append(np.asarray(y, dtype=np.float32))
        return outs
