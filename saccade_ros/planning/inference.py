"""State inference: closed-form posterior log-odds per block after one observation."""

from __future__ import annotations

import numpy as np

from saccade_ros.planning.model import LOG_EPS, GenerativeModel


def log_sigmoid(x: np.ndarray) -> np.ndarray:
    """``log(1 / (1 + exp(-x)))`` without overflow, elementwise."""
    return -np.logaddexp(0.0, -x)


def sigmoid(x: np.ndarray) -> np.ndarray:
    """P(present) from log-odds, elementwise."""
    return np.exp(log_sigmoid(x))


def infer_states(
    model: GenerativeModel, logit_prior: np.ndarray, fixation: int, cell_conf: np.ndarray
) -> np.ndarray:
    """Posterior log-odds of "target present" for every block after one observation.

    The fixation state is observed, so mean-field fixed-point iteration (pymdp's ``fpi``)
    converges to the exact per-block Bayes update with pymdp's eps-clipped logs::

        x_i' = max(log q_i, log eps) - max(log(1 - q_i), log eps)
               + visible_i * ((1 - c_i) * llr_none + c_i * llr_object)

    Parameters
    ----------
    model : GenerativeModel
    logit_prior : array, shape (N,)
        Prior log-odds (the previous step's prediction).
    fixation : int
        Fixation at which the image was captured.
    cell_conf : array, shape (W*H,)
        Target confidence per FOV cell in [0, 1] (see ``GridGeometry.cell_confidence``).

    Returns
    -------
    logit_post : array, shape (N,)
    """
    n = model.num_blocks
    conf = np.append(np.clip(np.asarray(cell_conf, np.float64), 0.0, 1.0), 0.0)
    c = conf[model.cell_of[fixation, :n]]
    vis = model.visible[fixation]
    x = np.asarray(logit_prior, np.float64)
    lp1 = np.maximum(log_sigmoid(x), LOG_EPS)
    lp0 = np.maximum(log_sigmoid(-x), LOG_EPS)
    evidence = np.where(vis, (1.0 - c) * model.llr_none + c * model.llr_object, 0.0)
    return lp1 - lp0 + evidence


def predict_states(model: GenerativeModel, logit_post: np.ndarray) -> np.ndarray:
    """Apply B: relax every block toward ``prior_present`` by ``decay`` (identity at 0).

    Returns
    -------
    logit_pred : array, shape (N,)
    """
    lam = model.config.decay
    x = np.asarray(logit_post, np.float64)
    if lam == 0.0:
        return x.copy()
    q0 = model.config.prior_present
    l1 = np.logaddexp(np.log1p(-lam) + log_sigmoid(x), np.log(lam * q0))
    l0 = np.logaddexp(np.log1p(-lam) + log_sigmoid(-x), np.log(lam * (1.0 - q0)))
    return l1 - l0
