"""The planner's generative model (A, B, C, D) for the pan/tilt block grid, and its config."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from saccade_ros.geometry import GridGeometry

#: pymdp clips every probability at float64 eps before taking logs (even in float32).
EPS = float(np.finfo(np.float64).eps)
LOG_EPS = math.log(EPS)

#: Observation outcomes of one block modality.
OBS_NONE, OBS_OBJECT, OBS_NOT_VISIBLE, OBS_OBJECT_CENTRE = 0, 1, 2, 3

MODES = ("search", "track")
BACKENDS = ("numpy", "jax", "onnx")
ACTION_SELECTION = ("deterministic", "stochastic")


@dataclass(frozen=True)
class PlannerConfig:
    """Static settings of the planner (the arrays live in :class:`GenerativeModel`).

    Attributes
    ----------
    mode : {"search", "track"}
        ``search``: preference for seeing the target in any FOV cell; ``track``: only in
        the centre cell.
    preference : float
        C: log-preference (nats) for observing "object" in a preferred cell. Track mode
        holds a found target while ``preference * (1 - prior_present) > W*H*ln 2`` (the
        largest information gain of a fixation); the default 24 covers FOVs of up to 17
        cells at prior 0.5.
    prior_present : float
        D: prior P(target present) of every block (0.5 = pymdp's uniform default).
    hit_rate, false_alarm_rate : float
        Sensor model: P(detector reports the target | present) and P(... | absent).
        The paper's deterministic A is 1 and 0; with 1 and 0 pymdp's eps clipping makes
        any soft detection c near-certain evidence (log-odds change (2c-1)*36).
    decay : float
        Belief decay per decision in [0, 1): B relaxes every block toward
        ``prior_present`` by this fraction (0 = static world, the paper).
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
    """

    mode: str = "search"
    preference: float = 24.0
    prior_present: float = 0.5
    hit_rate: float = 1.0
    false_alarm_rate: float = 0.0
    decay: float = 0.0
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
        for name in ("preference", "gamma", "saccade_cost", "tie_tolerance"):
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
        classes = tuple(int(c) for c in self.target_classes)
        if not classes or any(c < 0 for c in classes):
            raise ValueError(
                f"target_classes must be non-empty ids >= 0, got {self.target_classes}"
            )
        object.__setattr__(self, "target_classes", classes)


def _xlogx(p: float) -> float:
    return 0.0 if p == 0.0 else p * math.log(max(p, EPS))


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
    cell_utility : array, shape (W*H,), float64
        C on "object" per FOV cell (all cells in search mode, the centre cell in track).
    distance : array, shape (P, P), float64
        Saccade length in blocks between fixations.
    llr_none, llr_object : float
        Log-likelihood ratio log A[o, present] - log A[o, absent] (eps-clipped) of the
        outcomes "none" and "object" for a visible block.
    entropy_absent, entropy_present : float
        Entropy (nats) of A's outcome distribution given the block state.
    """

    geometry: GridGeometry
    config: PlannerConfig
    fov: np.ndarray
    cell_of: np.ndarray
    visible: np.ndarray
    cell_utility: np.ndarray
    distance: np.ndarray
    llr_none: float
    llr_object: float
    entropy_absent: float
    entropy_present: float

    @property
    def num_blocks(self) -> int:
        """N = K * L (also the number of fixations P)."""
        return self.geometry.num_blocks

    @property
    def prior_logit(self) -> float:
        """log-odds of ``prior_present`` as pymdp sees it (eps-clipped logs)."""
        q0 = self.config.prior_present
        return math.log(max(q0, EPS)) - math.log(max(1.0 - q0, EPS))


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
    if config.mode == "search":
        cell_utility = np.full(c, config.preference, dtype=np.float64)
    else:
        cell_utility = np.zeros(c, dtype=np.float64)
        cell_utility[g.centre_cell] = config.preference
    k, row = g.block_kl(np.arange(n))
    distance = np.hypot(k[:, None] - k[None, :], row[:, None] - row[None, :]).astype(np.float64)
    hit, fa = config.hit_rate, config.false_alarm_rate

    def log(p: float) -> float:
        return math.log(max(p, EPS))

    return GenerativeModel(
        geometry=g,
        config=config,
        fov=fov,
        cell_of=cell_of,
        visible=visible,
        cell_utility=cell_utility,
        distance=distance,
        llr_none=log(1.0 - hit) - log(1.0 - fa),
        llr_object=log(hit) - log(fa),
        entropy_absent=-(_xlogx(1.0 - fa) + _xlogx(fa)),
        entropy_present=-(_xlogx(1.0 - hit) + _xlogx(hit)),
    )


# --- the same model as pymdp-layout arrays (for the reference tests and export) -----------
def num_outcomes(config: PlannerConfig) -> int:
    """3 outcomes per block modality in search mode; track adds 3 = "object, centre cell"."""
    return 3 if config.mode == "search" else 4


def build_A(model: GenerativeModel) -> list[np.ndarray]:
    """Likelihoods in pymdp layout: ``A[i]`` shape (num_outcomes, P, 2) for block i, then the
    identity ``A[N]`` shape (P, P) for the fixation modality.

    In track mode the "object" outcome of the block under the centre cell is reported as
    outcome 3, so that C can prefer the centre cell while every modality stays
    ``[fixation, block]``; the split is a deterministic function of the fixation, so it
    changes neither the posterior nor the information gain.
    """
    cfg, g = model.config, model.geometry
    n, no = model.num_blocks, num_outcomes(cfg)
    sensor = np.array(
        [[1.0 - cfg.false_alarm_rate, 1.0 - cfg.hit_rate], [cfg.false_alarm_rate, cfg.hit_rate]]
    )
    A = []
    for i in range(n):
        a = np.zeros((no, n, 2))
        vis = model.visible[:, i]
        a[OBS_NOT_VISIBLE, ~vis, :] = 1.0
        a[OBS_NONE, vis, :] = sensor[0]
        a[OBS_OBJECT, vis, :] = sensor[1]
        if no == 4:
            centre = model.cell_of[:, i] == g.centre_cell
            a[OBS_OBJECT_CENTRE, centre, :] = sensor[1]
            a[OBS_OBJECT, centre, :] = 0.0
        A.append(a)
    A.append(np.eye(n))
    return A


def build_B(model: GenerativeModel) -> list[np.ndarray]:
    """Transitions: ``B[0]`` shape (P, P, P) moves the fixation to the action; ``B[1+i]``
    shape (2, 2, 1) is the identity or, with ``decay``, a relaxation toward the prior."""
    n, lam, q0 = model.num_blocks, model.config.decay, model.config.prior_present
    b0 = np.zeros((n, n, n))
    b0[np.arange(n), :, np.arange(n)] = 1.0
    prior = np.array([1.0 - q0, q0])
    bi = ((1.0 - lam) * np.eye(2) + lam * prior[:, None])[:, :, None]
    return [b0] + [bi.copy() for _ in range(n)]


def build_C(model: GenerativeModel) -> list[np.ndarray]:
    """Preferences over outcomes per modality (zeros for the fixation modality)."""
    cfg, n = model.config, model.num_blocks
    c = np.zeros(num_outcomes(cfg))
    if cfg.mode == "search":
        c[OBS_OBJECT] = cfg.preference
    else:
        c[OBS_OBJECT_CENTRE] = cfg.preference
    return [c.copy() for _ in range(n)] + [np.zeros(n)]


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
