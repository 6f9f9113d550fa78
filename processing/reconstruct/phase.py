"""Wrapped phase, modulation and phase noise from N-step phase-shifted fringe frames.

The projected pattern is ``I_k = A + B cos(φ + 2π k / N)`` (``docs/virtual-rig.md``),
so ``Σ I_k cos(2πk/N) = N B cos(φ) / 2`` and ``Σ I_k sin(2πk/N) = −N B sin(φ) / 2``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import cv2
import numpy as np
import numpy.typing as npt

from processing.reconstruct.errors import FrameInputError

F32 = npt.NDArray[np.float32]
BoolArray = npt.NDArray[np.bool_]
U8 = npt.NDArray[np.uint8]

#: Pixels per block of rows read from the memory-mapped frames: the float32 working
#: set of a block stays in the CPU cache.
BLOCK_PIXELS = 131072

#: The modulation floor in read-noise σ: 2 DN on a D800E pixel (σ_read 3 e⁻ at
#: 2.75 e⁻/DN), the same signal-to-noise on a binned preset's codes.
MIN_MODULATION_READ_SIGMAS = 2.0 * 2.75 / 3.0


@dataclass(frozen=True, eq=False)
class WrappedPhase:
    """One fringe direction and frequency seen by one camera, (H, W) each, row = v, col = u.

    Attributes
    ----------
    phase : float32, radians in [−π, π)
    modulation_dn : float32, fringe amplitude B above black, DN
    offset_dn : float32, mean level A above black, DN
    sigma_rad : float32, standard deviation of ``phase`` from shot and read noise, radians
    valid : bool, modulation high enough and no frame saturated
    exposure_index : uint8 or None, the exposure each pixel used (index into the
        exposure sets of ``wrapped_phase_bracketed``; None with a single exposure)
    """

    phase: F32
    modulation_dn: F32
    offset_dn: F32
    sigma_rad: F32
    valid: BoolArray
    exposure_index: U8 | None = None


def wrapped_phase(
    frames: Sequence[npt.NDArray[np.uint16]],
    *,
    black_level_dn: float,
    saturation_dn: int,
    gain_e_per_dn: float,
    read_noise_e: float,
    min_modulation_read_sigmas: float = MIN_MODULATION_READ_SIGMAS,
    min_modulation_ratio: float = 0.1,
    max_sigma_rad: float = 0.5,
) -> WrappedPhase:
    """Wrapped phase of N equally phase-stepped frames (N ≥ 3).

    Parameters
    ----------
    frames : sequence of N (H, W) uint16 arrays
        Raw DN, frame k taken with the pattern shifted by 2πk/N; memory maps are
        read a block of rows at a time.
    black_level_dn : float
        Sensor black level subtracted from every frame, DN (the calibration's).
    saturation_dn : int
        A pixel reaching this code in any frame is invalid (the rig's ``sensor.max_dn``).
    gain_e_per_dn, read_noise_e : float
        Sensor gain and read noise, for the phase noise (shot + read); no
        defaults: the binned presets' codes are not the D800E's DN.
    min_modulation_read_sigmas, min_modulation_ratio, max_sigma_rad : float
        Validity: ``B ≥ min_modulation_read_sigmas × σ_read`` (σ_read the read noise
        in this sensor's codes, so the test means the same on a D800E pixel and on a
        binned preset's quarter-DN codes: 2 DN on the D800E),
        ``B / A ≥ min_modulation_ratio`` (fringes present, not washed out) and
        phase noise ``σ_φ ≤ max_sigma_rad`` (unwrappable).

    Returns
    -------
    WrappedPhase
        Phase noise is ``σ_φ = σ_I √(2/N) / B`` with ``σ_I² = (A g + σ_read²) / g² + 1/12`` DN²
        (shot, read and quantisation noise).
    """
    return wrapped_phase_bracketed(
        [(1.0, frames)],
        black_level_dn=black_level_dn,
        saturation_dn=saturation_dn,
        gain_e_per_dn=gain_e_per_dn,
        read_noise_e=read_noise_e,
        min_modulation_read_sigmas=min_modulation_read_sigmas,
        min_modulation_ratio=min_modulation_ratio,
        max_sigma_rad=max_sigma_rad,
    )


def wrapped_phase_bracketed(
    exposure_sets: Sequence[tuple[float, Sequence[npt.NDArray[np.uint16]]]],
    *,
    black_level_dn: float,
    saturation_dn: int,
    gain_e_per_dn: float,
    read_noise_e: float,
    min_modulation_read_sigmas: float = MIN_MODULATION_READ_SIGMAS,
    min_modulation_ratio: float = 0.1,
    max_sigma_rad: float = 0.5,
) -> WrappedPhase:
    """Wrapped phase of one fringe set taken at several exposures (an exposure bracket).

    Each pixel uses the longest exposure whose N frames are all below
    ``saturation_dn`` (the base exposure where every one saturates: invalid).
    Its phase and phase noise are that exposure's; ``modulation_dn`` and
    ``offset_dn`` are scaled to the base exposure. The absolute modulation test
    ``B ≥ min_modulation_read_sigmas × σ_read`` reads the codes of the exposure used (where its
    noise floor is); the ratio and noise tests are exposure-independent and
    exposure-dependent respectively, as in ``wrapped_phase``. With one set
    this is ``wrapped_phase`` exactly (same bytes).

    Parameters
    ----------
    exposure_sets : sequence of (multiplier, N (H, W) uint16 frames)
        The base set first with multiplier 1, then each bracket with its exposure
        as a multiple of the base's (> 1, ascending); every set has the same N
        and shape. Memory maps are read a block of rows at a time, so the sets
        are never all in memory.
    black_level_dn, saturation_dn, gain_e_per_dn, read_noise_e,
    min_modulation_read_sigmas, min_modulation_ratio, max_sigma_rad
        As in ``wrapped_phase``.

    Returns
    -------
    WrappedPhase
        ``exposure_index`` (uint8, index into ``exposure_sets``) when there are
        several sets.
    """
    if not exposure_sets:
        raise FrameInputError("no fringe frames given")
    multipliers = [float(m) for m, _ in exposure_sets]
    if multipliers[0] != 1.0 or any(b <= a for a, b in pairwise(multipliers)):
        raise FrameInputError(f"exposure multipliers must start at 1 and ascend, got {multipliers}")
    n = len(exposure_sets[0][1])
    if n < 3:
        raise FrameInputError(f"phase shifting needs at least 3 frames, got {n}")
    shape = exposure_sets[0][1][0].shape
    for j, (m, frames) in enumerate(exposure_sets):
        tag = "" if j == 0 else f" (bracket x{m:g})"
        if len(frames) != n:
            raise FrameInputError(f"fringe set{tag} has {len(frames)} frames, the base has {n}")
        for k, f in enumerate(frames):
            if f.shape != shape or f.ndim != 2:
                raise FrameInputError(
                    f"fringe frame {k}{tag} has shape {f.shape}, frame 0 has {shape}"
                )
            if f.dtype != np.uint16:
                raise FrameInputError(f"fringe frame {k}{tag} has dtype {f.dtype}, expected uint16")
    h, w = shape
    out = WrappedPhase(
        phase=np.empty(shape, np.float32),
        modulation_dn=np.empty(shape, np.float32),
        offset_dn=np.empty(shape, np.float32),
        sigma_rad=np.empty(shape, np.float32),
        valid=np.empty(shape, bool),
        exposure_index=np.zeros(shape, np.uint8) if len(exposure_sets) > 1 else None,
    )
    deltas = 2.0 * np.pi * np.arange(n) / n
    cos_k = np.cos(deltas)
    sin_k = np.sin(deltas)
    g = np.float32(gain_e_per_dn)
    min_modulation_dn = np.float32(min_modulation_read_sigmas * read_noise_e / gain_e_per_dn)
    block_rows = max(1, BLOCK_PIXELS // max(1, w))
    for r0 in range(0, h, block_rows):
        r1 = min(h, r0 + block_rows)
        c, s, a, brightest = _sums(exposure_sets[0][1], r0, r1, cos_k, sin_k, black_level_dn)
        scale = None
        if len(exposure_sets) > 1:
            index = out.exposure_index[r0:r1] if out.exposure_index is not None else None
            assert index is not None
            c, s, a, brightest, scale = _fuse(
                (c, s, a, brightest),
                [(m, _sums(f, r0, r1, cos_k, sin_k, black_level_dn)) for m, f in exposure_sets[1:]],
                saturation_dn,
                index,
            )
        # Not cv2.magnitude: its result depends on the buffers' alignment (1 ulp in ~3 px
        # per million, so a tile's maps differed from run to run); NumPy's is exact.
        b = c * c
        b += s * s
        np.sqrt(b, out=b)
        b *= np.float32(2.0 / n)
        # + 1/12 DN²: rounding to whole DN (it dominates where binned presets are dark).
        var_i = (np.maximum(a, 0.0) * g + np.float32(read_noise_e**2)) / (g * g) + np.float32(
            1.0 / 12.0
        )
        # atan2(−s, c) = phase of (−c, s) − π; OpenCV's phase is within 2e-4 rad of atan2
        # (≤ 0.3 µm of height), 25 times faster than np.arctan2.
        out.phase[r0:r1] = cv2.phase(-c, s)
        out.phase[r0:r1] -= np.float32(np.pi)
        out.modulation_dn[r0:r1] = b if scale is None else b * scale
        out.offset_dn[r0:r1] = a if scale is None else a * scale
        sig = np.sqrt(var_i * np.float32(2.0 / n)) / np.maximum(b, 1e-3)
        out.sigma_rad[r0:r1] = sig
        out.valid[r0:r1] = (
            (b >= min_modulation_dn)
            & (sig <= max_sigma_rad)
            & (b >= min_modulation_ratio * np.maximum(a, 1e-3))
            & (brightest < saturation_dn)
        )
    return out


_Sums = tuple[F32, F32, F32, npt.NDArray[np.uint16]]


def _sums(
    frames: Sequence[npt.NDArray[np.uint16]],
    r0: int,
    r1: int,
    cos_k: npt.NDArray[np.float64],
    sin_k: npt.NDArray[np.float64],
    black_level_dn: float,
) -> _Sums:
    """Rows r0:r1 of Σ I cos δ, Σ I sin δ, mean level above black (DN) and the brightest code."""
    n = len(frames)
    w = frames[0].shape[1]
    c = np.zeros((r1 - r0, w), np.float32)
    s = np.zeros_like(c)
    a = np.zeros_like(c)
    brightest = np.zeros(c.shape, np.uint16)
    i = np.empty_like(c)  # one float32 buffer for every frame: no allocation per frame
    for k, f in enumerate(frames):
        block = np.asarray(f[r0:r1])
        np.maximum(brightest, block, out=brightest)
        np.copyto(i, block)
        cv2.scaleAdd(i, float(cos_k[k]), c, dst=c)
        if k:  # sin δ_0 = 0
            cv2.scaleAdd(i, float(sin_k[k]), s, dst=s)
        a += i
    # Σ cos δ_k = Σ sin δ_k = 0: the black level cancels from c and s, only A needs it.
    a *= np.float32(1.0 / n)
    a -= np.float32(black_level_dn)
    return c, s, a, brightest


def _fuse(
    base: _Sums, brackets: Sequence[tuple[float, _Sums]], saturation_dn: int, index: U8
) -> tuple[F32, F32, F32, npt.NDArray[np.uint16], F32]:
    """Per pixel, the sums of the longest unsaturated exposure, and 1 / its multiplier.

    ``brackets`` in ascending exposure; ``index`` (rows of the block) receives the
    exposure used (0 = base).
    """
    c, s, a, brightest = base
    scale = np.ones(c.shape, np.float32)
    for j, (m, (cj, sj, aj, bj)) in enumerate(brackets, start=1):
        use = bj < saturation_dn  # a longer set overrides the shorter ones where unsaturated
        for dst, src in ((c, cj), (s, sj), (a, aj), (brightest, bj)):
            np.copyto(dst, src, where=use)
        scale[use] = np.float32(1.0 / m)
        index[use] = j
    return c, s, a, brightest, scale
