"""Policy evaluation (negative expected free energy per fixation) and action selection."""

from __future__ import annotations

import numpy as np

from saccade_ros.planning.inference import sigmoid
from saccade_ros.planning.model import EPS, GenerativeModel, PlannerConfig


def _xlogx(p: np.ndarray) -> np.ndarray:
    return np.where(p > 0.0, p * np.log(np.maximum(p, EPS)), 0.0)


def fixation_terms(
    model: GenerativeModel, logit_pred: np.ndarray, plan_vis: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Information gain and P(outcome "object") of every cell of every fixation under the
    predicted belief, with the cell's visible fraction ``f`` (``plan_vis``, default
    ``model.cell_vis``).

    For block b seen with fraction f: ``Q(object) = f (fa p0 + hit p1)`` and
    ``IG = H[Q(o)] - (p0 H[f fa] + p1 H[f hit])`` (nats; Bernoulli entropies); cells off
    the grid have f = 0 and contribute 0.

    Returns
    -------
    info_gain, p_object : arrays, shape (P, W*H)
    """
    cfg = model.config
    x = np.append(np.asarray(logit_pred, np.float64), 0.0)[model.fov]
    p1, p0 = sigmoid(x), sigmoid(-x)
    f = model.cell_vis if plan_vis is None else np.asarray(plan_vis, np.float64)
    hit, fa = f * cfg.hit_rate, f * cfg.false_alarm_rate
    qo = fa * p0 + hit * p1
    h_qo = -(_xlogx(1.0 - qo) + _xlogx(qo))
    h_a = p0 * -(_xlogx(1.0 - fa) + _xlogx(fa)) + p1 * -(_xlogx(1.0 - hit) + _xlogx(hit))
    return h_qo - h_a, qo


def infer_policies(
    model: GenerativeModel,
    logit_pred: np.ndarray,
    fixation: int,
    cell_utility: np.ndarray | None = None,
    fixation_utility: np.ndarray | None = None,
    plan_vis: np.ndarray | None = None,
) -> np.ndarray:
    """Negative expected free energy of fixating each block next.

    ``neg_efe[u] = sum over FOV cells c of u of (info_gain[u, c] + C_c *
    Q(object at b = fov[u, c])) + U[u] - saccade_cost * |u - fixation|``.

    Parameters
    ----------
    model : GenerativeModel
    logit_pred : array, shape (N,)
        Predicted log-odds for the next step (``predict_states`` of the posterior).
    fixation : int
        Current fixation (origin of the saccade cost).
    cell_utility : array, shape (W*H,), optional
        C on "object" per cell (default ``model.cell_utility``).
    fixation_utility : array, shape (P,), optional
        ``U``: utility added per fixation (default 0; hunt's held target, whose outcome
        "seen centred" has its own belief).
    plan_vis : array, shape (P, W*H), optional
        Visible fraction of each cell of each fixation for the next look (default
        ``model.cell_vis``; with ``persistent_position``, the share of the target's
        probability the look would see, :func:`~saccade_ros.planning.inference.seen_fraction`).

    Returns
    -------
    neg_efe : array, shape (P,)
    """
    info_gain, p_object = fixation_terms(model, logit_pred, plan_vis)
    util = model.cell_utility if cell_utility is None else np.asarray(cell_utility, np.float64)
    neg_efe = info_gain.sum(axis=1) + p_object @ util
    if fixation_utility is not None:
        neg_efe = neg_efe + np.asarray(fixation_utility, np.float64)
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
