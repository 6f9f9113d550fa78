"""Global tile positions from all pairwise offsets: robust least squares, not a spanning tree.

Positions are the (row, col) of each tile's pixel (0, 0) on the stitched grid,
in px. A pair measurement says ``p[j] - p[i] = offset``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.linalg import spsolve

from processing.stitching.errors import SolveError


@dataclass(frozen=True)
class PairOffset:
    """One measured pair: tile ``j`` minus tile ``i`` (rows, cols), px, with a weight."""

    i: int
    j: int
    offset_px: tuple[float, float]
    weight: float = 1.0


@dataclass(frozen=True)
class Solution:
    """Result of ``solve_positions``.

    Attributes
    ----------
    positions_px : (N, 2) float64, (row, col) of each tile's pixel (0, 0)
    residuals_px : (P,) float64, |p_j - p_i - offset| of every given pair, px
    kept : (P,) bool, pairs that survived outlier rejection
    residual_threshold_px : the residual above which a pair was dropped
    iterations : IRLS iterations run in the last solve
    """

    positions_px: NDArray[np.float64]
    residuals_px: NDArray[np.float64]
    kept: NDArray[np.bool_]
    residual_threshold_px: float
    iterations: int


def _weighted_solve(
    n: int,
    pairs: list[PairOffset],
    w: NDArray[np.float64],
    prior_px: NDArray[np.float64],
    prior_weight: float,
) -> NDArray[np.float64]:
    rows: list[int] = []
    cols: list[int] = []
    vals: list[float] = []
    for k, p in enumerate(pairs):
        rows += [k, k]
        cols += [p.j, p.i]
        vals += [1.0, -1.0]
    m = len(pairs)
    rows += list(range(m, m + n))
    cols += list(range(n))
    vals += [1.0] * n
    a = coo_matrix((vals, (rows, cols)), shape=(m + n, n)).tocsr()
    wt = np.concatenate([w, np.full(n, prior_weight)])
    b = np.vstack([np.array([p.offset_px for p in pairs]).reshape(-1, 2), prior_px])
    aw = a.T.multiply(wt).tocsr()
    lhs = (aw @ a).tocsc()
    rhs = aw @ b
    return np.column_stack([spsolve(lhs, rhs[:, 0]), spsolve(lhs, rhs[:, 1])]).reshape(n, 2)


def _irls(
    n: int,
    pairs: list[PairOffset],
    prior_px: NDArray[np.float64],
    *,
    huber_px: float,
    prior_weight: float,
    max_iter: int,
) -> tuple[NDArray[np.float64], int]:
    base = np.array([p.weight for p in pairs], dtype=np.float64)
    w = base.copy()
    pos = prior_px.copy()
    it = 0
    for step in range(1, max_iter + 1):
        it = step
        new = _weighted_solve(n, pairs, w, prior_px, prior_weight)
        r = pair_residuals(new, pairs)
        w = base * np.where(r <= huber_px, 1.0, huber_px / np.maximum(r, 1e-12))
        moved = float(np.abs(new - pos).max())
        pos = new
        if moved < 1e-4:
            break
    return pos, it


def pair_residuals(
    positions_px: NDArray[np.float64], pairs: list[PairOffset]
) -> NDArray[np.float64]:
    """|p_j - p_i - offset| for each pair, px; (P,) float64."""
    if not pairs:
        return np.zeros(0)
    i = np.array([p.i for p in pairs])
    j = np.array([p.j for p in pairs])
    off = np.array([p.offset_px for p in pairs], dtype=np.float64)
    return np.asarray(np.hypot(*(positions_px[j] - positions_px[i] - off).T))


def solve_positions(
    prior_px: NDArray[np.float64],
    pairs: list[PairOffset],
    *,
    false_match_residual_px: float,
    huber_px: float = 0.5,
    prior_weight: float = 1e-6,
    max_iter: int = 50,
) -> Solution:
    """Robust global positions from all pairs (IRLS with a Huber loss), dropping outliers.

    The stage positions enter as a very weak prior on every tile, which anchors the
    solution to the stage-position mean and places tiles with no surviving pair at
    their stage position. After each solve the pair with the largest residual is
    dropped if it exceeds the threshold, and the solve is repeated.

    Parameters
    ----------
    prior_px : (N, 2) float64
        Stage (expected) positions, (row, col) px.
    pairs
        Measured pair offsets.
    false_match_residual_px
        Residual typical of a *false* match (from non-overlapping pairs); a pair is
        dropped above ``min(false_match_residual_px, max(1, 6 * robust sigma))``.
    huber_px
        Huber loss scale, px.
    prior_weight
        Weight of each tile's stage prior relative to a pair of weight 1.

    Returns
    -------
    Solution
    """
    n = prior_px.shape[0]
    if n == 0:
        raise SolveError("no tiles to place")
    kept = np.ones(len(pairs), dtype=bool)
    threshold = float(false_match_residual_px)
    it = 0
    while True:
        active = [p for p, k in zip(pairs, kept, strict=True) if k]
        pos, it = _irls(
            n, active, prior_px, huber_px=huber_px, prior_weight=prior_weight, max_iter=max_iter
        )
        res = pair_residuals(pos, pairs)
        act = res[kept]
        sigma = 1.4826 * float(np.median(np.abs(act))) if act.size else 0.0
        threshold = min(float(false_match_residual_px), max(1.0, 6.0 * sigma))
        worst = np.where(kept, res, -1.0)
        k = int(np.argmax(worst)) if len(pairs) else -1
        if k < 0 or worst[k] <= threshold:
            break
        kept[k] = False
    return Solution(
        positions_px=pos,
        residuals_px=res,
        kept=kept,
        residual_threshold_px=threshold,
        iterations=it,
    )


def chain_positions(
    prior_px: NDArray[np.float64], pairs: list[PairOffset], *, anchor: int = 0
) -> NDArray[np.float64]:
    """Baseline: positions accumulated along a breadth-first spanning tree from ``anchor``.

    This is what a row-by-row stitcher does; errors add up along the path. Tiles
    not reached keep their prior. Returns (N, 2) float64 (row, col) px.
    """
    n = prior_px.shape[0]
    pos = prior_px.astype(np.float64).copy()
    adj: list[list[tuple[int, NDArray[np.float64]]]] = [[] for _ in range(n)]
    for p in pairs:
        d = np.array(p.offset_px, dtype=np.float64)
        adj[p.i].append((p.j, d))
        adj[p.j].append((p.i, -d))
    seen = {anchor}
    queue = deque([anchor])
    while queue:
        u = queue.popleft()
        for v, d in adj[u]:
            if v not in seen:
                seen.add(v)
                pos[v] = pos[u] + d
                queue.append(v)
    return pos
