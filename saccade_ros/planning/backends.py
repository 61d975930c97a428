"""One planning step (infer_states + predict + infer_policies) in numpy, jax or ONNX Runtime."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from saccade_ros.planning.control import infer_policies
from saccade_ros.planning.inference import infer_states, predict_states
from saccade_ros.planning.model import EPS, LOG_EPS, GenerativeModel


@dataclass(frozen=True)
class StepOptions:
    """The optional inputs of one planning step; None takes the model's default.

    Attributes
    ----------
    cell_vis : array, shape (W*H,), optional
        Visible fraction (or seen share) of each cell's block at capture; default the
        fixation's own at its commanded angles.
    cell_utility : array, shape (W*H,), optional
        C per cell; default the mode's.
    fixation_utility : array, shape (P,), optional
        Utility added per fixation; default 0 (hunt's held target).
    evidence_weight : float
        Weight of this frame's evidence in [0, 1] (1 = a full, independent look).
    plan_vis : array, shape (P, W*H), optional
        Visible fraction of each cell of each fixation for the next look; default
        ``model.cell_vis``.
    """

    cell_vis: np.ndarray | None = None
    cell_utility: np.ndarray | None = None
    fixation_utility: np.ndarray | None = None
    evidence_weight: float = 1.0
    plan_vis: np.ndarray | None = None

    def filled(
        self, model: GenerativeModel, fixation: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray]:
        """``(cell_vis, cell_utility, fixation_utility, evidence_weight, plan_vis)`` with the
        defaults filled in, float64."""
        vis = model.cell_vis[int(fixation)] if self.cell_vis is None else self.cell_vis
        util = model.cell_utility if self.cell_utility is None else self.cell_utility
        extra = self.fixation_utility
        extra = np.zeros(model.num_blocks) if extra is None else extra
        plan = model.cell_vis if self.plan_vis is None else self.plan_vis
        return (
            np.asarray(vis, np.float64).reshape(-1),
            np.asarray(util, np.float64).reshape(-1),
            np.asarray(extra, np.float64).reshape(-1),
            float(self.evidence_weight),
            np.asarray(plan, np.float64).reshape(model.fov.shape),
        )


#: The step of the paper's model: every option at its default.
DEFAULT_OPTIONS = StepOptions()


class StepBackend(Protocol):
    """One planning step from the prior to the posterior, the prediction and neg EFE."""

    name: str

    def step(
        self,
        logit_prior: np.ndarray,
        fixation: int,
        cell_conf: np.ndarray,
        options: StepOptions = DEFAULT_OPTIONS,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(logit_post (N,), logit_pred (N,), neg_efe (P,))``, float64."""
        ...


class NumpyBackend:
    """The closed-form vectorised numpy step (default)."""

    name = "numpy"

    def __init__(self, model: GenerativeModel) -> None:
        self.model = model

    def step(
        self,
        logit_prior: np.ndarray,
        fixation: int,
        cell_conf: np.ndarray,
        options: StepOptions = DEFAULT_OPTIONS,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :class:`StepBackend`."""
        m, fixation, o = self.model, int(fixation), options
        post = infer_states(m, logit_prior, fixation, cell_conf, o.cell_vis, o.evidence_weight)
        pred = predict_states(m, post)
        neg_efe = infer_policies(m, pred, fixation, o.cell_utility, o.fixation_utility, o.plan_vis)
        return post, pred, neg_efe


class JaxBackend:
    """The same step in jax.numpy, jit-compiled, float64 (``jax.enable_x64`` scoped)."""

    name = "jax"

    def __init__(self, model: GenerativeModel) -> None:
        import jax  # lazy: the runtime only imports jax when this backend is chosen
        import jax.numpy as jnp

        self._jax = jax
        self.model = m = model
        cfg = model.config
        n = m.num_blocks
        lam, q0 = m.relax_fraction(cfg.horizon), cfg.prior_present
        hit, fa, cost = cfg.hit_rate, cfg.false_alarm_rate, cfg.saccade_cost
        with jax.enable_x64(True):
            cell_of = jnp.asarray(m.cell_of[:, :n])
            visible = jnp.asarray(m.visible, dtype=jnp.float64)
            fov = jnp.asarray(m.fov)
            distance = jnp.asarray(m.distance)
            spread = jnp.asarray(m.spread_matrix(cfg.horizon)) if m.spreads else None

        def log_sig(x):
            return -jnp.logaddexp(0.0, -x)

        def xlogx(p):
            return p * jnp.log(jnp.maximum(p, EPS))

        def log(p):
            return jnp.log(jnp.maximum(p, EPS))

        def step(x, fixation, cell_conf, cell_vis, cell_utility, fixation_utility, weight, f_plan):
            conf = jnp.append(jnp.clip(cell_conf, 0.0, 1.0), 0.0)
            fv = jnp.append(jnp.clip(cell_vis, 0.0, 1.0), 0.0)
            cells = cell_of[fixation]
            c, f = conf[cells], fv[cells]
            llr_none = log(1.0 - f * hit) - log(1.0 - f * fa)
            llr_obj = log(f * hit) - log(f * fa)
            ev = weight * visible[fixation] * ((1.0 - c) * llr_none + c * llr_obj)
            post = jnp.maximum(log_sig(x), LOG_EPS) - jnp.maximum(log_sig(-x), LOG_EPS) + ev
            l1, l0 = log_sig(post), log_sig(-post)
            if spread is not None:
                l1 = jnp.log(jnp.maximum(spread @ jnp.exp(l1), 1e-300))
                l0 = jnp.log(jnp.maximum(spread @ jnp.exp(l0), 1e-300))
            if lam > 0.0:
                l1 = jnp.logaddexp(jnp.log1p(-lam) + l1, jnp.log(lam * q0))
                l0 = jnp.logaddexp(jnp.log1p(-lam) + l0, jnp.log(lam * (1 - q0)))
            pred = l1 - l0 if (spread is not None or lam > 0.0) else post
            xp = jnp.append(pred, 0.0)[fov]
            p1, p0 = jnp.exp(log_sig(xp)), jnp.exp(log_sig(-xp))
            h, a = f_plan * hit, f_plan * fa
            qo = a * p0 + h * p1
            ig = -(xlogx(1.0 - qo) + xlogx(qo))
            ig = ig + p0 * (xlogx(1.0 - a) + xlogx(a)) + p1 * (xlogx(1.0 - h) + xlogx(h))
            neg_efe = ig.sum(axis=1) + qo @ cell_utility + fixation_utility
            if cost > 0.0:
                neg_efe = neg_efe - cost * distance[fixation]
            return post, pred, neg_efe

        with jax.enable_x64(True):
            self._step = jax.jit(step)

    def step(
        self,
        logit_prior: np.ndarray,
        fixation: int,
        cell_conf: np.ndarray,
        options: StepOptions = DEFAULT_OPTIONS,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :class:`StepBackend`."""
        vis, util, extra, weight, plan = options.filled(self.model, fixation)
        with self._jax.enable_x64(True):
            out = self._step(
                np.asarray(logit_prior, np.float64),
                np.int64(fixation),
                np.asarray(cell_conf, np.float64),
                vis,
                util,
                extra,
                np.float64(weight),
                plan,
            )
            return tuple(np.asarray(o, dtype=np.float64) for o in out)  # type: ignore[return-value]


def export_onnx(model: GenerativeModel, opset: int = 17):
    """Build the ONNX graph of one planning step (float64) with ``onnx.helper``.

    Inputs: ``logit_prior`` double (N,), ``fixation`` int64 (1,), ``cell_conf`` double
    (W*H,), ``cell_vis`` double (W*H,), ``cell_utility`` double (W*H,),
    ``fixation_utility`` double (P,), ``evidence_weight`` double (1,), ``plan_vis``
    double (P, W*H) (:class:`StepOptions`). Outputs: ``logit_post`` (N,), ``logit_pred``
    (N,), ``neg_efe`` (P,).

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
    hit, fa = cfg.hit_rate, cfg.false_alarm_rate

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

    def log_clip(p: str) -> str:
        return op("Log", op("Max", p, eps))

    def row(table: str) -> str:  # table[fixation], shape (N,)
        return op("Reshape", op("Gather", table, "fixation", axis=0), shape_n)

    # posterior
    conf = op("Concat", op("Clip", "cell_conf", zero, one), zero1, axis=0)
    fvis = op("Concat", op("Clip", "cell_vis", zero, one), zero1, axis=0)
    cells = row(const("cell_of", m.cell_of[:, :n]))
    c = op("Gather", conf, cells, axis=0)
    f = op("Gather", fvis, cells, axis=0)
    f_hit = op("Mul", f, const("c_hit", hit))
    f_fa = op("Mul", f, const("c_fa", fa))
    llr_none = op("Sub", log_clip(op("Sub", one, f_hit)), log_clip(op("Sub", one, f_fa)))
    llr_obj = op("Sub", log_clip(f_hit), log_clip(f_fa))
    vis = row(const("visible", m.visible.astype(np.float64)))
    ev = op(
        "Mul",
        op("Mul", vis, "evidence_weight"),
        op("Add", op("Mul", op("Sub", one, c), llr_none), op("Mul", c, llr_obj)),
    )
    lp1 = op("Max", log_sig("logit_prior"), log_eps)
    lp0 = op("Max", log_sig(op("Neg", "logit_prior")), log_eps)
    nodes.append(helper.make_node("Add", [op("Sub", lp1, lp0), ev], ["logit_post"]))
    # prediction over the horizon
    lam = m.relax_fraction(cfg.horizon)
    if lam > 0.0 or m.spreads:
        l1, l0 = log_sig("logit_post"), log_sig(op("Neg", "logit_post"))
        if m.spreads:
            spread, tiny = const("spread", m.spread_matrix(cfg.horizon)), const("tiny", 1e-300)
            l1 = op("Log", op("Max", op("MatMul", spread, op("Exp", l1)), tiny))
            l0 = op("Log", op("Max", op("MatMul", spread, op("Exp", l0)), tiny))
        if lam > 0.0:
            a = const("log1m_lambda", np.log1p(-lam))
            l1 = logaddexp(op("Add", a, l1), const("lq1", np.log(lam * cfg.prior_present)))
            l0 = logaddexp(op("Add", a, l0), const("lq0", np.log(lam * (1.0 - cfg.prior_present))))
        nodes.append(helper.make_node("Sub", [l1, l0], ["logit_pred"]))
    else:
        nodes.append(helper.make_node("Identity", ["logit_post"], ["logit_pred"]))
    # negative EFE per fixation, per cell with the cell's visible fraction
    fov = const("fov", m.fov)
    xp = op("Gather", op("Concat", "logit_pred", zero1, axis=0), fov, axis=0)
    p1 = op("Exp", log_sig(xp))
    p0 = op("Exp", log_sig(op("Neg", xp)))
    h_plan = op("Mul", "plan_vis", const("c_hit_plan", hit))
    a_plan = op("Mul", "plan_vis", const("c_fa_plan", fa))

    def neg_entropy(p: str) -> str:
        return op("Add", xlogx(op("Sub", one, p)), xlogx(p))

    qo = op("Add", op("Mul", a_plan, p0), op("Mul", h_plan, p1))
    h_qo = op("Neg", op("Add", xlogx(op("Sub", one, qo)), xlogx(qo)))
    ig = op(
        "Add",
        h_qo,
        op(
            "Add",
            op("Mul", p0, neg_entropy(a_plan)),
            op("Mul", p1, neg_entropy(h_plan)),
        ),
    )
    gain = op("ReduceSum", ig, axis1, keepdims=0)
    util = op("Add", op("MatMul", qo, "cell_utility"), "fixation_utility")
    total = op("Add", gain, util)
    if cfg.saccade_cost > 0.0:
        dist = row(const("distance", m.distance))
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
            helper.make_tensor_value_info("cell_vis", dbl, [nc]),
            helper.make_tensor_value_info("cell_utility", dbl, [nc]),
            helper.make_tensor_value_info("fixation_utility", dbl, [n]),
            helper.make_tensor_value_info("evidence_weight", dbl, [1]),
            helper.make_tensor_value_info("plan_vis", dbl, [n, nc]),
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

        self.model = model
        self.proto = export_onnx(model)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        self._sess = ort.InferenceSession(
            self.proto.SerializeToString(), opts, providers=["CPUExecutionProvider"]
        )

    def step(
        self,
        logit_prior: np.ndarray,
        fixation: int,
        cell_conf: np.ndarray,
        options: StepOptions = DEFAULT_OPTIONS,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :class:`StepBackend`."""
        vis, util, extra, weight, plan = options.filled(self.model, fixation)
        post, pred, neg_efe = self._sess.run(
            None,
            {
                "logit_prior": np.asarray(logit_prior, np.float64),
                "fixation": np.array([int(fixation)], np.int64),
                "cell_conf": np.asarray(cell_conf, np.float64),
                "cell_vis": vis,
                "cell_utility": util,
                "fixation_utility": extra,
                "evidence_weight": np.array([weight], np.float64),
                "plan_vis": plan,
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
