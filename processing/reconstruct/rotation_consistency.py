"""Rotation consistency of the gloss: one painting scanned at 0, 90, 180 and 270°.

The paper's experiment (section 6, its table of means and standard deviations
of gloss differences): the painting is scanned four times, turned 90° counter-
clockwise each time, so the light comes from four directions; the four gloss
maps are overlaid in the painting's frame, scaled together between the minimum
and maximum measured gloss over all scans, and each pair's signed difference
``I_a − I_b`` is summarised by its mean μ and standard deviation σ, in % of
that range (100 % = matte in one scan, the glossiest in the other). The paper
reports σ of 10.9–12.1 %.

Here each scan's maps (rows along +y, columns along +x of the scanner's frame)
are turned back by the exact inverse 90° rotation, registered to the first
scan by masked normalised cross-correlation of their registration features
(coarse, integer pixels), refined by phase correlation and Gauss–Newton to a
fraction of a pixel, and resampled onto its grid (Keys cubic for the gloss,
nearest pixel for the masks). No ground truth is used.

Pure functions over arrays; reading the maps from disk is ``processing/cli_rotation.py``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import numpy.typing as npt
from skimage.registration import phase_cross_correlation

from processing.stitching.registration import lucas_kanade_refine, phase_correlate
from processing.stitching.resample import sample_translated

F32 = npt.NDArray[np.float32]
BoolArray = npt.NDArray[np.bool_]
T = TypeVar("T", bound=np.generic)

ROTATIONS = (0, 90, 180, 270)
#: The pairs of the paper's table, in its order: (a, b) stands for I_a − I_b.
PAPER_PAIRS: tuple[tuple[int, int], ...] = (
    (90, 0),
    (180, 0),
    (270, 0),
    (90, 180),
    (270, 180),
    (270, 90),
)


class RotationConsistencyError(ValueError):
    """The scans cannot be compared (bad rotation, no overlap, failed registration)."""


@dataclass(frozen=True, eq=False)
class RotatedScan:
    """One scan's maps in the scanner's frame, as measured with the painting turned.

    Attributes
    ----------
    rotation_deg : int
        How far the painting was turned counter-clockwise (seen from the rig): 0, 90, 180, 270.
    gloss : (rows, cols) float32
        Corrected gloss (relative units, masked pixels infilled), NaN = not measured.
    masked : (rows, cols) bool
        Pixels whose gloss is infill (normal and shadow masks, and whatever else
        the scan's maps record as infilled).
    measured : (rows, cols) bool
        Pixels the scan covered.
    features : (C, rows, cols) float32
        Registration channels (e.g. ``processing.stitching.registration.feature_stack``
        of colour and height): zero-mean, 0 where not measured. Channel 0 drives the
        coarse search.
    """

    rotation_deg: int
    gloss: F32
    masked: BoolArray
    measured: BoolArray
    features: F32


@dataclass(frozen=True)
class Registration:
    """Where one scan sits on the reference grid.

    Attributes
    ----------
    shift_px : (row, col) float
        Pixel (r, c) of the scan turned back to the painting's frame lies at
        reference pixel (r + shift_px[0], c + shift_px[1]).
    score : float
        Whitened phase-correlation peak of the refinement (1 = identical, ~0 = unrelated).
    """

    shift_px: tuple[float, float]
    score: float


@dataclass(frozen=True)
class DifferenceStats:
    """Signed difference ``I_a − I_b`` over one set of pixels, % of the common gloss range.

    Attributes
    ----------
    mean_pct, std_pct : float
        Mean and standard deviation of the signed difference (the paper's table).
    mean_abs_pct, std_abs_pct : float
        Mean and standard deviation of the absolute difference (the paper's box plots).
    n_px : int
        Pixels used.
    """

    mean_pct: float
    std_pct: float
    mean_abs_pct: float
    std_abs_pct: float
    n_px: int


@dataclass(frozen=True)
class PairDifference:
    """One pair of the table: ``later − earlier`` as in the paper (e.g. I90 − I0).

    Attributes
    ----------
    a_deg, b_deg : int
        The pair, for ``I_a − I_b``.
    unmasked : DifferenceStats
        Pixels measured and unmasked in both scans.
    masked : DifferenceStats
        Pixels measured in both and masked (infilled) in at least one.
    all : DifferenceStats
        Every pixel measured in both, infilled ones included.
    """

    a_deg: int
    b_deg: int
    unmasked: DifferenceStats
    masked: DifferenceStats
    all: DifferenceStats

    @property
    def label(self) -> str:
        """``"I90 - I0"`` style name of the pair."""
        return f"I{self.a_deg} - I{self.b_deg}"


@dataclass(frozen=True)
class RotationConsistency:
    """The comparison of the scans, on the reference scan's grid.

    Attributes
    ----------
    pairs : tuple of PairDifference
        In the paper's order, for the rotations present.
    registrations : dict rotation_deg -> Registration
        Each scan's placement (the reference's is (0, 0), score 1).
    gloss_range : (float, float)
        The common (min, max) of measured, unmasked gloss over all scans in the region
        (relative gloss units), which maps to 0 and 100 %.
    region_px : int
        Pixels of the reference grid where every scan is measured (after the margin).
    pixel_mm : float
        Grid pitch, mm (as given).
    spread_pct : dict rotation_deg -> float
        Standard deviation of each scan's scaled gloss over the region's unmasked
        pixels, %: the scale against which a pair's σ means something (two
        unrelated maps of that spread differ by about √2 times it).
    """

    pairs: tuple[PairDifference, ...]
    registrations: dict[int, Registration]
    gloss_range: tuple[float, float]
    region_px: int
    pixel_mm: float
    spread_pct: dict[int, float]


def to_painting_frame(image: npt.NDArray[T], rotation_deg: int) -> npt.NDArray[T]:
    """Turn a scan's map back into the painting's upright orientation.

    Parameters
    ----------
    image : (rows, cols, ...) array
        A map in the scanner's frame, rows along +y, columns along +x.
    rotation_deg : int
        The painting's counter-clockwise turn for that scan (0, 90, 180, 270); the
        same convention as ``PaintingTruth.rotated`` (``np.rot90`` with k = deg / 90).

    Returns
    -------
    (rows', cols', ...) array
        ``np.rot90(image, -k)``: rows and columns swap for 90 and 270.
    """
    if rotation_deg not in ROTATIONS:
        raise RotationConsistencyError(f"rotation must be one of {ROTATIONS}, got {rotation_deg}")
    return np.ascontiguousarray(np.rot90(image, -(rotation_deg // 90), axes=(0, 1)))


def _pad_to(a: npt.NDArray[np.generic], shape: tuple[int, int]) -> npt.NDArray[np.generic]:
    return np.pad(a, [(0, shape[0] - a.shape[0]), (0, shape[1] - a.shape[1])])


def register_translation(
    reference: F32,
    reference_valid: BoolArray,
    moving: F32,
    moving_valid: BoolArray,
    *,
    min_overlap: float = 0.3,
) -> Registration:
    """Translation of ``moving`` onto ``reference``, both already in the same orientation.

    Parameters
    ----------
    reference, moving : (C, rows, cols) float32
        Registration features (zero-mean, 0 where not valid); the two may differ in size.
    reference_valid, moving_valid : (rows, cols) bool
        Valid pixels of each.
    min_overlap : float
        Smallest overlap, as a fraction of the smaller image, considered in the coarse search.

    Returns
    -------
    Registration
        ``shift_px`` such that moving pixel (r, c) lies at reference (r + dy, c + dx).
    """
    shape = (
        max(reference.shape[1], moving.shape[1]),
        max(reference.shape[2], moving.shape[2]),
    )
    # Same-size inputs: skimage's shift then needs no correction for a size mismatch.
    coarse = phase_cross_correlation(
        _pad_to(reference[0], shape),
        _pad_to(moving[0], shape),
        reference_mask=_pad_to(reference_valid, shape),
        moving_mask=_pad_to(moving_valid, shape),
        overlap_ratio=min_overlap,
    )[0]
    d0, d1 = round(float(coarse[0])), round(float(coarse[1]))
    r0, r1 = max(0, d0), min(reference.shape[1], moving.shape[1] + d0)
    c0, c1 = max(0, d1), min(reference.shape[2], moving.shape[2] + d1)
    if r1 - r0 < 16 or c1 - c0 < 16:
        raise RotationConsistencyError(
            f"registration found an overlap of only {max(r1 - r0, 0)} x {max(c1 - c0, 0)} px"
        )
    ok = reference_valid[r0:r1, c0:c1] & moving_valid[r0 - d0 : r1 - d0, c0 - d1 : c1 - d1]
    a = np.where(ok, reference[:, r0:r1, c0:c1], 0.0).astype(np.float32)
    b = np.where(ok, moving[:, r0 - d0 : r1 - d0, c0 - d1 : c1 - d1], 0.0).astype(np.float32)
    # a(u) = b(u - e) with e the residual of the integer shift.
    fine = phase_correlate(a, b, max_shift_px=2.0)
    e = lucas_kanade_refine(a, b, fine.shift_px)
    return Registration((d0 + e[0], d1 + e[1]), fine.score)


def _nearest(
    src: npt.NDArray[T], shift: tuple[float, float], shape: tuple[int, int], fill: object
) -> npt.NDArray[T]:
    """``out[R] = src[round(R - shift)]`` on a grid of ``shape``; ``fill`` outside ``src``."""
    rows = np.arange(shape[0]) - round(shift[0])
    cols = np.arange(shape[1]) - round(shift[1])
    r_ok = (rows >= 0) & (rows < src.shape[0])
    c_ok = (cols >= 0) & (cols < src.shape[1])
    out = np.full(shape, fill, dtype=src.dtype)
    out[np.ix_(r_ok, c_ok)] = src[np.ix_(rows[r_ok], cols[c_ok])]
    return out


def align_scan(
    scan: RotatedScan,
    registration: Registration,
    shape: tuple[int, int],
    *,
    subpixel: bool = True,
) -> tuple[F32, BoolArray, BoolArray]:
    """One scan's gloss, mask and coverage on the reference grid.

    Parameters
    ----------
    scan : RotatedScan
        In the scanner's frame; turned back here.
    registration : Registration
        From ``register_translation`` on the turned-back features.
    shape : (rows, cols)
        The reference grid.
    subpixel : bool
        Keys-cubic resampling of the gloss at the fractional shift; False takes the
        nearest pixel (the paper's alignment "was not solved on a sub-pixel level").

    Returns
    -------
    gloss : (rows, cols) float32, NaN where not measured
    masked : (rows, cols) bool, nearest pixel
    measured : (rows, cols) bool
    """
    gloss = to_painting_frame(scan.gloss, scan.rotation_deg).astype(np.float32)
    measured = to_painting_frame(scan.measured, scan.rotation_deg) & np.isfinite(gloss)
    masked = to_painting_frame(scan.masked, scan.rotation_deg)
    d = registration.shift_px
    if subpixel:
        values, ok = sample_translated(
            gloss, measured, origin_px=d, window=(0, shape[0], 0, shape[1])
        )
        out = np.where(ok, values, np.nan).astype(np.float32)
    else:
        out = _nearest(np.where(measured, gloss, np.nan), d, shape, np.nan)
        ok = np.isfinite(out)
    return out, _nearest(masked, d, shape, True), ok


def _stats(diff_pct: F32) -> DifferenceStats:
    if diff_pct.size == 0:
        nan = float("nan")
        return DifferenceStats(nan, nan, nan, nan, 0)
    a = np.abs(diff_pct)
    return DifferenceStats(
        mean_pct=float(diff_pct.mean()),
        std_pct=float(diff_pct.std()),
        mean_abs_pct=float(a.mean()),
        std_abs_pct=float(a.std()),
        n_px=int(diff_pct.size),
    )


def _erode(mask: BoolArray, px: int) -> BoolArray:
    if px <= 0:
        return mask
    from scipy.ndimage import binary_erosion

    return np.asarray(binary_erosion(mask, iterations=px, border_value=0), bool)


def rotation_consistency(
    scans: Sequence[RotatedScan],
    *,
    pixel_mm: float,
    margin_px: int = 0,
    region: BoolArray | None = None,
    subpixel: bool = True,
    low_percentile: float = 0.0,
    high_percentile: float = 100.0,
) -> RotationConsistency:
    """The paper's table of gloss differences between rotated scans of one painting.

    Parameters
    ----------
    scans : sequence of RotatedScan
        Two or more scans with distinct rotations; the first is the reference (its
        grid, turned back to upright, is the painting frame of the result).
    pixel_mm : float
        Grid pitch of every scan, mm (recorded in the result).
    margin_px : int
        The common region (measured in every scan) is eroded by this many pixels,
        away from the edges where infill and resampling see less of the painting.
    region : (rows, cols) bool, optional
        A sample region on the reference grid (upright), like the paper's.
    subpixel : bool
        See ``align_scan``.
    low_percentile, high_percentile : float
        Ends of the common range of the explicit min–max normalisation (0 and 100,
        the paper's: the minimum and maximum measured gloss over all scans), taken
        over the region's unmasked pixels of every scan; values beyond are clipped.

    Returns
    -------
    RotationConsistency
    """
    rots = [s.rotation_deg for s in scans]
    if len(scans) < 2 or len(set(rots)) != len(rots):
        raise RotationConsistencyError(f"need two or more distinct rotations, got {rots}")
    ref = scans[0]
    ref_feat = np.stack([to_painting_frame(f, ref.rotation_deg) for f in ref.features])
    shape = (int(ref_feat.shape[1]), int(ref_feat.shape[2]))
    if region is not None and region.shape != shape:
        raise RotationConsistencyError(f"region is {region.shape}, the reference grid {shape}")
    ref_valid = to_painting_frame(ref.measured, ref.rotation_deg)
    regs: dict[int, Registration] = {}
    aligned: dict[int, tuple[F32, BoolArray, BoolArray]] = {}
    for s in scans:
        if s is ref:
            reg = Registration((0.0, 0.0), 1.0)
        else:
            feat = np.stack([to_painting_frame(f, s.rotation_deg) for f in s.features])
            reg = register_translation(
                ref_feat, ref_valid, feat, to_painting_frame(s.measured, s.rotation_deg)
            )
        regs[s.rotation_deg] = reg
        aligned[s.rotation_deg] = align_scan(s, reg, shape, subpixel=subpixel)
    common = np.logical_and.reduce([m for _, _, m in aligned.values()])
    common = _erode(common, margin_px)
    if region is not None:
        common &= region
    if not common.any():
        raise RotationConsistencyError("the scans have no measured pixels in common")
    ranged = np.concatenate([g[common & ~k] for g, k, _ in aligned.values()])
    if ranged.size == 0:
        raise RotationConsistencyError("every common pixel is masked in some scan")
    lo, hi = (float(v) for v in np.percentile(ranged, [low_percentile, high_percentile]))
    span = hi - lo if hi > lo else 1.0

    def scaled(g: F32) -> F32:
        return np.asarray(np.clip((g - lo) / span, 0.0, 1.0) * 100.0, np.float32)

    pairs = []
    for a_deg, b_deg in PAPER_PAIRS:
        if a_deg not in aligned or b_deg not in aligned:
            continue
        (ga, ka, _), (gb, kb, _) = aligned[a_deg], aligned[b_deg]
        diff = scaled(ga) - scaled(gb)
        either = ka | kb
        pairs.append(
            PairDifference(
                a_deg=a_deg,
                b_deg=b_deg,
                unmasked=_stats(diff[common & ~either]),
                masked=_stats(diff[common & either]),
                all=_stats(diff[common]),
            )
        )
    return RotationConsistency(
        pairs=tuple(pairs),
        registrations=regs,
        gloss_range=(lo, hi),
        region_px=int(common.sum()),
        pixel_mm=pixel_mm,
        spread_pct={r: float(scaled(g)[common & ~k].std()) for r, (g, k, _) in aligned.items()},
    )


def region_px_from_mm(
    shape: tuple[int, int], pixel_mm: float, box_mm: tuple[float, float, float, float]
) -> BoolArray:
    """A rectangular sample region: ``box_mm`` = (x0, y0, x1, y1), mm from pixel (0, 0)'s corner.

    Parameters
    ----------
    shape : (rows, cols)
    pixel_mm : grid pitch, mm
    box_mm : left, top, right, bottom, mm (x along columns, y along rows)

    Returns
    -------
    (rows, cols) bool
    """
    x0, y0, x1, y1 = box_mm
    if not (x1 > x0 and y1 > y0):
        raise RotationConsistencyError(f"region {box_mm} mm: need x0 < x1 and y0 < y1")
    out = np.zeros(shape, bool)
    c0, c1 = max(0, math.floor(x0 / pixel_mm)), min(shape[1], math.ceil(x1 / pixel_mm))
    r0, r1 = max(0, math.floor(y0 / pixel_mm)), min(shape[0], math.ceil(y1 / pixel_mm))
    out[r0:r1, c0:c1] = True
    return out
