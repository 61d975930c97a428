"""State inference: closed-form posterior log-odds per block after one observation."""

from __future__ import annotations

import numpy as np

from saccade_ros.planning.model import EPS, LOG_EPS, GenerativeModel


def log_sigmoid(x: np.ndarray) -> np.ndarray:
    """``log(1 / (1 + exp(-x)))`` without overflow, elementwise."""
    return -np.logaddexp(0.0, -x)


def sigmoid(x: np.ndarray) -> np.ndarray:
    """P(present) from log-odds, elementwise."""
    return np.exp(log_sigmoid(x))


def evidence_llr(model: GenerativeModel, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Log-likelihood ratios (present vs absent) of the outcomes "none" and "object" for
    blocks seen with visible fraction ``f`` (eps-clipped as pymdp):
    ``log clip(1 - f hit) - log clip(1 - f fa)`` and ``log clip(f hit) - log clip(f fa)``;
    both 0 where ``f = 0``.

    Returns
    -------
    llr_none, llr_object : arrays shaped like ``f``
    """
    cfg = model.config
    f = np.asarray(f, np.float64)

    def log(p: np.ndarray) -> np.ndarray:
        return np.log(np.maximum(p, EPS))

    hit, fa = f * cfg.hit_rate, f * cfg.false_alarm_rate
    return log(1.0 - hit) - log(1.0 - fa), log(hit) - log(fa)


def infer_states(
    model: GenerativeModel,
    logit_prior: np.ndarray,
    fixation: int,
    cell_conf: np.ndarray,
    cell_vis: np.ndarray | None = None,
    evidence_weight: float = 1.0,
) -> np.ndarray:
    """Posterior log-odds of "target present" for every block after one observation.

    The fixation state is observed, so mean-field fixed-point iteration (pymdp's ``fpi``)
    converges to the exact per-block Bayes update with pymdp's eps-clipped logs::

        x_i' = max(log q_i, log eps) - max(log(1 - q_i), log eps)
               + w * visible_i * ((1 - c_i) * llr_none(f_i) + c_i * llr_object(f_i))

    ``w`` < 1 tempers the evidence of a frame that is not an independent look (pymdp: the
    observation ``[w (1-c), w c, 1 - w]``, whose "not visible" share has the same
    likelihood under both states).

    Parameters
    ----------
    model : GenerativeModel
    logit_prior : array, shape (N,)
        Prior log-odds (the prediction of the previous posterior).
    fixation : int
        Fixation at which the image was captured.
    cell_conf : array, shape (W*H,)
        Target confidence per FOV cell in [0, 1] (see ``GridGeometry.cell_confidence``).
    cell_vis : array, shape (W*H,), optional
        Visible fraction ``f`` of each cell's block at the pose of capture
        (``GridGeometry.cell_visibility``); default the fixation's own (``model.cell_vis``).
    evidence_weight : float
        ``w`` in [0, 1]: 1 = a full, independent look.

    Returns
    -------
    logit_post : array, shape (N,)
    """
    n = model.num_blocks
    conf = np.append(np.clip(np.asarray(cell_conf, np.float64), 0.0, 1.0), 0.0)
    vis_cells = model.cell_vis[fixation] if cell_vis is None else cell_vis
    f = np.append(np.clip(np.asarray(vis_cells, np.float64), 0.0, 1.0), 0.0)
    cells = model.cell_of[fixation, :n]
    c, f = conf[cells], f[cells]
    llr_none, llr_object = evidence_llr(model, f)
    x = np.asarray(logit_prior, np.float64)
    lp1 = np.maximum(log_sigmoid(x), LOG_EPS)
    lp0 = np.maximum(log_sigmoid(-x), LOG_EPS)
    evidence = np.where(model.visible[fixation], (1.0 - c) * llr_none + c * llr_object, 0.0)
    evidence = float(evidence_weight) * evidence
    return lp1 - lp0 + evidence


def predict_states(
    model: GenerativeModel, logit_post: np.ndarray, dt: float | None = None
) -> np.ndarray:
    """Apply B over ``dt`` s (default ``horizon``): spread by the motion model
    ``M(dt)`` and relax every block toward ``prior_present`` by ``lambda(dt)``::

        q' = (1 - lambda) M q + lambda q0        (the same for 1 - q, so q' + (1-q)' = 1)

    The identity without a target speed, ``relax_time`` and ``decay`` (the paper).

    Returns
    -------
    logit_pred : array, shape (N,)
    """
    dt = model.config.horizon if dt is None else float(dt)
    lam = model.relax_fraction(dt)
    x = np.asarray(logit_post, np.float64)
    if lam == 0.0 and not model.spreads:
        return x.copy()
    q0 = model.config.prior_present
    l1, l0 = log_sigmoid(x), log_sigmoid(-x)
    if model.spreads:
        g = model.geometry
        m_tilt, m_pan = model.spread_matrices(dt)

        def spread(log_p: np.ndarray) -> np.ndarray:
            p = np.exp(log_p).reshape(g.L, g.K)
            return np.log(np.maximum((m_tilt @ p @ m_pan.T).reshape(-1), 1e-300))

        l1, l0 = spread(l1), spread(l0)
    if lam > 0.0:
        l1 = np.logaddexp(np.log1p(-lam) + l1, np.log(lam * q0))
        l0 = np.logaddexp(np.log1p(-lam) + l0, np.log(lam * (1.0 - q0)))
    return l1 - l0


# --- persistent position: a target keeps its place inside its block ---------------------
def seen_fraction(position: np.ndarray, part_vis: np.ndarray) -> np.ndarray:
    """Share of a present target's probability that a look sees: ``sum_j position_j v_j``
    over the parts j of its block (``position``: where in the block the target is, given
    it is present; ``v``: the visible fraction of each part in the look).

    With a uniform ``position`` this is the block's visible fraction ``f``.

    Parameters
    ----------
    position, part_vis : arrays, shape (..., R*R)

    Returns
    -------
    s : array, shape (...), in [0, 1]
    """
    s = np.sum(np.asarray(position, np.float64) * np.asarray(part_vis, np.float64), axis=-1)
    return np.clip(s, 0.0, 1.0)


def update_position(
    model: GenerativeModel,
    position: np.ndarray,
    part_vis: np.ndarray,
    conf: np.ndarray,
    weight: float = 1.0,
) -> np.ndarray:
    """Where in each seen block a present target is, after one look: Bayes over the parts,
    ``position_j (1 - c)(1 - hit v_j) + c hit v_j``, tempered by ``weight`` like the
    evidence, renormalised per block.

    Parameters
    ----------
    position : array, shape (M, R*R)
        Rows of the blocks in view.
    part_vis : array, shape (M, R*R)
        Visible fraction of each part in this look.
    conf : array, shape (M,)
        Target confidence of each block in this look.

    Returns
    -------
    position : array, shape (M, R*R)
    """
    hit = model.config.hit_rate
    v = np.asarray(part_vis, np.float64)
    c = np.clip(np.asarray(conf, np.float64), 0.0, 1.0)[:, None]
    like = (1.0 - c) * (1.0 - hit * v) + c * hit * v
    post = np.asarray(position, np.float64) * np.maximum(like, EPS) ** float(weight)
    total = post.sum(axis=1, keepdims=True)
    return np.where(total > 0.0, post / np.maximum(total, 1e-300), position)


def predict_position(
    model: GenerativeModel,
    logit_post: np.ndarray,
    logit_pred: np.ndarray,
    position: np.ndarray,
    dt: float,
) -> np.ndarray:
    """``position`` after ``dt`` s of B: the probability that stayed in a block (did not
    spread out, did not relax) keeps its place; probability that arrived (from the
    neighbours, or the relaxation toward the prior) is uniform over the block.

    Returns
    -------
    position : array, shape (N, R*R)
    """
    q, q_pred = sigmoid(np.asarray(logit_post)), sigmoid(np.asarray(logit_pred))
    m_tilt, m_pan = model.spread_matrices(dt)
    stay = (1.0 - model.relax_fraction(dt)) * np.outer(np.diag(m_tilt), np.diag(m_pan)).ravel()
    stay = np.minimum(stay * q, q_pred)[:, None]
    position = np.asarray(position, np.float64)
    uniform = 1.0 / position.shape[1]
    q_pred = np.maximum(q_pred, 1e-300)[:, None]
    return (stay * position + (q_pred - stay) * uniform) / q_pred
