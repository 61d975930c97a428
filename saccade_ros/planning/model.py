"""The planner's generative model (A, B, C, D) for the pan/tilt block grid, and its config."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from saccade_ros.geometry import GridGeometry

#: pymdp clips every probability at float64 eps before taking logs (even in float32).
EPS = float(np.finfo(np.float64).eps)
LOG_EPS = math.log(EPS)

#: Persistent position: each block is split into this many parts along each axis to track
#: where in the block a target is (which parts looks have shown).
SUBDIVISIONS = 4

#: Observation outcomes of one block modality.
OBS_NONE, OBS_OBJECT, OBS_NOT_VISIBLE, OBS_OBJECT_CENTRE = 0, 1, 2, 3

MODES = ("search", "track", "hunt")
TRACK_TARGETS = ("first", "nearest", "most_confident")
BACKENDS = ("numpy", "jax", "onnx")
ACTION_SELECTION = ("deterministic", "stochastic")


@dataclass(frozen=True)
class PlannerConfig:
    """Static settings of the planner (the arrays live in :class:`GenerativeModel`).

    Attributes
    ----------
    mode : {"search", "track", "hunt"}
        ``search``: preference for seeing the target in any FOV cell; ``track``: only in
        the centre cell (both the paper's). ``hunt``: search until a block's belief
        reaches ``found_threshold``, then track that target (its block's modality only,
        chosen by ``track_target``), back to search when it is lost (below
        ``lost_threshold`` with no detection near it).
    preference : float
        C: log-preference (nats) for observing "object" in a preferred cell. Track mode
        holds a found target while ``preference * (1 - prior_present) > W*H*ln 2`` (the
        largest information gain of a fixation); the default 24 covers FOVs of up to 17
        cells at prior 0.5.
    track_preference : float
        Hunt: C (nats) on the held target's block seen through the centre cell while
        tracking. Below the information gain of a view never seen (but above that of a
        view seen a while ago) the agent glances once at unexplored space and comes back;
        far above it (24), it holds the target and never looks away.
    prior_present : float
        D: prior P(target present) of every block (0.5 = pymdp's uniform default), and the
        level unseen blocks relax toward.
    hit_rate, false_alarm_rate : float
        Sensor model: P(detector reports the target | present, fully visible) and
        P(... | absent). The paper's deterministic A is 1 and 0; with 1 and 0 pymdp's eps
        clipping makes any soft detection c near-certain evidence (log-odds change
        (2c-1)*36) and one miss near-certain absence.
    decay : float
        Belief decay per decision in [0, 1): B relaxes every block toward
        ``prior_present`` by this fraction (0 = static world, the paper). Prefer
        ``relax_time``, which is per elapsed time.
    relax_time : float
        s (>= 0): B relaxes every block toward ``prior_present`` with this time constant,
        ``lambda(dt) = 1 - exp(-dt / relax_time)`` per elapsed ``dt``; 0 = never (the
        paper). Unseen blocks regain information gain, so the camera keeps looking.
    target_speed, target_speed_tilt : float
        rad/s (>= 0): the random-walk motion model of B. A target moving at this speed
        leaves a block of width ``b`` at rate ``speed / b``, half to each neighbour along
        pan (along tilt with ``target_speed_tilt``); belief spreads as
        ``expm(G * dt)`` per elapsed ``dt``. 0 = static targets (the paper).
    evidence_time : float
        s (>= 0): consecutive frames of a still scene are not independent looks; a frame
        captured ``dt`` after the previous accepted one counts with weight
        ``min(1, dt / evidence_time)`` (its log-likelihood tempered). 0 = every frame a full
        look (the paper). Keeps one missed frame from flipping a decision.
    horizon : float
        s (> 0): the elapsed time the policy evaluation predicts over (one decision ahead),
        and the ``dt`` of a step without a capture stamp.
    partial_visibility : bool
        Weight each block's observation by the fraction of it inside the image where a
        target can be detected (``edge_margin`` in from the border) at the pose of
        capture: ``hit = f * hit_rate``, ``fa = f * false_alarm_rate``. False = every
        block in the FOV table is fully visible (the paper).
    edge_margin : float
        Fraction of the image width/height at each border in [0, 0.5) where a target is
        cut off and usually missed (only with ``partial_visibility``).
    persistent_position : bool
        With ``partial_visibility``: a target keeps its place inside its block (tracked on
        ``SUBDIVISIONS`` x ``SUBDIVISIONS`` parts of it), so looks that show the same part
        of a block again only test the detector's misses there; a block seen only at the
        image border keeps the probability that the target is in the part never shown,
        until a view shows it. False = every look independent (pymdp's A with ``f``).
    found_threshold, lost_threshold : float
        Hunt: a block whose P(present) reaches ``found_threshold`` is a found target; the
        held target is lost when its block drops below ``lost_threshold`` and it has not
        been detected (on its block or next to it) for ``hold_time``.
    hold_speed : float
        rad/s (>= 0): hunt holds a target that moves at this angular speed (measured from
        its detections) twice as strongly, three times at twice the speed: a moving target
        would be lost during a glance elsewhere. 0 = the same for every target.
    hold_time : float
        s (>= 0): hunt keeps a held target this long after its last detection even when
        its block's belief is low (one missed frame, a target that moved while the camera
        re-pointed); 0 = lost on the belief alone.
    track_target : {"first", "nearest", "most_confident"}
        Hunt: which found target to hold when one is (re)acquired: the one found first,
        the one nearest the current fixation, or the one with the highest belief. The held
        one is kept until it is lost; the others stay in the belief.
    fine_pointing : bool
        While tracking, point at the target's detection (sub-block, from the box centre and
        the pose at capture) instead of the chosen block's centre
        (:class:`~saccade_ros.planning.pointing.Pointer`); False = the block (the paper).
    pointing_deadband : float
        Fraction of the image (pan: of hfov, tilt: of vfov) in [0, 0.5) the target may
        drift from the commanded point before the camera is re-pointed; a re-point centres
        it again (hysteresis: the trigger is the band, the goal zero).
    pointing_lead_time : float
        s (>= 0): point where the target will be this much later, from its velocity over
        its last detections (0 = where it was seen).
    saccade_cost : float
        Nats subtracted from a fixation's negative EFE per block of saccade length
        (Euclidean in (k, l)); 0 = the paper.
    target_classes : tuple of int
        Detector class ids that count as the target (COCO 0 = person). Several ids: a
        detection of any of them is evidence for "target present".
    action_selection : {"deterministic", "stochastic"}
        Argmax of negative EFE (ties to the lowest block id) or a sample from
        ``softmax(gamma * neg_efe)``.
    gamma : float
        Policy precision for stochastic selection.
    seed : int
        Seed of the sampler for stochastic selection.
    tie_tolerance : float
        Negative EFE values within this of the maximum count as tied (absorbs rounding,
        e.g. float32 references that drop eps-sized information gains).
    backend : {"numpy", "jax", "onnx"}
        Implementation of one planning step; all agree to 1e-5.

    The defaults are the paper's model; the shipped profiles set the job's (``hunt``,
    docs/planner.md).
    """

    mode: str = "search"
    preference: float = 24.0
    track_preference: float = 24.0
    prior_present: float = 0.5
    hit_rate: float = 1.0
    false_alarm_rate: float = 0.0
    decay: float = 0.0
    relax_time: float = 0.0
    target_speed: float = 0.0
    target_speed_tilt: float = 0.0
    evidence_time: float = 0.0
    horizon: float = 0.1
    partial_visibility: bool = False
    edge_margin: float = 0.0
    persistent_position: bool = False
    found_threshold: float = 0.9
    lost_threshold: float = 0.5
    hold_time: float = 0.0
    hold_speed: float = 0.0
    track_target: str = "first"
    fine_pointing: bool = False
    pointing_deadband: float = 0.08
    pointing_lead_time: float = 0.0
    saccade_cost: float = 0.0
    target_classes: tuple[int, ...] = field(default=(0,))
    action_selection: str = "deterministic"
    gamma: float = 16.0
    seed: int = 0
    tie_tolerance: float = 1e-6
    backend: str = "numpy"

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.action_selection not in ACTION_SELECTION:
            raise ValueError(
                f"action_selection must be one of {ACTION_SELECTION}, got {self.action_selection!r}"
            )
        for name in ("preference", "track_preference", "gamma", "saccade_cost", "tie_tolerance"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v}")
        for name in ("saccade_cost", "tie_tolerance"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.gamma <= 0:
            raise ValueError(f"gamma must be > 0, got {self.gamma}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        for name in ("prior_present", "hit_rate", "false_alarm_rate"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"{name} must be in [0, 1], got {v}")
        if not 0.0 < self.prior_present < 1.0:
            raise ValueError(f"prior_present must be in (0, 1), got {self.prior_present}")
        if not self.hit_rate > self.false_alarm_rate:
            raise ValueError(
                f"hit_rate ({self.hit_rate}) must exceed false_alarm_rate "
                f"({self.false_alarm_rate}), otherwise a detection is no evidence"
            )
        if not (math.isfinite(self.decay) and 0.0 <= self.decay < 1.0):
            raise ValueError(f"decay must be in [0, 1), got {self.decay}")
        for name in (
            "relax_time",
            "target_speed",
            "target_speed_tilt",
            "evidence_time",
            "hold_speed",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v}")
        if not (math.isfinite(self.horizon) and self.horizon > 0.0):
            raise ValueError(f"horizon must be finite and > 0, got {self.horizon}")
        if not (math.isfinite(self.edge_margin) and 0.0 <= self.edge_margin < 0.5):
            raise ValueError(f"edge_margin must be in [0, 0.5), got {self.edge_margin}")
        if not (math.isfinite(self.hold_time) and self.hold_time >= 0.0):
            raise ValueError(f"hold_time must be finite and >= 0, got {self.hold_time}")
        if not 0.0 < self.lost_threshold <= self.found_threshold < 1.0:
            raise ValueError(
                "need 0 < lost_threshold <= found_threshold < 1, got "
                f"{self.lost_threshold} and {self.found_threshold}"
            )
        if self.track_target not in TRACK_TARGETS:
            raise ValueError(
                f"track_target must be one of {TRACK_TARGETS}, got {self.track_target!r}"
            )
        object.__setattr__(self, "partial_visibility", bool(self.partial_visibility))
        object.__setattr__(self, "fine_pointing", bool(self.fine_pointing))
        object.__setattr__(self, "persistent_position", bool(self.persistent_position))
        if not (math.isfinite(self.pointing_deadband) and 0.0 <= self.pointing_deadband < 0.5):
            raise ValueError(f"pointing_deadband must be in [0, 0.5), got {self.pointing_deadband}")
        if not (math.isfinite(self.pointing_lead_time) and self.pointing_lead_time >= 0.0):
            raise ValueError(
                f"pointing_lead_time must be finite and >= 0, got {self.pointing_lead_time}"
            )
        classes = tuple(int(c) for c in self.target_classes)
        if not classes or any(c < 0 for c in classes):
            raise ValueError(
                f"target_classes must be non-empty ids >= 0, got {self.target_classes}"
            )
        object.__setattr__(self, "target_classes", classes)


def _xlogx(p: float) -> float:
    return 0.0 if p == 0.0 else p * math.log(max(p, EPS))


def random_walk_generator(n: int, rate: float) -> np.ndarray:
    """Generator of a random walk on ``n`` blocks in a row: rate ``rate`` (1/s) to each
    neighbour, reflecting at the ends (a target does not leave the range).

    Returns
    -------
    G : array, shape (n, n), symmetric, rows summing to 0
    """
    G = np.zeros((n, n))
    i = np.arange(n - 1)
    G[i, i + 1] = G[i + 1, i] = rate
    G[np.arange(n), np.arange(n)] = -G.sum(axis=1)
    return G


@dataclass(frozen=True)
class Spread:
    """The random-walk motion model along one grid axis: ``M(dt) = expm(G dt)``.

    ``G`` is symmetric, so ``M(dt) = V diag(exp(mu dt)) V^T`` is symmetric and doubly
    stochastic for every ``dt``, and ``M(a) M(b) = M(a + b)``: the prediction over a time
    does not depend on how many decisions it is split into.

    Attributes
    ----------
    vectors : array, shape (n, n)
    rates : array, shape (n,)
        Eigenvectors and eigenvalues (<= 0) of ``G``.
    """

    vectors: np.ndarray
    rates: np.ndarray

    @classmethod
    def of(cls, n: int, rate: float) -> Spread:
        """The axis of ``n`` blocks with rate ``rate`` (1/s) to each neighbour."""
        mu, v = np.linalg.eigh(random_walk_generator(n, rate))
        return cls(v, np.minimum(mu, 0.0))

    def matrix(self, dt: float) -> np.ndarray:
        """``M(dt)``, shape (n, n): ``M[i, j]`` = P(in block i after dt | in block j)."""
        m = (self.vectors * np.exp(self.rates * float(dt))) @ self.vectors.T
        return np.clip(m, 0.0, 1.0)


@dataclass(frozen=True)
class GenerativeModel:
    """Arrays of the factorised model, precomputed for the closed-form updates.

    Factor 0 is the fixation (proprioception, K*L states, observed); factor 1+i is block i
    (0 absent, 1 present). Modality i depends on [fixation, block i]; an extra identity
    modality observes the fixation.

    Attributes
    ----------
    geometry : GridGeometry
    config : PlannerConfig
    fov : array, shape (P, W*H), int64
        Block seen by each cell of each fixation; ``N`` (= K*L, a padding slot) off grid.
    cell_of : array, shape (P, N + 1), int64
        FOV cell through which fixation p sees block i; ``W*H`` (padding) if not visible.
    visible : array, shape (P, N), bool
    cell_vis : array, shape (P, W*H), float64
        Visible fraction of each cell's block at each fixation's commanded angles (1 on
        the grid without ``partial_visibility``; 0 off the grid): the ``f`` of A.
    part_vis : array, shape (P, W*H, R*R), float64, or None
        With ``persistent_position``: the same per part of the block (R = SUBDIVISIONS).
    cell_utility : array, shape (W*H,), float64
        C on "object" per FOV cell for the mode (all cells in search and hunt, the centre
        cell in track).
    utility_search, utility_track : array, shape (W*H,), float64
        C per cell of the search and of the track preference (hunt switches between them).
    distance : array, shape (P, P), float64
        Saccade length in blocks between fixations.
    llr_none, llr_object : float
        Log-likelihood ratio log A[o, present] - log A[o, absent] (eps-clipped) of the
        outcomes "none" and "object" for a fully visible block.
    entropy_absent, entropy_present : float
        Entropy (nats) of A's outcome distribution given the block state (fully visible).
    spread_pan, spread_tilt : Spread or None
        The motion model along pan / tilt; None when its speed is 0.
    """

    geometry: GridGeometry
    config: PlannerConfig
    fov: np.ndarray
    cell_of: np.ndarray
    visible: np.ndarray
    cell_vis: np.ndarray
    cell_utility: np.ndarray
    utility_search: np.ndarray
    utility_track: np.ndarray
    distance: np.ndarray
    llr_none: float
    llr_object: float
    entropy_absent: float
    entropy_present: float
    spread_pan: Spread | None = None
    spread_tilt: Spread | None = None
    part_vis: np.ndarray | None = None

    @property
    def num_blocks(self) -> int:
        """N = K * L (also the number of fixations P)."""
        return self.geometry.num_blocks

    @property
    def prior_logit(self) -> float:
        """log-odds of ``prior_present`` as pymdp sees it (eps-clipped logs)."""
        q0 = self.config.prior_present
        return math.log(max(q0, EPS)) - math.log(max(1.0 - q0, EPS))

    @property
    def spreads(self) -> bool:
        """Whether B moves belief between blocks (a target speed is set)."""
        return self.spread_pan is not None or self.spread_tilt is not None

    def relax_fraction(self, dt: float) -> float:
        """``lambda``: the fraction by which B relaxes a block toward the prior over ``dt``
        s, ``1 - (1 - decay) * exp(-dt / relax_time)`` (``decay`` is per step)."""
        cfg = self.config
        keep = 1.0 - cfg.decay
        if cfg.relax_time > 0.0:
            keep *= math.exp(-max(float(dt), 0.0) / cfg.relax_time)
        return 1.0 - keep

    def evidence_weight(self, dt: float | None) -> float:
        """The weight of a frame captured ``dt`` s after the previous accepted one
        (``horizon`` when unknown): ``min(1, dt / evidence_time)``, 1 without it."""
        t = self.config.evidence_time
        if t <= 0.0:
            return 1.0
        dt = self.config.horizon if dt is None else max(float(dt), 0.0)
        return min(1.0, dt / t)

    def spread_matrices(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(M_tilt (L, L), M_pan (K, K))`` over ``dt`` s (identities at speed 0); the
        block transition is ``kron(M_tilt, M_pan)`` (block id ``l*K + k``)."""
        g = self.geometry
        m_tilt = np.eye(g.L) if self.spread_tilt is None else self.spread_tilt.matrix(dt)
        m_pan = np.eye(g.K) if self.spread_pan is None else self.spread_pan.matrix(dt)
        return m_tilt, m_pan

    def spread_matrix(self, dt: float) -> np.ndarray:
        """The block transition ``M(dt)`` as one matrix, shape (N, N): ``M[i, j]`` =
        P(target in block i after ``dt`` | in block j)."""
        m_tilt, m_pan = self.spread_matrices(dt)
        return np.kron(m_tilt, m_pan)


def _search_track_utility(g: GridGeometry, preference: float) -> tuple[np.ndarray, np.ndarray]:
    search = np.full(g.num_cells, preference, dtype=np.float64)
    track = np.zeros(g.num_cells, dtype=np.float64)
    track[g.centre_cell] = preference
    return search, track


def build_model(geometry: GridGeometry, config: PlannerConfig | None = None) -> GenerativeModel:
    """Precompute the model arrays for ``geometry`` and ``config``."""
    config = PlannerConfig() if config is None else config
    g = geometry
    n, c = g.num_blocks, g.num_cells
    fov_raw = g.fov_blocks()
    fov = np.where(fov_raw >= 0, fov_raw, n)
    cell_of = np.full((n, n + 1), c, dtype=np.int64)
    rows = np.repeat(np.arange(n), c)
    cells = np.tile(np.arange(c), n)
    cell_of[rows, fov.reshape(-1)] = cells
    cell_of[:, n] = c
    visible = cell_of[:, :n] < c
    if config.partial_visibility:
        cell_vis = g.nominal_visibility(config.edge_margin)
    else:
        cell_vis = (fov_raw >= 0).astype(np.float64)
    search, track = _search_track_utility(g, config.preference)
    cell_utility = track if config.mode == "track" else search
    if config.mode == "hunt":
        track = track * (config.track_preference / max(config.preference, EPS))
        if config.preference == 0.0:
            track[g.centre_cell] = config.track_preference
    k, row = g.block_kl(np.arange(n))
    distance = np.hypot(k[:, None] - k[None, :], row[:, None] - row[None, :]).astype(np.float64)
    hit, fa = config.hit_rate, config.false_alarm_rate

    def log(p: float) -> float:
        return math.log(max(p, EPS))

    def spread(n_axis: int, speed: float, block: float) -> Spread | None:
        # a target at ``speed`` crosses a block of width ``block`` in block / speed s:
        # it leaves at rate speed / block, half of it to each neighbour
        return None if speed <= 0.0 else Spread.of(n_axis, 0.5 * speed / block)

    return GenerativeModel(
        geometry=g,
        config=config,
        fov=fov,
        cell_of=cell_of,
        visible=visible,
        cell_vis=cell_vis,
        cell_utility=cell_utility,
        utility_search=search,
        utility_track=track,
        distance=distance,
        llr_none=log(1.0 - hit) - log(1.0 - fa),
        llr_object=log(hit) - log(fa),
        entropy_absent=-(_xlogx(1.0 - fa) + _xlogx(fa)),
        entropy_present=-(_xlogx(1.0 - hit) + _xlogx(hit)),
        spread_pan=spread(g.K, config.target_speed, g.block_pan),
        spread_tilt=spread(g.L, config.target_speed_tilt, g.block_tilt),
        part_vis=(
            g.nominal_visibility(config.edge_margin, SUBDIVISIONS)
            if config.partial_visibility and config.persistent_position
            else None
        ),
    )


# --- the same model as pymdp-layout arrays (for the reference tests and export) -----------
def num_outcomes(config: PlannerConfig) -> int:
    """3 outcomes per block modality in search mode; track and hunt add 3 = "object, centre
    cell"."""
    return 3 if config.mode == "search" else 4


def build_A(model: GenerativeModel) -> list[np.ndarray]:
    """Likelihoods in pymdp layout: ``A[i]`` shape (num_outcomes, P, 2) for block i, then the
    identity ``A[N]`` shape (P, P) for the fixation modality.

    Where fixation p sees block i through a cell with visible fraction ``f`` (``cell_vis``,
    1 without partial visibility), ``A[i][:, p, absent] = [1 - f fa, f fa, 0]`` and
    ``A[i][:, p, present] = [1 - f hit, f hit, 0]``; not in view, ``[0, 0, 1]``.

    In track and hunt mode the "object" outcome of the block under the centre cell is
    reported as outcome 3, so that C can prefer the centre cell while every modality stays
    ``[fixation, block]``; the split is a deterministic function of the fixation, so it
    changes neither the posterior nor the information gain.
    """
    cfg, g = model.config, model.geometry
    n, no = model.num_blocks, num_outcomes(cfg)
    A = []
    for i in range(n):
        a = np.zeros((no, n, 2))
        vis = model.visible[:, i]
        f = np.where(
            vis, model.cell_vis[np.arange(n), np.minimum(model.cell_of[:, i], g.num_cells - 1)], 0.0
        )
        hit, fa = f * cfg.hit_rate, f * cfg.false_alarm_rate
        a[OBS_NOT_VISIBLE, ~vis, :] = 1.0
        a[OBS_NONE, vis, 0] = 1.0 - fa[vis]
        a[OBS_NONE, vis, 1] = 1.0 - hit[vis]
        a[OBS_OBJECT, vis, 0] = fa[vis]
        a[OBS_OBJECT, vis, 1] = hit[vis]
        if no == 4:
            centre = model.cell_of[:, i] == g.centre_cell
            a[OBS_OBJECT_CENTRE, centre, :] = a[OBS_OBJECT, centre, :]
            a[OBS_OBJECT, centre, :] = 0.0
        A.append(a)
    A.append(np.eye(n))
    return A


def build_B(model: GenerativeModel, dt: float | None = None) -> list[np.ndarray]:
    """Transitions over ``dt`` s (default ``horizon``): ``B[0]`` shape (P, P, P) moves the
    fixation to the action; the block factors relax toward the prior by
    ``lambda = relax_fraction(dt)`` and, with a target speed, spread by ``M = M(dt)``.

    Without spreading ``B[1+i]`` has shape (2, 2, 1): ``(1 - lambda) I + lambda [1-q0, q0]^T
    1^T``. With spreading every block's next state depends on every block
    (:func:`B_dependencies`): ``B[1+i]`` has shape (2, 2, ..., 2, 1) with N state axes and
    ``P(s_i' = 1 | s) = (1 - lambda) sum_j M[i, j] s_j + lambda q0``, linear in the
    indicators, so pymdp's marginal propagation ``factor_dot(B, q)`` gives exactly
    ``(1 - lambda) M q + lambda q0`` (2^N entries per factor: small grids only).
    """
    n, q0 = model.num_blocks, model.config.prior_present
    lam = model.relax_fraction(model.config.horizon if dt is None else dt)
    b0 = np.zeros((n, n, n))
    b0[np.arange(n), :, np.arange(n)] = 1.0
    if not model.spreads:
        prior = np.array([1.0 - q0, q0])
        bi = ((1.0 - lam) * np.eye(2) + lam * prior[:, None])[:, :, None]
        return [b0] + [bi.copy() for _ in range(n)]
    if n > 12:
        raise ValueError(f"the spreading B as pymdp arrays needs 2^N entries; N = {n} > 12")
    m = model.spread_matrix(model.config.horizon if dt is None else dt)
    states = np.array(np.meshgrid(*[[0, 1]] * n, indexing="ij")).reshape(n, -1).T  # (2^N, N)
    out = [b0]
    for i in range(n):
        p1 = (1.0 - lam) * states @ m[i] + lam * q0
        bi = np.stack([1.0 - p1, p1]).reshape((2,) + (2,) * n + (1,))
        out.append(bi)
    return out


def B_dependencies(model: GenerativeModel) -> list[list[int]] | None:
    """pymdp ``B_dependencies``: None (each factor on itself) without spreading; with it,
    the fixation on itself and every block on all blocks (factors 1..N)."""
    if not model.spreads:
        return None
    n = model.num_blocks
    return [[0]] + [list(range(1, n + 1)) for _ in range(n)]


def build_C(
    model: GenerativeModel, submode: str | None = None, held: int | None = None
) -> list[np.ndarray]:
    """Preferences over outcomes per modality (zeros for the fixation modality).

    ``submode`` (hunt: ``search`` or ``track``; default the mode's own) picks the
    preference; in hunt's track, only the held block's modality prefers the centre.
    """
    cfg, n = model.config, model.num_blocks
    submode = submode or ("track" if cfg.mode == "track" else "search")
    c = np.zeros(num_outcomes(cfg))
    if submode == "search":
        c[OBS_OBJECT] = cfg.preference
        if c.shape[0] == 4:
            c[OBS_OBJECT_CENTRE] = cfg.preference
    else:
        c[OBS_OBJECT_CENTRE] = cfg.track_preference if cfg.mode == "hunt" else cfg.preference
    out = [c.copy() for _ in range(n)]
    if cfg.mode == "hunt" and submode == "track":
        out = [c.copy() if i == held else np.zeros_like(c) for i in range(n)]
    return [*out, np.zeros(n)]


def build_D(model: GenerativeModel, fixation: int = 0) -> list[np.ndarray]:
    """Initial state: the fixation (one-hot) and ``prior_present`` for every block."""
    n, q0 = model.num_blocks, model.config.prior_present
    d0 = np.zeros(n)
    d0[int(fixation)] = 1.0
    return [d0] + [np.array([1.0 - q0, q0]) for _ in range(n)]


def A_dependencies(model: GenerativeModel) -> list[list[int]]:
    """Modality i depends on [fixation, block i]; the last modality on the fixation."""
    n = model.num_blocks
    return [[0, 1 + i] for i in range(n)] + [[0]]


def block_observations(model: GenerativeModel, fixation: int, cell_conf: np.ndarray) -> np.ndarray:
    """Categorical observation of every block modality from per-cell confidences.

    Visible block under a cell with confidence c: ``[1-c, c, 0]`` (in track mode the
    centre cell's c goes to outcome 3); not visible: ``[0, 0, 1]``.

    Returns
    -------
    obs : array, shape (N, num_outcomes)
    """
    n = model.num_blocks
    conf = np.append(np.clip(np.asarray(cell_conf, np.float64), 0.0, 1.0), 0.0)
    cells = model.cell_of[int(fixation), :n]
    c = conf[cells]
    vis = model.visible[int(fixation)]
    obs = np.zeros((n, num_outcomes(model.config)))
    obs[:, OBS_NONE] = np.where(vis, 1.0 - c, 0.0)
    obj = np.where(vis, c, 0.0)
    if obs.shape[1] == 4:
        centre = cells == model.geometry.centre_cell
        obs[:, OBS_OBJECT_CENTRE] = np.where(centre, obj, 0.0)
        obj = np.where(centre, 0.0, obj)
    obs[:, OBS_OBJECT] = obj
    obs[:, OBS_NOT_VISIBLE] = np.where(vis, 0.0, 1.0)
    return obs
