"""Policy evaluation (negative expected free energy per fixation) and action selection."""

from __future__ import annotations

import numpy as np

from saccade_ros.planning.inference import sigmoid
from saccade_ros.planning.model import EPS, GenerativeModel, PlannerConfig


def _xlogx(p: np.ndarray) -> np.ndarray:
    return np.where(p > 0.0, p * np.log(np.maximum(p, EPS)), 0.0)


def block_terms(model: GenerativeModel, logit_pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-block information gain and P(outcome "object") under the predicted belief.

    Returns
    -------
    info_gain : array, shape (N + 1,)
        ``H[Q(o_i)] - E_Q(s_i) H[P(o_i | s_i)]`` (nats) for a visible block; the padding
        entry N is 0.
    p_object : array, shape (N + 1,)
        ``Q(o_i = object)``; the padding entry is 0.
    """
    cfg = model.config
    p1 = sigmoid(np.asarray(logit_pred, np.float64))
    p0 = sigmoid(-np.asarray(logit_pred, np.float64))
    qo_none = (1.0 - cfg.false_alarm_rate) * p0 + (1.0 - cfg.hit_rate) * p1
    qo_obj = cfg.false_alarm_rate * p0 + cfg.hit_rate * p1
    h_qo = -(_xlogx(qo_none) + _xlogx(qo_obj))
    info_gain = h_qo - (p0 * model.entropy_absent + p1 * model.entropy_present)
    return np.append(info_gain, 0.0), np.append(qo_obj, 0.0)


def infer_policies(model: GenerativeModel, logit_pred: np.ndarray, fixation: int) -> np.ndarray:
    """Negative expected free energy of fixating each block next.

    ``neg_efe[u] = sum over FOV cells of u of (info_gain[b] + C_cell * Q(object at b))
    - saccade_cost * |u - fixation|``: a gather-sum of per-block terms over each
    fixation's footprint (cells off the grid contribute 0).

    Parameters
    ----------
    model : GenerativeModel
    logit_pred : array, shape (N,)
        Predicted log-odds for the next step (``predict_states`` of the posterior).
    fixation : int
        Current fixation (origin of the saccade cost).

    Returns
    -------
    neg_efe : array, shape (P,)
    """
    info_gain, p_object = block_terms(model, logit_pred)
    neg_efe = info_gain[model.fov].sum(axis=1) + p_object[model.fov] @ model.cell_utility
    if model.config.saccade_cost > 0.0:
        neg_efe = neg_efe - model.config.saccade_cost * model.distance[int(fixation)]
    return neg_efe


def policy_posterior(neg_efe: np.ndarray, gamma: float) -> np.ndarray:
    """``q_pi = softmax(gamma * neg_efe)``, shape (P,)."""
    z = gamma * np.asarray(neg_efe, np.float64)
    z = z - z.max()
    e = np.exp(z)
    return e / e.sum()


def select_action(
    neg_efe: np.ndarray, config: PlannerConfig, rng: np.random.Generator | None = None
) -> int:
    """Choose the next fixation.

    Deterministic: the lowest block id whose negative EFE is within ``tie_tolerance`` of
    the maximum. Stochastic: a sample from ``softmax(gamma * neg_efe)`` drawn with ``rng``
    (required).
    """
    neg_efe = np.asarray(neg_efe, np.float64)
    if not np.all(np.isfinite(neg_efe)):
        raise ValueError("neg_efe contains non-finite values")
    if config.action_selection == "deterministic":
        best = neg_efe.max()
        return int(np.flatnonzero(neg_efe >= best - config.tie_tolerance)[0])
    if rng is None:
        raise ValueError("stochastic action selection needs an rng (np.random.Generator)")
    q_pi = policy_posterior(neg_efe, config.gamma)
    return int(rng.choice(q_pi.shape[0], p=q_pi))
