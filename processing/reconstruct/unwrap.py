"""Phase unwrapping: temporal (several frequencies) and spatial with a fringe-order fix.

Absolute phase is returned as a projector coordinate (projector pixels along the
direction the fringes vary), ``x = Φ · period / 2π``, so that the two cameras and
the several frequencies share one unit.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import ndimage
from skimage.restoration import unwrap_phase

from processing.reconstruct.errors import ReconstructionFailedError
from processing.reconstruct.jit import kernel

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
I32 = npt.NDArray[np.int32]
BoolArray = npt.NDArray[np.bool_]

TWO_PI = np.float32(2.0 * np.pi)


def temporal_unwrap(phases: Sequence[F32], periods_px: Sequence[float], valid: BoolArray) -> F32:
    """Hierarchical temporal unwrapping, coarsest period first.

    Parameters
    ----------
    phases : sequence of (H, W) float32, radians in [−π, π)
        Wrapped phase of each frequency, same order as ``periods_px``.
    periods_px : sequence of float, decreasing
        Fringe periods in projector pixels; the first must span the projector
        (its phase is absolute in [0, 2π)).
    valid : (H, W) bool
        Pixels to unwrap; the others come back NaN.

    Returns
    -------
    (H, W) float32
        Projector coordinate of the finest frequency, projector px.
    """
    if len(phases) != len(periods_px) or not phases:
        raise ValueError("one wrapped phase per period is needed")
    if any(b >= a for a, b in pairwise(periods_px)):
        raise ValueError(f"periods must decrease, got {tuple(periods_px)}")
    absolute = np.mod(phases[0], TWO_PI)
    for k in range(1, len(phases)):
        ratio = np.float32(periods_px[k - 1] / periods_px[k])
        order = np.round((absolute * ratio - phases[k]) / TWO_PI)
        absolute = phases[k] + TWO_PI * order
    coord = absolute * np.float32(periods_px[-1] / (2.0 * np.pi))
    return np.where(valid, coord, np.float32(np.nan)).astype(np.float32)


def spatial_unwrap(
    phase: F32, valid: BoolArray, *, decimation: int = 1, min_component_px: int = 64
) -> tuple[F32, I32]:
    """Spatial unwrapping (reliability-guided, scikit-image), each region up to 2π·k.

    The unwrapping runs on every ``decimation``-th pixel (fringes many pixels
    wide need no more); the full-resolution phase then takes the fringe order
    of the nearest coarse sample. Disconnected valid regions are unwrapped
    independently: their labels are returned so that the fringe order can be
    fixed per region (``fix_fringe_order``).

    Parameters
    ----------
    phase : (H, W) float32, radians
    valid : (H, W) bool
    decimation : int ≥ 1
    min_component_px : int
        Regions with fewer coarse pixels are dropped.

    Returns
    -------
    unwrapped : (H, W) float32, radians, NaN outside the regions
    labels : (H, W) int32, region of each pixel (0 = none)
    """
    near_cols, lab_cols, rr = coarse_unwrap(
        phase, valid, decimation=decimation, min_component_px=min_component_px
    )
    return apply_coarse_orders(phase, valid, near_cols, lab_cols, rr)


def coarse_unwrap(
    phase: F32, valid: BoolArray, *, decimation: int = 1, min_component_px: int = 64
) -> tuple[F32, I32, npt.NDArray[np.intp]]:
    """``spatial_unwrap``'s coarse step: each region unwrapped on every ``decimation``-th pixel.

    Returns
    -------
    near_cols : (ceil(H / d), W) float32, each coarse row's nearest unwrapped sample,
        widened to full-resolution columns (NaN where no region is near)
    lab_cols : (ceil(H / d), W) int32, that sample's region (0 = none)
    rr : (H,) intp, the coarse row of each full-resolution row
    """
    d = max(1, int(decimation))
    sub: F64 = np.asarray(phase[::d, ::d], np.float64)
    sub_valid = ndimage.binary_erosion(valid[::d, ::d], iterations=1)
    labels_c, n = ndimage.label(sub_valid)
    if n == 0:
        raise ReconstructionFailedError("no valid fringe pixels to unwrap")
    sizes = ndimage.sum_labels(np.ones_like(labels_c), labels_c, index=np.arange(1, n + 1))
    keep = np.zeros(n + 1, bool)
    keep[1:] = sizes >= min_component_px
    labels_c = np.where(keep[labels_c], labels_c, 0).astype(np.int32)
    coarse: F64 = np.full(sub.shape, np.nan)
    for lab in np.flatnonzero(keep):
        m = labels_c == lab
        rows, cols = np.nonzero(m)
        r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
        box = np.ma.array(sub[r0:r1, c0:c1], mask=~m[r0:r1, c0:c1])
        unwrapped = unwrap_phase(box)
        region = m[r0:r1, c0:c1]
        coarse[r0:r1, c0:c1][region] = np.asarray(unwrapped.filled(np.nan))[region]
    # Full resolution: nearest coarse sample (filled across small gaps), then its order.
    idx = np.asarray(
        ndimage.distance_transform_edt(labels_c == 0, return_distances=False, return_indices=True)
    )
    h, w = phase.shape
    ch, cw = labels_c.shape
    rr = np.minimum((np.arange(h) + d // 2) // d, ch - 1)
    cc = np.minimum((np.arange(w) + d // 2) // d, cw - 1)
    # The coarse maps widened to full-resolution columns once; each strip then takes rows.
    near_cols = coarse[idx[0], idx[1]].astype(np.float32)[:, cc]
    lab_cols = labels_c[idx[0], idx[1]].astype(np.int32)[:, cc]
    return near_cols, lab_cols, rr


def apply_coarse_orders(
    phase: F32, valid: BoolArray, near_cols: F32, lab_cols: I32, rr: npt.NDArray[np.intp]
) -> tuple[F32, I32]:
    """``spatial_unwrap``'s full-resolution step: each pixel takes its coarse sample's order.

    ``near_cols``, ``lab_cols`` and ``rr`` are ``coarse_unwrap``'s; returns
    ``spatial_unwrap``'s (unwrapped, labels).
    """
    h, w = phase.shape
    out = np.empty((h, w), np.float32)
    labels = np.empty((h, w), np.int32)
    _orders_kernel(phase, valid, near_cols, lab_cols, rr, out, labels)
    return out, labels


@kernel
def _orders_kernel(
    phase: Any, valid: Any, near_cols: Any, lab_cols: Any, rr: Any, out: Any, labels: Any
) -> None:
    """Each pixel's phase + 2π × the order that brings it nearest its coarse sample (row
    ``rr[r]`` of the column-widened coarse maps), NaN and label 0 outside the regions."""
    nan = np.float32(np.nan)
    zero = np.float32(0.0)
    for r in range(phase.shape[0]):
        near, lab = near_cols[rr[r]], lab_cols[rr[r]]
        for c in range(phase.shape[1]):
            ph = phase[r, c]
            ok = valid[r, c] & (lab[c] > 0)
            x = ph + TWO_PI * np.rint((near[c] - ph) / TWO_PI)
            out[r, c] = (x + zero) if ok else nan  # keep_or_nan's bytes
            labels[r, c] = lab[c] if ok else 0


def _sample_nearest(a: npt.NDArray[np.generic], pts: F64) -> npt.NDArray[np.generic]:
    h, w = a.shape
    c = np.clip(np.round(pts[:, 0]).astype(int), 0, w - 1)
    r = np.clip(np.round(pts[:, 1]).astype(int), 0, h - 1)
    return a[r, c]


def fix_fringe_order(
    left: F32,
    left_labels: I32,
    right: F32,
    right_labels: I32,
    left_pts: F64,
    right_pts: F64,
    *,
    period_px: float,
    min_votes: int = 3,
) -> tuple[F32, F32]:
    """Make spatially unwrapped left and right phases agree, from sparse stereo matches.

    At a true match both cameras see the same projector coordinate, so the
    difference of their unwrapped phases is 2π times an integer per pair of
    regions. The largest right region is the reference; each left region takes
    the most voted order against it, then further right regions take theirs
    against the fixed left regions. Regions without ``min_votes`` votes become NaN.

    Parameters
    ----------
    left, right : (H, W) float32, radians (from ``spatial_unwrap``)
    left_labels, right_labels : (H, W) int32 regions
    left_pts, right_pts : (M, 2) float64, matched pixels (u, v) in each camera
    period_px : float
        Fringe period in projector px, to return projector coordinates.

    Returns
    -------
    left_coord, right_coord : (H, W) float32 projector px (up to one common
        multiple of the period), NaN where the order could not be fixed.
    """
    shift_l, shift_r = fringe_order_shifts(
        left, left_labels, right, right_labels, left_pts, right_pts, min_votes=min_votes
    )
    return (
        apply_fringe_shifts(left, left_labels, shift_l, period_px=period_px),
        apply_fringe_shifts(right, right_labels, shift_r, period_px=period_px),
    )


def fringe_order_shifts(
    left: F32,
    left_labels: I32,
    right: F32,
    right_labels: I32,
    left_pts: F64,
    right_pts: F64,
    *,
    min_votes: int = 3,
) -> tuple[dict[int, int], dict[int, int]]:
    """``fix_fringe_order``'s vote: the fringe-order shift of each left and right region.

    Returns
    -------
    shift_left, shift_right : region label → shift in periods (regions without
        ``min_votes`` votes are absent)
    """
    phl = _sample_nearest(left, left_pts).astype(np.float64)
    phr = _sample_nearest(right, right_pts).astype(np.float64)
    lbl = _sample_nearest(left_labels, left_pts).astype(int)
    lbr = _sample_nearest(right_labels, right_pts).astype(int)
    ok = np.isfinite(phl) & np.isfinite(phr) & (lbl > 0) & (lbr > 0)
    phl, phr, lbl, lbr = phl[ok], phr[ok], lbl[ok], lbr[ok]
    diff = np.round((phl - phr) / (2.0 * np.pi)).astype(int)  # k_left − k_right per match
    if lbr.size == 0:
        raise ReconstructionFailedError("no stereo match falls on unwrapped fringes")
    ref = int(np.bincount(lbr).argmax())
    shift_r: dict[int, int] = {ref: 0}
    shift_l: dict[int, int] = {}
    for _ in range(4):  # alternate until no region gains an order
        grew = False
        for lab in np.unique(lbl):
            if int(lab) in shift_l:
                continue
            votes = [
                d - shift_r[int(r)]
                for d, r, l_ in zip(diff, lbr, lbl, strict=True)
                if l_ == lab and int(r) in shift_r
            ]
            if len(votes) >= min_votes:
                shift_l[int(lab)] = int(
                    np.bincount(np.asarray(votes) - min(votes)).argmax() + min(votes)
                )
                grew = True
        for lab in np.unique(lbr):
            if int(lab) in shift_r:
                continue
            votes = [
                shift_l[int(l_)] - d
                for d, r, l_ in zip(diff, lbr, lbl, strict=True)
                if r == lab and int(l_) in shift_l
            ]
            if len(votes) >= min_votes:
                shift_r[int(lab)] = int(
                    np.bincount(np.asarray(votes) - min(votes)).argmax() + min(votes)
                )
                grew = True
        if not grew:
            break
    if not shift_l:
        raise ReconstructionFailedError("too few stereo matches to fix the fringe order")
    return shift_l, shift_r


def apply_fringe_shifts(
    phase: F32, labels: I32, shifts: dict[int, int], *, period_px: float
) -> F32:
    """(phase − 2π shift[label]) in projector px; NaN outside regions and in unshifted ones.

    Parameters
    ----------
    phase : (H, W) float32 radians; labels : (H, W) int32 regions (0 = none)
    shifts : region label → shift in periods (``fringe_order_shifts``)
    """
    table = np.full(int(labels.max()) + 1, np.nan, np.float32)
    for k, v in shifts.items():
        table[k] = v
    out = np.empty(phase.shape, np.float32)
    _shift_kernel(phase, labels, table, np.float32(period_px / (2.0 * np.pi)), out)
    return out


@kernel
def _shift_kernel(ph: Any, labels: Any, table: Any, scale: np.float32, out: Any) -> None:
    """out = (ph − 2π table[label]) × scale, NaN where the label is 0 (keep_or_nan's bytes)."""
    nan = np.float32(np.nan)
    zero = np.float32(0.0)
    for r in range(ph.shape[0]):
        for c in range(ph.shape[1]):
            lab = labels[r, c]
            x = (ph[r, c] - TWO_PI * table[lab]) * scale
            out[r, c] = (x + zero) if lab > 0 else nan
