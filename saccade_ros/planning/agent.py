"""The planner agent: belief over the block grid plus one decision ``step`` per observation."""

from __future__ import annotations

import numpy as np

from saccade_ros.detections import Detections
from saccade_ros.geometry import GridGeometry
from saccade_ros.planning.backends import StepBackend, make_backend
from saccade_ros.planning.control import select_action
from saccade_ros.planning.inference import sigmoid
from saccade_ros.planning.model import GenerativeModel, PlannerConfig, build_model


class Agent:
    """Holds the belief and chooses the next fixation after each accepted observation.

    Parameters
    ----------
    geometry : GridGeometry
    config : PlannerConfig, optional
    fixation : int
        Initial fixation (used as the saccade-cost origin until the first observation).
    """

    def __init__(
        self, geometry: GridGeometry, config: PlannerConfig | None = None, fixation: int = 0
    ) -> None:
        self.model: GenerativeModel = build_model(geometry, config)
        self.config = self.model.config
        self.geometry = geometry
        self.backend: StepBackend = make_backend(self.model)
        self._rng = np.random.default_rng(self.config.seed)
        n = geometry.num_blocks
        self.logit_prior = np.full(n, self.model.prior_logit)
        self.logit_post = self.logit_prior.copy()
        self.neg_efe = np.zeros(n)
        self.fixation = int(fixation)
        self.target = int(fixation)
        self.decisions = 0
        self.seen = np.zeros(n, dtype=bool)

    @property
    def belief(self) -> np.ndarray:
        """P(target present) per block after the last observation, shape (N,)."""
        return sigmoid(self.logit_post)

    def entropy_bits(self) -> float:
        """Total Bernoulli entropy of the belief (bits)."""
        p = np.clip(self.belief, 1e-300, 1.0)
        q = np.clip(1.0 - self.belief, 1e-300, 1.0)
        return float(-(p * np.log2(p) + q * np.log2(q)).sum())

    def step(self, fixation: int, cell_conf: np.ndarray) -> int:
        """Update the belief with one observation taken at ``fixation`` and choose the next.

        Parameters
        ----------
        fixation : int
            Block the camera was fixating when the image was captured.
        cell_conf : array, shape (W*H,)
            Target confidence per FOV cell in [0, 1].

        Returns
        -------
        target : int
            The next fixation (block id).
        """
        fixation = int(fixation)
        if not 0 <= fixation < self.geometry.num_blocks:
            raise ValueError(f"fixation must be in [0, {self.geometry.num_blocks}), got {fixation}")
        cell_conf = np.asarray(cell_conf, np.float64).reshape(-1)
        if cell_conf.shape != (self.geometry.num_cells,):
            raise ValueError(
                f"cell_conf must have shape ({self.geometry.num_cells},), got {cell_conf.shape}"
            )
        if not np.all(np.isfinite(cell_conf)):
            raise ValueError("cell_conf contains non-finite values")
        post, pred, neg_efe = self.backend.step(self.logit_prior, fixation, cell_conf)
        self.logit_post, self.logit_prior, self.neg_efe = post, pred, neg_efe
        self.fixation = fixation
        self.seen |= self.model.visible[fixation]
        self.target = select_action(neg_efe, self.config, self._rng)
        self.decisions += 1
        return self.target

    def observe(self, fixation: int, det: Detections) -> int:
        """``step`` with the cell confidences of the target classes in ``det``, for an image
        captured exactly at ``fixation``'s commanded angles."""
        conf = self.geometry.cell_confidence(det, self.config.target_classes)
        return self.step(fixation, conf)

    def observe_at(self, pan: float, tilt: float, det: Detections) -> int:
        """``step`` for an image captured at pose ``(pan, tilt)`` (rad): the evidence is for
        the nearest fixation, each box counts for the block its centre falls in at that pose.
        """
        fixation = self.geometry.nearest_fixation(pan, tilt)
        conf = self.geometry.cell_confidence(det, self.config.target_classes, (pan, tilt))
        return self.step(fixation, conf)

    #: What the agent has learned and done, kept by :meth:`reconfigure` across a new mode.
    LEARNED = ("logit_prior", "logit_post", "neg_efe", "fixation", "target", "decisions",
               "seen", "stamp", "_rng")  # fmt: skip

    def reconfigure(self, config: PlannerConfig) -> None:
        """Decide with ``config`` from the next step on, keeping the belief.

        The model arrays and the backend are rebuilt for it. The same ``mode`` keeps all
        state; a new mode keeps what was learned (:data:`LEARNED`) and starts the rest
        afresh, as a new agent would. Before the first decision the belief is the new
        ``prior_present``.
        """
        fresh = Agent(self.geometry, config, self.fixation)
        same_mode = config.mode == self.config.mode
        keep = [k for k in vars(self) if same_mode or k in self.LEARNED]
        if self.decisions == 0:
            keep = [k for k in keep if k not in ("logit_prior", "logit_post")]
        rebuilt = ("model", "config", "backend")
        kept = {k: getattr(self, k) for k in keep if k not in rebuilt}
        vars(self).update({**vars(fresh), **kept})
