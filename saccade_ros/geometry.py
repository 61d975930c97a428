"""Pan/tilt angles <-> the planner's K x L block grid and W x H field-of-view cells."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from saccade_ros.detections import Detections


@dataclass(frozen=True)
class GridGeometry:
    """The pan/tilt range split into K x L blocks, seen through a W x H field of view.

    Conventions (docs/architecture.md): block column ``k`` grows with image x, i.e. with
    *decreasing* pan (k = 0 is the block at ``pan_max``); row ``l`` grows with image y, i.e.
    with increasing tilt (l = 0 is the block at ``tilt_min``, camera pointing up). Block id
    = ``l * K + k``. A fixation is a block id; FOV cell ``(w, h)`` of fixation ``(k, l)``
    sees block ``(k + w - (W-1)//2, l + h - (H-1)//2)``; cells off the grid see nothing.

    The camera is pointed at the centre of the fixation's FOV footprint, which is the centre
    of the fixation block for odd W/H and half a block towards higher k/l for even W/H.

    Attributes
    ----------
    pan_min, pan_max, tilt_min, tilt_max : float
        Range of the optical axis (rad) covered by the grid.
    K, L : int
        Blocks along pan and along tilt.
    W, H : int
        FOV size in blocks (1 <= W <= K, 1 <= H <= L).
    hfov, vfov : float
        Camera field of view (rad) used to map image coordinates to angles. Defaults to
        W and H blocks.
    """

    pan_min: float
    pan_max: float
    tilt_min: float
    tilt_max: float
    K: int
    L: int
    W: int
    H: int
    hfov: float = 0.0
    vfov: float = 0.0

    def __post_init__(self) -> None:
        for name in ("pan_min", "pan_max", "tilt_min", "tilt_max", "hfov", "vfov"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        if not self.pan_min < self.pan_max:
            raise ValueError(f"pan_min ({self.pan_min}) must be < pan_max ({self.pan_max})")
        if not self.tilt_min < self.tilt_max:
            raise ValueError(f"tilt_min ({self.tilt_min}) must be < tilt_max ({self.tilt_max})")
        for name, lo, hi in (("K", 1, 10_000), ("L", 1, 10_000)):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or not lo <= v <= hi:
                raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {v!r}")
        if not isinstance(self.W, int | np.integer) or not 1 <= self.W <= self.K:
            raise ValueError(f"W must be an integer in [1, K={self.K}], got {self.W!r}")
        if not isinstance(self.H, int | np.integer) or not 1 <= self.H <= self.L:
            raise ValueError(f"H must be an integer in [1, L={self.L}], got {self.H!r}")
        for name in ("K", "L", "W", "H"):
            object.__setattr__(self, name, int(getattr(self, name)))
        if self.hfov < 0 or self.vfov < 0:
            raise ValueError(
                f"hfov/vfov must be >= 0 (0 = W/H blocks), got {self.hfov}, {self.vfov}"
            )
        if self.hfov == 0.0:
            object.__setattr__(self, "hfov", self.W * self.block_pan)
        if self.vfov == 0.0:
            object.__setattr__(self, "vfov", self.H * self.block_tilt)

    @classmethod
    def from_fov(
        cls,
        pan_min: float,
        pan_max: float,
        tilt_min: float,
        tilt_max: float,
        hfov: float,
        vfov: float,
        K: int | None = None,
        L: int | None = None,
        block_pan: float | None = None,
        block_tilt: float | None = None,
        cells_across: int = 3,
    ) -> GridGeometry:
        """Build a grid from the camera field of view.

        Per axis, give the number of blocks (``K``/``L``) or the block size (rad,
        ``block_pan``/``block_tilt``); with neither, a block is ``fov / cells_across``.
        The number of blocks is rounded to the nearest integer >= 1 so that the blocks tile
        the range exactly; the FOV size is then ``round(fov / block)``, clipped to [1, K].
        """
        if not (math.isfinite(hfov) and math.isfinite(vfov) and hfov > 0 and vfov > 0):
            raise ValueError(f"hfov and vfov must be finite and > 0, got {hfov}, {vfov}")
        if cells_across < 1:
            raise ValueError(f"cells_across must be >= 1, got {cells_across}")

        def axis(lo: float, hi: float, fov: float, n: int | None, block: float | None):
            span = hi - lo
            if not span > 0:
                raise ValueError(f"range must be increasing, got [{lo}, {hi}]")
            if n is None:
                block = fov / cells_across if block is None else block
                if not (math.isfinite(block) and block > 0):
                    raise ValueError(f"block size must be finite and > 0, got {block}")
                n = max(1, round(span / block))
            if n < 1:
                raise ValueError(f"number of blocks must be >= 1, got {n}")
            size = span / n
            cells = min(max(1, round(fov / size)), n)
            return int(n), int(cells)

        K_, W = axis(pan_min, pan_max, hfov, K, block_pan)
        L_, H = axis(tilt_min, tilt_max, vfov, L, block_tilt)
        return cls(pan_min, pan_max, tilt_min, tilt_max, K_, L_, W, H, hfov, vfov)

    # --- sizes -------------------------------------------------------------------------
    @property
    def num_blocks(self) -> int:
        """K * L."""
        return self.K * self.L

    @property
    def num_cells(self) -> int:
        """W * H."""
        return self.W * self.H

    @property
    def block_pan(self) -> float:
        """Block width along pan (rad)."""
        return (self.pan_max - self.pan_min) / self.K

    @property
    def block_tilt(self) -> float:
        """Block height along tilt (rad)."""
        return (self.tilt_max - self.tilt_min) / self.L

    @property
    def centre_cell(self) -> int:
        """Index ``h * W + w`` of the FOV cell that sees the fixation block."""
        return ((self.H - 1) // 2) * self.W + (self.W - 1) // 2

    # --- blocks and angles ---------------------------------------------------------------
    def block_kl(self, block: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        """Split block ids into ``(k, l)``."""
        block = np.asarray(block)
        return block % self.K, block // self.K

    def block_centres(self) -> np.ndarray:
        """Pan/tilt of every block centre, shape (K*L, 2), columns ``pan, tilt`` (rad)."""
        k, row = self.block_kl(np.arange(self.num_blocks))
        pan = self.pan_max - (k + 0.5) * self.block_pan
        tilt = self.tilt_min + (row + 0.5) * self.block_tilt
        return np.stack([pan, tilt], axis=1)

    def fixation_angles(self, block: int) -> tuple[float, float]:
        """Pan/tilt (rad) to command for fixating ``block``: the centre of its FOV footprint.

        Always inside ``[pan_min, pan_max] x [tilt_min, tilt_max]``.
        """
        if not 0 <= int(block) < self.num_blocks:
            raise ValueError(f"block must be in [0, {self.num_blocks}), got {block}")
        k, row = int(block) % self.K, int(block) // self.K
        dk = 0.5 * ((self.W + 1) % 2)  # half a block for even W
        dl = 0.5 * ((self.H + 1) % 2)
        pan = self.pan_max - (k + 0.5 + dk) * self.block_pan
        tilt = self.tilt_min + (row + 0.5 + dl) * self.block_tilt
        pan = min(max(pan, self.pan_min), self.pan_max)
        tilt = min(max(tilt, self.tilt_min), self.tilt_max)
        return float(pan), float(tilt)

    def pose_problem(self, pan: float, tilt: float, tolerance: float) -> str | None:
        """Why ``(pan, tilt)`` is not a pose the grid can place evidence at, or None.

        A pose is bad input when an angle is not finite or lies more than ``tolerance``
        (rad) outside ``[pan_min, pan_max] x [tilt_min, tilt_max]`` (e.g. pan = 1e308 or
        100 rad from a broken driver); a pose within the tolerance of the range is fine (a
        camera overshooting its commanded edge) and is clamped by :meth:`nearest_fixation`.
        """
        for name, v, lo, hi in (
            ("pan", pan, self.pan_min, self.pan_max),
            ("tilt", tilt, self.tilt_min, self.tilt_max),
        ):
            if not math.isfinite(v):
                return f"{name} {v} is non-finite"
            if not lo - tolerance <= v <= hi + tolerance:
                return (
                    f"{name} {v:.6g} rad is outside the joint limits [{lo:.4f}, {hi:.4f}] rad "
                    f"by more than the tolerance {tolerance:g} rad"
                )
        return None

    def nearest_fixation(self, pan: float, tilt: float) -> int:
        """The fixation block whose commanded pan/tilt is nearest to ``(pan, tilt)``.

        Angles outside the grid are clamped to it before any arithmetic, so a finite but
        absurd angle (1e308) gives the edge fixation instead of overflowing. Raises
        ValueError on non-finite input.
        """
        if not (math.isfinite(pan) and math.isfinite(tilt)):
            raise ValueError(f"pan/tilt must be finite, got {pan}, {tilt}")
        pan = min(max(pan, self.pan_min), self.pan_max)
        tilt = min(max(tilt, self.tilt_min), self.tilt_max)
        dk = 0.5 * ((self.W + 1) % 2)
        dl = 0.5 * ((self.H + 1) % 2)
        k = round((self.pan_max - pan) / self.block_pan - 0.5 - dk)
        row = round((tilt - self.tilt_min) / self.block_tilt - 0.5 - dl)
        k = min(max(k, 0), self.K - 1)
        row = min(max(row, 0), self.L - 1)
        return int(row * self.K + k)

    def fixation_error(self, block: int, pan: float, tilt: float) -> tuple[float, float]:
        """Signed ``(pan, tilt)`` offset (rad) of ``(pan, tilt)`` from the fixation's target."""
        p, t = self.fixation_angles(block)
        return pan - p, tilt - t

    # --- FOV ---------------------------------------------------------------------------
    def fov_blocks(self) -> np.ndarray:
        """Block seen by each FOV cell of each fixation.

        Returns
        -------
        blocks : array, shape (K*L, W*H), int64
            ``blocks[p, h*W + w]`` = block id seen by cell (w, h) of fixation p, or -1 where
            the cell is off the grid.
        """
        k, row = self.block_kl(np.arange(self.num_blocks))
        w = np.arange(self.W) - (self.W - 1) // 2
        h = np.arange(self.H) - (self.H - 1) // 2
        kk = k[:, None, None] + w[None, None, :]  # (P, H, W)
        ll = row[:, None, None] + h[None, :, None]
        inside = (kk >= 0) & (kk < self.K) & (ll >= 0) & (ll < self.L)
        blocks = np.where(inside, ll * self.K + kk, -1)
        return blocks.reshape(self.num_blocks, self.num_cells).astype(np.int64)

    def visible_blocks(self, fixation: int) -> np.ndarray:
        """Sorted ids of the blocks a fixation sees, shape (n,) with n <= W*H."""
        blocks = self.fov_blocks()[int(fixation)]
        return np.sort(blocks[blocks >= 0])

    def cells_of_points(self, xy: np.ndarray) -> np.ndarray:
        """FOV cell index ``h*W + w`` of normalised image points, or -1 outside the FOV model.

        The camera's ``hfov x vfov`` image is mapped linearly to angles about the optical
        axis; the W x H cells (each one block) are centred on it, so when the FOV is wider
        than W blocks the image border falls outside every cell.

        Parameters
        ----------
        xy : array, shape (N, 2)
            Normalised image coordinates ``x, y`` (0..1, (0,0) top-left).

        Returns
        -------
        cells : array, shape (N,), int64
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        with np.errstate(invalid="ignore"):
            u = (xy[:, 0] - 0.5) * self.hfov / self.block_pan + self.W / 2.0
            v = (xy[:, 1] - 0.5) * self.vfov / self.block_tilt + self.H / 2.0
            ok = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < self.W) & (v >= 0)
            ok &= v < self.H
        w = np.floor(np.where(ok, u, 0)).astype(np.int64)
        h = np.floor(np.where(ok, v, 0)).astype(np.int64)
        return np.where(ok, h * self.W + w, -1)

    def blocks_of_points(self, xy: np.ndarray, pan: float, tilt: float) -> np.ndarray:
        """Block id each normalised image point falls in, for an image captured at ``pan, tilt``.

        The image spans ``hfov x vfov`` about the optical axis (x to the right = decreasing
        pan, y down = increasing tilt).

        Parameters
        ----------
        xy : array, shape (N, 2)
            Normalised image coordinates ``x, y``.
        pan, tilt : float
            Pose (rad) at capture.

        Returns
        -------
        blocks : array, shape (N,), int64; -1 where the point lies off the grid.
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        with np.errstate(invalid="ignore", over="ignore"):  # absurd poses map off the grid
            k = (self.pan_max - pan + (xy[:, 0] - 0.5) * self.hfov) / self.block_pan
            row = (tilt - self.tilt_min + (xy[:, 1] - 0.5) * self.vfov) / self.block_tilt
            ok = np.isfinite(k) & np.isfinite(row) & (k >= 0) & (k < self.K) & (row >= 0)
            ok &= row < self.L
        k = np.floor(np.where(ok, k, 0)).astype(np.int64)
        row = np.floor(np.where(ok, row, 0)).astype(np.int64)
        return np.where(ok, row * self.K + k, -1)

    def angles_of_points(self, xy: np.ndarray, pan: float, tilt: float) -> np.ndarray:
        """Pan/tilt (rad) each normalised image point looks at, for an image captured at
        ``pan, tilt``: ``pan - (x - 0.5) * hfov``, ``tilt + (y - 0.5) * vfov``.

        Returns
        -------
        angles : array, shape (N, 2), columns ``pan, tilt`` (rad)
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return np.stack(
            [pan - (xy[:, 0] - 0.5) * self.hfov, tilt + (xy[:, 1] - 0.5) * self.vfov], axis=1
        )

    def blocks_of_angles(self, angles: np.ndarray) -> np.ndarray:
        """Block id each ``(pan, tilt)`` row (rad) falls in; -1 off the grid.

        Returns
        -------
        blocks : array, shape (N,), int64
        """
        a = np.asarray(angles, dtype=np.float64).reshape(-1, 2)
        with np.errstate(invalid="ignore", over="ignore"):
            k = (self.pan_max - a[:, 0]) / self.block_pan
            row = (a[:, 1] - self.tilt_min) / self.block_tilt
            ok = np.isfinite(k) & np.isfinite(row) & (k >= 0) & (k < self.K) & (row >= 0)
            ok &= row < self.L
        k = np.floor(np.where(ok, k, 0)).astype(np.int64)
        row = np.floor(np.where(ok, row, 0)).astype(np.int64)
        return np.where(ok, row * self.K + k, -1)

    def subcell_visibility(
        self,
        pan: float,
        tilt: float,
        margin: float = 0.0,
        fixation: int | None = None,
        subdivisions: int = 1,
    ) -> np.ndarray:
        """Fraction of each part of each FOV cell's block inside the usable image at pose
        ``pan, tilt``: every block split into ``subdivisions`` x ``subdivisions`` parts.

        The usable image is the ``hfov x vfov`` image shrunk by ``margin`` (a fraction of
        its width/height) at every border: a target whose centre lies in that band is cut
        off and usually missed. The cells are those of ``fixation`` (default: the fixation
        nearest the pose, as :meth:`cell_confidence` uses).

        Returns
        -------
        fraction : array, shape (W*H, R*R), float64 in [0, 1] (R = ``subdivisions``; part
            ``b*R + a`` is the a-th along image x, the b-th along image y); 0 for cells off
            the grid.
        """
        if fixation is None:
            fixation = self.nearest_fixation(pan, tilt)
        r = int(subdivisions)
        blocks = self.fov_blocks()[int(fixation)]
        k, row = self.block_kl(np.maximum(blocks, 0))
        half_w = (0.5 - margin) * self.hfov
        half_h = (0.5 - margin) * self.vfov
        step_p, step_t = self.block_pan / r, self.block_tilt / r
        a = np.arange(r)
        hi = self.pan_max - k[:, None] * self.block_pan - a[None, :] * step_p  # (cells, R)
        lo = hi - step_p
        over_pan = np.clip(np.minimum(hi, pan + half_w) - np.maximum(lo, pan - half_w), 0, None)
        t_lo = self.tilt_min + row[:, None] * self.block_tilt + a[None, :] * step_t
        t_hi = t_lo + step_t
        over_tilt = np.clip(
            np.minimum(t_hi, tilt + half_h) - np.maximum(t_lo, tilt - half_h), 0, None
        )
        frac = (over_tilt[:, :, None] / step_t) * (over_pan[:, None, :] / step_p)
        frac = np.clip(frac.reshape(len(blocks), r * r), 0.0, 1.0)
        return np.where((blocks >= 0)[:, None], frac, 0.0)

    def cell_visibility(
        self, pan: float, tilt: float, margin: float = 0.0, fixation: int | None = None
    ) -> np.ndarray:
        """Fraction of each FOV cell's block inside the usable image at pose ``pan, tilt``
        (:meth:`subcell_visibility` of the whole block).

        Returns
        -------
        fraction : array, shape (W*H,), float64 in [0, 1]; 0 for cells off the grid.
        """
        return self.subcell_visibility(pan, tilt, margin, fixation)[:, 0]

    def nominal_visibility(self, margin: float = 0.0, subdivisions: int = 1) -> np.ndarray:
        """:meth:`subcell_visibility` of every fixation at its commanded angles.

        Returns
        -------
        fraction : array, shape (K*L, W*H) for ``subdivisions`` 1, else
            (K*L, W*H, R*R), float64
        """
        out = np.stack(
            [
                self.subcell_visibility(*self.fixation_angles(p), margin, p, subdivisions)
                for p in range(self.num_blocks)
            ]
        )
        return out[:, :, 0] if subdivisions == 1 else out

    def cells_of_blocks(self, blocks: np.ndarray, fixation: int) -> np.ndarray:
        """FOV cell ``h*W + w`` through which ``fixation`` sees each block; -1 if not in view.

        Returns
        -------
        cells : array, shape (N,), int64
        """
        blocks = np.asarray(blocks, dtype=np.int64).reshape(-1)
        k, row = self.block_kl(blocks)
        fk, fl = self.block_kl(int(fixation))
        w = k - fk + (self.W - 1) // 2
        h = row - fl + (self.H - 1) // 2
        ok = (blocks >= 0) & (w >= 0) & (w < self.W) & (h >= 0) & (h < self.H)
        return np.where(ok, h * self.W + w, -1)

    def cell_confidence(
        self,
        det: Detections,
        target_classes: tuple[int, ...] | frozenset[int] = (0,),
        pose: tuple[float, float] | None = None,
    ) -> np.ndarray:
        """Per-cell confidence: max score of target-class detections centred in each cell.

        Invalid rows (``det.valid_mask()`` false) are skipped.

        Parameters
        ----------
        det : Detections
        target_classes : ids that count as the target
        pose : (pan, tilt) at capture, optional
            Map each box centre to the block it falls in at this pose, then to that block's
            cell in the FOV of ``nearest_fixation(*pose)`` (boxes on blocks outside that
            FOV are dropped). Without it the camera is taken to be exactly at a fixation's
            commanded angles (:meth:`cells_of_points`).

        Returns
        -------
        conf : array, shape (W*H,), float64 in [0, 1]; 0 where no detection falls.
        """
        conf = np.zeros(self.num_cells, dtype=np.float64)
        if len(det) == 0:
            return conf
        keep = det.valid_mask() & np.isin(det.class_id, np.asarray(list(target_classes)))
        if not np.any(keep):
            return conf
        if pose is None:
            cells = self.cells_of_points(det.centres()[keep])
        else:
            blocks = self.blocks_of_points(det.centres()[keep], *pose)
            cells = self.cells_of_blocks(blocks, self.nearest_fixation(*pose))
        scores = det.score[keep].astype(np.float64)
        inside = cells >= 0
        np.maximum.at(conf, cells[inside], scores[inside])
        return conf

    def box_blocks(self, det: Detections, fixation: int) -> np.ndarray:
        """Block id each detection's centre falls in, seen from ``fixation``'s commanded
        angles; -1 if none (``blocks_of_points`` for any other pose).

        Returns
        -------
        blocks : array, shape (N,), int64
        """
        cells = self.cells_of_points(det.centres())
        table = self.fov_blocks()[int(fixation)]
        return np.where(cells >= 0, table[np.maximum(cells, 0)], -1)
