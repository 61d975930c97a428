"""The planner agent: belief over the block grid plus one decision ``step`` per observation."""

from __future__ import annotations

import math

import numpy as np

from saccade_ros.detections import Detections
from saccade_ros.geometry import GridGeometry
from saccade_ros.planning.backends import StepBackend, StepOptions, make_backend
from saccade_ros.planning.control import select_action
from saccade_ros.planning.inference import (
    evidence_llr,
    infer_states,
    predict_position,
    predict_states,
    seen_fraction,
    sigmoid,
    update_position,
)
from saccade_ros.planning.model import (
    LOG_EPS,
    SUBDIVISIONS,
    GenerativeModel,
    PlannerConfig,
    build_model,
)

#: The held target's belief is never more certain than this: a target that is gone is
#: noticed within a few missed frames (plus ``hold_time``), however long it was held.
HELD_MAX = 0.99
HELD_MAX_LOGIT = math.log(HELD_MAX / (1.0 - HELD_MAX))


class Agent:
    """Holds the belief and chooses the next fixation after each accepted observation.

    Between observations the belief is predicted over the elapsed time between their
    capture stamps (B with time: relaxation toward the prior and the random-walk spread);
    a step without a stamp predicts over ``config.horizon``, which is also how far ahead
    the policy evaluation looks.

    In ``hunt`` mode the agent searches (the search preference) until a block's belief
    reaches ``found_threshold``, then holds one found target (chosen by
    ``track_target``). Holding, the preference is on one outcome only, "the held target
    seen through the centre cell", with its own belief :attr:`held_belief` (updated by the
    same sensor model from the detections on or next to the held block, so a target that
    walks into the next block stays the held one); the held target is dropped when that
    belief falls below ``lost_threshold`` and it has not been detected for ``hold_time``,
    and the agent holds another found target or searches again.

    Parameters
    ----------
    geometry : GridGeometry
    config : PlannerConfig, optional
    fixation : int
        Initial fixation (used as the saccade-cost origin until the first observation).

    Attributes
    ----------
    submode : {"search", "track"}
        The preference in force: the mode's own, or hunt's current one.
    held : int or None
        Hunt: the block of the held target; None while searching.
    found_at : array, shape (N,)
        Hunt: when (capture stamp, or decision count without stamps) each block's belief
        last reached ``found_threshold``; NaN where it is below ``lost_threshold`` since.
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
        self.stamp: float | None = None
        self.submode = "track" if self.config.mode == "track" else "search"
        self.held: int | None = None
        self.held_seen = -math.inf  # when the held target was last detected
        self.held_logit = 0.0  # log-odds of held_belief
        self.held_angle: tuple[float, float, float] | None = None  # (stamp, pan, tilt)
        self.held_speed = 0.0  # rad/s, measured from its detections
        # persistent position: where in each block a present target is, (N, R*R)
        self.position = np.full((n, SUBDIVISIONS**2), 1.0 / SUBDIVISIONS**2)
        self.found_at = np.full(n, np.nan)

    @property
    def belief(self) -> np.ndarray:
        """P(target present) per block after the last observation, shape (N,)."""
        return sigmoid(self.logit_post)

    def entropy_bits(self) -> float:
        """Total Bernoulli entropy of the belief (bits)."""
        p = np.clip(self.belief, 1e-300, 1.0)
        q = np.clip(1.0 - self.belief, 1e-300, 1.0)
        return float(-(p * np.log2(p) + q * np.log2(q)).sum())

    def found_blocks(self) -> np.ndarray:
        """Blocks whose belief is at least ``found_threshold`` (every target found), sorted."""
        return np.flatnonzero(self.belief >= self.config.found_threshold)

    def prior_at(self, stamp: float | None) -> np.ndarray:
        """The prior log-odds for an observation captured at ``stamp``: the last posterior
        predicted over the elapsed time (``horizon`` without stamps), D before any."""
        if self.decisions == 0 or stamp is None or self.stamp is None:
            return self.logit_prior
        return predict_states(self.model, self.logit_post, max(float(stamp) - self.stamp, 0.0))

    def step(
        self,
        fixation: int,
        cell_conf: np.ndarray,
        stamp: float | None = None,
        cell_vis: np.ndarray | None = None,
        part_vis: np.ndarray | None = None,
        target_angles: np.ndarray | None = None,
        pose: tuple[float, float] | None = None,
    ) -> int:
        """Update the belief with one observation taken at ``fixation`` and choose the next.

        Parameters
        ----------
        fixation : int
            Block the camera was fixating when the image was captured.
        cell_conf : array, shape (W*H,)
            Target confidence per FOV cell in [0, 1]; a cell above 0 has a detection.
        stamp : float, optional
            Capture time (s): the prior is predicted over the time since the last one.
        cell_vis : array, shape (W*H,), optional
            Visible fraction of each cell's block at the pose of capture (default: the
            fixation's own at its commanded angles).
        part_vis : array, shape (W*H, R*R), optional
            With ``persistent_position``: the same per part of each cell's block (default:
            the fixation's own).
        target_angles : array, shape (M, 2), optional
            ``pan, tilt`` (rad) of this frame's target detections: hunt measures the held
            target's speed from them.
        pose : (float, float), optional
            ``pan, tilt`` (rad) of the capture: with ``fine_pointing`` and persistent
            position, the held target's fixation is evaluated as the view from this pose
            (where the camera stays while it keeps pointing at the target), not from the
            block's centre.

        Returns
        -------
        target : int
            The next fixation (block id).
        """
        fixation = int(fixation)
        g = self.geometry
        if not 0 <= fixation < g.num_blocks:
            raise ValueError(f"fixation must be in [0, {g.num_blocks}), got {fixation}")
        cell_conf = np.asarray(cell_conf, np.float64).reshape(-1)
        if cell_conf.shape != (g.num_cells,):
            raise ValueError(f"cell_conf must have shape ({g.num_cells},), got {cell_conf.shape}")
        if not np.all(np.isfinite(cell_conf)):
            raise ValueError("cell_conf contains non-finite values")
        if cell_vis is not None:
            cell_vis = np.asarray(cell_vis, np.float64).reshape(-1)
            if cell_vis.shape != (g.num_cells,) or not np.all(np.isfinite(cell_vis)):
                raise ValueError(f"cell_vis must be finite with shape ({g.num_cells},)")
        if stamp is not None and not math.isfinite(stamp):
            raise ValueError(f"stamp must be finite, got {stamp}")
        prior = self.prior_at(stamp)
        dt = None if stamp is None or self.stamp is None else float(stamp) - self.stamp
        ev_weight = 1.0 if self.decisions == 0 else self.model.evidence_weight(dt)
        m, cfg = self.model, self.config
        f_look = m.cell_vis[fixation] if cell_vis is None else cell_vis
        ev_vis = cell_vis
        remember = m.part_vis is not None
        if remember:
            if self.decisions:
                elapsed = cfg.horizon if dt is None else max(dt, 0.0)
                self.position = predict_position(m, self.logit_post, prior, self.position, elapsed)
            parts = m.part_vis[fixation] if part_vis is None else np.asarray(part_vis)
            blocks = m.fov[fixation]
            on_grid = blocks < g.num_blocks
            seen = seen_fraction(self.position[np.minimum(blocks, g.num_blocks - 1)], parts)
            ev_vis = np.where(on_grid, seen, 0.0)
            f_look = parts.mean(axis=1)
        utility, fixation_utility = None, None
        if cfg.mode == "hunt":
            post = infer_states(m, prior, fixation, cell_conf, ev_vis, ev_weight)
            self._update_hunt(post, fixation, cell_conf, f_look, ev_weight, stamp)
            self._update_held_motion(target_angles, stamp)
            utility, fixation_utility = self.hunt_utility()
        plan_vis = None
        if remember:
            rows = blocks[on_grid]
            self.position[rows] = update_position(
                m, self.position[rows], parts[on_grid], cell_conf[on_grid], ev_weight
            )
            plan_vis = self.plan_visibility(pose)
        options = StepOptions(ev_vis, utility, fixation_utility, ev_weight, plan_vis)
        post, pred, neg_efe = self.backend.step(prior, fixation, cell_conf, options)
        self.logit_post, self.logit_prior, self.neg_efe = post, pred, neg_efe
        self.fixation = fixation
        self.seen |= self.model.visible[fixation]
        if stamp is not None:
            self.stamp = float(stamp)
        self.target = select_action(neg_efe, self.config, self._rng)
        self.decisions += 1
        return self.target

    def plan_visibility(self, pose: tuple[float, float] | None = None) -> np.ndarray | None:
        """With persistent position, the share of each block's target probability that
        each cell of each fixation would see next (:func:`seen_fraction` of the parts each
        cell shows at the fixation's angles), shape (P, W*H): the policy evaluation's
        ``f``; None without it.

        Holding a target with ``fine_pointing``, the camera keeps pointing at the target
        rather than at its block's centre, so the held fixation's row is the view from
        ``pose`` (the last capture): staying promises only what that view has not seen."""
        m, g, cfg = self.model, self.geometry, self.config
        if m.part_vis is None:
            return None
        position = self.position[np.minimum(m.fov, g.num_blocks - 1)]
        s = seen_fraction(position, m.part_vis)
        held = self.held
        if pose is not None and held is not None and cfg.fine_pointing:
            parts = g.subcell_visibility(pose[0], pose[1], cfg.edge_margin, held, SUBDIVISIONS)
            s[held] = seen_fraction(position[held], parts)
        return np.where(m.fov < g.num_blocks, s, 0.0)

    @property
    def held_belief(self) -> float:
        """Hunt: P(the held target is still where it was tracked); 0 while searching."""
        return 0.0 if self.held is None else float(sigmoid(np.array(self.held_logit)))

    def hunt_utility(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Hunt's preference now: ``(cell_utility (W*H,), fixation_utility (P,) or None)``.

        Searching, the search C on every cell. Holding a target, C is on one outcome only,
        "the held target seen through the centre cell", whose probability at fixation u is
        ``[u = held] f hit r`` (``r`` = :attr:`held_belief`, ``f`` the centre cell's visible
        fraction): ``fixation_utility[held] = track_preference * f * hit * r``.
        """
        m = self.model
        if self.held is None:
            return m.utility_search, None
        util = np.zeros(self.geometry.num_blocks)
        f = m.cell_vis[self.held, self.geometry.centre_cell]
        util[self.held] = self.config.track_preference * f * self.config.hit_rate
        if self.config.hold_speed > 0.0:
            util *= 1.0 + self.held_speed / self.config.hold_speed
        return np.zeros(self.geometry.num_cells), util * self.held_belief

    def _update_held_motion(self, angles: np.ndarray | None, stamp: float | None) -> None:
        """The held target's angular speed from its detections in successive frames (the
        detection on its block nearest where it was), smoothed; 0 without angles."""
        if self.held is None:
            self.held_angle, self.held_speed = None, 0.0
            return
        if angles is None or stamp is None or not len(angles):
            return
        angles = np.asarray(angles, np.float64).reshape(-1, 2)
        mine = angles[self.geometry.blocks_of_angles(angles) == self.held]
        if not len(mine):
            return
        if self.held_angle is not None:
            t0, p0, l0 = self.held_angle
            pick = mine[np.argmin(np.hypot(mine[:, 0] - p0, mine[:, 1] - l0))]
            dt = float(stamp) - t0
            if 0.05 <= dt <= 2.0:
                v = math.hypot(pick[0] - p0, pick[1] - l0) / dt
                self.held_speed = 0.7 * self.held_speed + 0.3 * v
            elif dt > 2.0:
                self.held_speed = 0.0
            if dt < 0.05:
                return
        else:
            pick = mine[0]
        self.held_angle = (float(stamp), float(pick[0]), float(pick[1]))

    def _update_hunt(
        self,
        post: np.ndarray,
        fixation: int,
        cell_conf: np.ndarray,
        cell_vis: np.ndarray,
        weight: float,
        stamp: float | None,
    ) -> None:
        """Hunt's rule on the posterior log-odds ``post`` (N,): keep, move, drop or choose
        the held target, update its belief, and set ``submode``."""
        cfg, m = self.config, self.model
        q = sigmoid(post)
        now = float(self.decisions if stamp is None else stamp)
        found = q >= cfg.found_threshold
        self.found_at[found & np.isnan(self.found_at)] = now
        self.found_at[q < cfg.lost_threshold] = np.nan
        blocks = m.fov[fixation]
        on_grid = blocks < self.geometry.num_blocks
        held = self.held
        if held is not None:
            # the held target's own belief: its detection on its block or next to it (a
            # target that walked on is still the held one), else a miss where it is in view
            near = on_grid & (cell_conf > 0.0)
            near[on_grid] &= m.distance[held, blocks[on_grid]] < 1.5
            if near.any():
                cells = np.flatnonzero(near)
                cell = cells[np.argmax(cell_conf[cells] + (blocks[cells] == held))]
                held, self.held_seen = int(blocks[cell]), now
                c = float(cell_conf[cell])
            else:
                cell, c = int(m.cell_of[fixation, held]), 0.0
            if cell < self.geometry.num_cells:
                none, obj = evidence_llr(m, np.array(float(cell_vis[cell])))
                self.held_logit += weight * float((1.0 - c) * none + c * obj)
            self.held_logit = float(np.clip(self.held_logit, LOG_EPS, HELD_MAX_LOGIT))
            lost = self.held_belief < cfg.lost_threshold
            if lost and now - self.held_seen >= cfg.hold_time:
                held = None
        if held is None:
            candidates = np.flatnonzero(found)
            if candidates.size:
                held, self.held_seen = self._choose(candidates, q, fixation), now
                self.held_logit = float(min(post[held], HELD_MAX_LOGIT))
        self.held = held
        self.submode = "search" if held is None else "track"

    def _choose(self, candidates: np.ndarray, q: np.ndarray, fixation: int) -> int:
        """The found block to hold (``track_target``); ties go to the nearest, then the
        lowest id."""
        dist = self.model.distance[fixation, candidates]
        rule = self.config.track_target
        if rule == "first":
            keys = (dist, self.found_at[candidates])
        elif rule == "nearest":
            keys = (-q[candidates], dist)
        else:  # most_confident
            keys = (dist, -np.round(q[candidates], 6))
        return int(candidates[np.lexsort(keys)[0]])

    def observe(self, fixation: int, det: Detections, stamp: float | None = None) -> int:
        """``step`` with the cell confidences of the target classes in ``det``, for an image
        captured exactly at ``fixation``'s commanded angles."""
        conf = self.geometry.cell_confidence(det, self.config.target_classes)
        return self.step(fixation, conf, stamp)

    def observe_at(
        self, pan: float, tilt: float, det: Detections, stamp: float | None = None
    ) -> int:
        """``step`` for an image captured at pose ``(pan, tilt)`` (rad) and ``stamp``: the
        evidence is for the nearest fixation, each box counts for the block its centre falls
        in at that pose, each block weighted by its visible fraction at that pose."""
        g, cfg = self.geometry, self.config
        fixation = g.nearest_fixation(pan, tilt)
        conf = g.cell_confidence(det, cfg.target_classes, (pan, tilt))
        angles = None
        if len(det):
            mine = np.isin(det.class_id, np.asarray(cfg.target_classes)) & det.valid_mask()
            angles = g.angles_of_points(det.centres()[mine], pan, tilt)
        vis = parts = None
        if cfg.partial_visibility:
            r = SUBDIVISIONS if self.model.part_vis is not None else 1
            parts = g.subcell_visibility(pan, tilt, cfg.edge_margin, fixation, r)
            vis = parts.mean(axis=1)
            if r == 1:
                parts = None
        return self.step(fixation, conf, stamp, vis, parts, angles, (pan, tilt))

    #: What the agent has learned and done, kept by :meth:`reconfigure` across a new mode.
    LEARNED = ("logit_prior", "logit_post", "neg_efe", "fixation", "target", "decisions",
               "seen", "stamp", "_rng", "position")  # fmt: skip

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
