"""One planning step (infer_states + predict + infer_policies) in numpy, jax or ONNX Runtime."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from saccade_ros.planning.control import infer_policies
from saccade_ros.planning.inference import infer_states, predict_states
from saccade_ros.planning.model import EPS, LOG_EPS, GenerativeModel


class StepBackend(Protocol):
    """One planning step from the prior to the posterior, the prediction and neg EFE."""

    name: str

    def step(
        self, logit_prior: np.ndarray, fixation: int, cell_conf: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(logit_post (N,), logit_pred (N,), neg_efe (P,))``, float64."""
        ...


class NumpyBackend:
    """The closed-form vectorised numpy step (default)."""

    name = "numpy"

    def __init__(self, model: GenerativeModel) -> None:
        self.model = model

    def step(
        self, logit_prior: np.ndarray, fixation: int, cell_conf: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :class:`StepBackend`."""
        post = infer_states(self.model, logit_prior, int(fixation), cell_conf)
        pred = predict_states(self.model, post)
        return post, pred, infer_policies(self.model, pred, int(fixation))


class JaxBackend:
    """The same step in jax.numpy, jit-compiled, float64 (``jax.enable_x64`` scoped)."""

    name = "jax"

    def __init__(self, model: GenerativeModel) -> None:
        import jax  # lazy: the runtime only imports jax when this backend is chosen
        import jax.numpy as jnp

        self._jax = jax
        m, cfg = model, model.config
        n = m.num_blocks
        with jax.enable_x64(True):
            cell_of = jnp.asarray(m.cell_of[:, :n])
            visible = jnp.asarray(m.visible, dtype=jnp.float64)
            fov = jnp.asarray(m.fov)
            cell_utility = jnp.asarray(m.cell_utility)
            distance = jnp.asarray(m.distance)
        lam, q0 = cfg.decay, cfg.prior_present
        hit, fa, cost = cfg.hit_rate, cfg.false_alarm_rate, cfg.saccade_cost

        def log_sig(x):
            return -jnp.logaddexp(0.0, -x)

        def xlogx(p):
            return p * jnp.log(jnp.maximum(p, EPS))

        def step(x, fixation, cell_conf):
            conf = jnp.append(jnp.clip(cell_conf, 0.0, 1.0), 0.0)
            c = conf[cell_of[fixation]]
            ev = visible[fixation] * ((1.0 - c) * m.llr_none + c * m.llr_object)
            post = jnp.maximum(log_sig(x), LOG_EPS) - jnp.maximum(log_sig(-x), LOG_EPS) + ev
            if lam > 0.0:
                l1 = jnp.logaddexp(jnp.log1p(-lam) + log_sig(post), jnp.log(lam * q0))
                l0 = jnp.logaddexp(jnp.log1p(-lam) + log_sig(-post), jnp.log(lam * (1 - q0)))
                pred = l1 - l0
            else:
                pred = post
            p1, p0 = jnp.exp(log_sig(pred)), jnp.exp(log_sig(-pred))
            qn = (1.0 - fa) * p0 + (1.0 - hit) * p1
            qo = fa * p0 + hit * p1
            ig = -(xlogx(qn) + xlogx(qo)) - (p0 * m.entropy_absent + p1 * m.entropy_present)
            ig = jnp.append(ig, 0.0)
            po = jnp.append(qo, 0.0)
            neg_efe = ig[fov].sum(axis=1) + po[fov] @ cell_utility
            if cost > 0.0:
                neg_efe = neg_efe - cost * distance[fixation]
            return post, pred, neg_efe

        with jax.enable_x64(True):
            self._step = jax.jit(step)

    def step(
        self, logit_prior: np.ndarray, fixation: int, cell_conf: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :class:`StepBackend`."""
        with self._jax.enable_x64(True):
            out = self._step(
                np.asarray(logit_prior, np.float64),
                np.int64(fixation),
                np.asarray(cell_conf, np.float64),
            )
            return tuple(np.asarray(o, dtype=np.float64) for o in out)  # type: ignore[return-value]


def export_onnx(model: GenerativeModel, opset: int = 17):
    """Build the ONNX graph of one planning step (float64) with ``onnx.helper``.

    Inputs: ``logit_prior`` double (N,), ``fixation`` int64 (1,), ``cell_conf`` double
    (W*H,). Outputs: ``logit_post`` (N,), ``logit_pred`` (N,), ``neg_efe`` (P,).

    Returns
    -------
    onnx.ModelProto
    """
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    m, cfg = model, model.config
    n, nc = m.num_blocks, m.geometry.num_cells
    nodes: list = []
    inits: list = []
    counter = [0]

    def const(name: str, value) -> str:
        arr = np.asarray(value)
        if arr.dtype.kind == "f":
            arr = arr.astype(np.float64)
        inits.append(numpy_helper.from_array(arr, name))
        return name

    def op(kind: str, *inputs: str, **attrs) -> str:
        counter[0] += 1
        out = f"{kind.lower()}_{counter[0]}"
        nodes.append(helper.make_node(kind, list(inputs), [out], **attrs))
        return out

    zero, one = const("zero", 0.0), const("one", 1.0)
    zero1 = const("zero1", np.zeros(1))
    log_eps = const("log_eps", LOG_EPS)
    eps = const("eps", EPS)
    shape_n = const("shape_n", np.array([n], np.int64))  # also (P,): P = N fixations
    axis1 = const("axis1", np.array([1], np.int64))

    def log_sig(x: str) -> str:  # -(relu(-x) + log(1 + exp(-|x|)))
        neg = op("Neg", x)
        soft = op(
            "Add", op("Relu", neg), op("Log", op("Add", one, op("Exp", op("Neg", op("Abs", x)))))
        )
        return op("Neg", soft)

    def logaddexp(a: str, b: str) -> str:
        d = op("Abs", op("Sub", a, b))
        return op("Add", op("Max", a, b), op("Log", op("Add", one, op("Exp", op("Neg", d)))))

    def xlogx(p: str) -> str:
        return op("Mul", p, op("Log", op("Max", p, eps)))

    conf = op("Concat", op("Clip", "cell_conf", zero, one), zero1, axis=0)
    cells = op(
        "Reshape", op("Gather", const("cell_of", m.cell_of[:, :n]), "fixation", axis=0), shape_n
    )
    c = op("Gather", conf, cells, axis=0)
    vis = op(
        "Reshape",
        op("Gather", const("visible", m.visible.astype(np.float64)), "fixation", axis=0),
        shape_n,
    )
    ev = op(
        "Mul",
        vis,
        op(
            "Add",
            op("Mul", op("Sub", one, c), const("llr_none", m.llr_none)),
            op("Mul", c, const("llr_object", m.llr_object)),
        ),
    )
    lp1 = op("Max", log_sig("logit_prior"), log_eps)
    lp0 = op("Max", log_sig(op("Neg", "logit_prior")), log_eps)
    nodes.append(helper.make_node("Add", [op("Sub", lp1, lp0), ev], ["logit_post"]))
    if cfg.decay > 0.0:
        a = const("log1m_decay", np.log1p(-cfg.decay))
        l1 = logaddexp(
            op("Add", a, log_sig("logit_post")), const("lq1", np.log(cfg.decay * cfg.prior_present))
        )
        l0 = logaddexp(
            op("Add", a, log_sig(op("Neg", "logit_post"))),
            const("lq0", np.log(cfg.decay * (1.0 - cfg.prior_present))),
        )
        nodes.append(helper.make_node("Sub", [l1, l0], ["logit_pred"]))
    else:
        nodes.append(helper.make_node("Identity", ["logit_post"], ["logit_pred"]))
    p1 = op("Exp", log_sig("logit_pred"))
    p0 = op("Exp", log_sig(op("Neg", "logit_pred")))
    hit, fa = cfg.hit_rate, cfg.false_alarm_rate
    qn = op(
        "Add", op("Mul", const("c_1mfa", 1.0 - fa), p0), op("Mul", const("c_1mhit", 1.0 - hit), p1)
    )
    qo = op("Add", op("Mul", const("c_fa", fa), p0), op("Mul", const("c_hit", hit), p1))
    h_qo = op("Neg", op("Add", xlogx(qn), xlogx(qo)))
    h_a = op(
        "Add",
        op("Mul", p0, const("h_absent", m.entropy_absent)),
        op("Mul", p1, const("h_present", m.entropy_present)),
    )
    ig = op("Concat", op("Sub", h_qo, h_a), zero1, axis=0)
    po = op("Concat", qo, zero1, axis=0)
    fov = const("fov", m.fov)
    gain = op("ReduceSum", op("Gather", ig, fov, axis=0), axis1, keepdims=0)
    util = op("MatMul", op("Gather", po, fov, axis=0), const("cell_utility", m.cell_utility))
    total = op("Add", gain, util)
    if cfg.saccade_cost > 0.0:
        dist = op(
            "Reshape", op("Gather", const("distance", m.distance), "fixation", axis=0), shape_n
        )
        total = op("Sub", total, op("Mul", const("saccade_cost", cfg.saccade_cost), dist))
    nodes.append(helper.make_node("Identity", [total], ["neg_efe"]))

    dbl = TensorProto.DOUBLE
    graph = helper.make_graph(
        nodes,
        "saccade_planning_step",
        [
            helper.make_tensor_value_info("logit_prior", dbl, [n]),
            helper.make_tensor_value_info("fixation", TensorProto.INT64, [1]),
            helper.make_tensor_value_info("cell_conf", dbl, [nc]),
        ],
        [
            helper.make_tensor_value_info("logit_post", dbl, [n]),
            helper.make_tensor_value_info("logit_pred", dbl, [n]),
            helper.make_tensor_value_info("neg_efe", dbl, [n]),
        ],
        initializer=inits,
    )
    proto = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)])
    proto.ir_version = 8
    onnx.checker.check_model(proto)
    return proto


class OnnxBackend:
    """The exported ONNX step (``export_onnx``) run in onnxruntime on the CPU."""

    name = "onnx"

    def __init__(self, model: GenerativeModel) -> None:
        import onnxruntime as ort

        self.proto = export_onnx(model)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        self._sess = ort.InferenceSession(
            self.proto.SerializeToString(), opts, providers=["CPUExecutionProvider"]
        )

    def step(
        self, logit_prior: np.ndarray, fixation: int, cell_conf: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :class:`StepBackend`."""
        post, pred, neg_efe = self._sess.run(
            None,
            {
                "logit_prior": np.asarray(logit_prior, np.float64),
                "fixation": np.array([int(fixation)], np.int64),
                "cell_conf": np.asarray(cell_conf, np.float64),
            },
        )
        return post, pred, neg_efe


def make_backend(model: GenerativeModel, name: str | None = None) -> StepBackend:
    """The backend named ``name`` (default: ``model.config.backend``)."""
    name = model.config.backend if name is None else name
    if name == "numpy":
        return NumpyBackend(model)
    if name == "jax":
        return JaxBackend(model)
    if name == "onnx":
        return OnnxBackend(model)
    raise ValueError(f"unknown planner backend {name!r}; choose numpy, jax or onnx")
