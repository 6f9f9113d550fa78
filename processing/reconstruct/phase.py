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
U16 = npt.NDArray[np.uint16]

#: Pixels per block of rows read from the memory-mapped frames: the float32 working
#: set of a block stays in the CPU cache.
BLOCK_PIXELS = 131072

#: (p, q) of the moments Σ cos^p δ sin^q δ a bracket's frames need for σ_φ.
MOMENTS = ((2, 0), (1, 1), (3, 0), (2, 1), (1, 2), (0, 3))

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
    valid : bool, modulation high enough and no frame saturated (with a bracket: in
        every exposure)
    exposure_index : uint8 or None, the shortest exposure any of the pixel's frames
        used (index into the exposure sets of ``wrapped_phase_bracketed``: the one
        exposure used where all N frames share one; None with a single exposure)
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

    The bracket is merged per frame: frame k of a pixel is the longest exposure
    whose frame k is below ``saturation_dn`` there, in base units
    ``(I − black) / multiplier``, and the N-step sums are taken over the merged
    frames. A pixel is invalid by saturation only where some frame saturates in
    every exposure. The frames then carry unequal noise, ``var_k`` (shot, read and
    quantisation noise of the exposure frame k used, in base units, the shot noise
    at the frame's fitted level ``A + (2/N)(c cos δ_k + s sin δ_k)``), so σ_φ comes
    from ``Σ cos²δ_k var_k``, ``Σ sin²δ_k var_k`` and their covariance
    ``Σ cos δ_k sin δ_k var_k``. A pixel whose N frames all come from one exposure
    gets that set's phase and σ_φ to float rounding (on the full tile within 7e-6 rad
    and 1.1e-5 relative: the sums are taken in base units, not in the set's own
    codes); ``modulation_dn`` and ``offset_dn`` are in base units. The absolute
    modulation test ``B ≥ min_modulation_read_sigmas × σ_read`` reads the codes of
    the longest exposure that contributes a frame (where its noise floor is). The
    ratio and noise tests are as in ``wrapped_phase``. With one set this is
    ``wrapped_phase`` exactly (same bytes).

    Parameters
    ----------
    exposure_sets : sequence of (multiplier, N (H, W) uint16 frames)
        The base set first with multiplier 1, then each bracket with its exposure
        as a multiple of the base's (> 1, ascending; the frames' recorded exposure
        ratio); every set has the same N and shape. Memory maps are read a block
        of rows at a time, so the sets are never all in memory.
    black_level_dn, saturation_dn, gain_e_per_dn, read_noise_e,
    min_modulation_read_sigmas, min_modulation_ratio, max_sigma_rad
        As in ``wrapped_phase``.

    Returns
    -------
    WrappedPhase
        ``exposure_index`` (uint8, index into ``exposure_sets``: the shortest
        exposure any of the pixel's frames used) when there are several sets.
    """
    if not exposure_sets:
        raise FrameInputError("no fringe frames given")
    multipliers = [float(m) for m, _ in exposure_sets]
    if multipliers[0] != 1.0 or any(b <= a for a, b in pairwise(multipliers)):
        raise FrameInputError(f"exposure multipliers must start at 1 and ascend, got {multipliers}")
    n = len(exposure_sets[0][1])
    if n < 3:
        raise FrameInputError(f"phase shifting needs at least 3 frames, got {n}")
    if len(exposure_sets) > 1 and n > 8:
        raise FrameInputError(f"an exposure bracket takes at most 8 phase steps, got {n}")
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
    bracketed = len(exposure_sets) > 1
    out = WrappedPhase(
        phase=np.empty(shape, np.float32),
        modulation_dn=np.empty(shape, np.float32),
        offset_dn=np.empty(shape, np.float32),
        sigma_rad=np.empty(shape, np.float32),
        valid=np.empty(shape, bool),
        exposure_index=np.empty(shape, np.uint8) if bracketed else None,
    )
    deltas = 2.0 * np.pi * np.arange(n) / n
    cos_k = np.cos(deltas)
    sin_k = np.sin(deltas)
    g = np.float32(gain_e_per_dn)
    min_modulation_dn = np.float32(min_modulation_read_sigmas * read_noise_e / gain_e_per_dn)
    # Read + quantisation variance, DN² of any exposure's codes (1/12: rounding to whole DN,
    # it dominates where binned presets are dark).
    q = np.float32(read_noise_e**2 / gain_e_per_dn**2 + 1.0 / 12.0)
    block_rows = max(1, BLOCK_PIXELS // max(1, w))
    work = _Work(block_rows, w, len(exposure_sets) - 1) if bracketed else None
    for r0 in range(0, h, block_rows):
        r1 = min(h, r0 + block_rows)
        if work is not None:
            _bracket_block(
                out,
                r0,
                r1,
                exposure_sets,
                work,
                cos_k=cos_k,
                sin_k=sin_k,
                black_level_dn=black_level_dn,
                saturation_dn=saturation_dn,
                g=g,
                q=q,
                min_modulation_dn=min_modulation_dn,
                min_modulation_ratio=min_modulation_ratio,
                max_sigma_rad=max_sigma_rad,
            )
            continue
        c, s, a, brightest = _sums(exposure_sets[0][1], r0, r1, cos_k, sin_k, black_level_dn)
        # Not cv2.magnitude: its result depends on the buffers' alignment (1 ulp in ~3 px
        # per million, so a tile's maps differed from run to run); NumPy's is exact.
        b = c * c
        b += s * s
        np.sqrt(b, out=b)
        b *= np.float32(2.0 / n)
        var_i = (np.maximum(a, 0.0) * g + np.float32(read_noise_e**2)) / (g * g) + np.float32(
            1.0 / 12.0
        )
        # atan2(−s, c) = phase of (−c, s) − π; OpenCV's phase is within 2e-4 rad of atan2
        # (≤ 0.3 µm of height), 25 times faster than np.arctan2.
        out.phase[r0:r1] = cv2.phase(-c, s)
        out.phase[r0:r1] -= np.float32(np.pi)
        out.modulation_dn[r0:r1] = b
        out.offset_dn[r0:r1] = a
        sig = np.sqrt(var_i * np.float32(2.0 / n)) / np.maximum(b, 1e-3)
        out.sigma_rad[r0:r1] = sig
        out.valid[r0:r1] = (
            (b >= min_modulation_dn)
            & (sig <= max_sigma_rad)
            & (b >= min_modulation_ratio * np.maximum(a, 1e-3))
            & (brightest < saturation_dn)
        )
    return out


def _sums(
    frames: Sequence[U16],
    r0: int,
    r1: int,
    cos_k: npt.NDArray[np.float64],
    sin_k: npt.NDArray[np.float64],
    black_level_dn: float,
) -> tuple[F32, F32, F32, U16]:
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


class _Work:
    """Float32 and byte buffers of one block of rows, reused by every block (a new
    temporary per operation costs its page faults again each block)."""

    def __init__(self, rows: int, w: int, brackets: int) -> None:
        self.f = np.empty((14 + len(MOMENTS) * brackets, rows, w), np.float32)
        self.u8 = np.empty((2 + 3 * brackets, rows, w), np.uint8)

    def f32(self, i: int, rows: int) -> F32:
        return self.f[i, :rows]

    def byte(self, i: int, rows: int) -> U8:
        return self.u8[i, :rows]


def _bracket_block(
    out: WrappedPhase,
    r0: int,
    r1: int,
    exposure_sets: Sequence[tuple[float, Sequence[U16]]],
    work: _Work,
    *,
    cos_k: npt.NDArray[np.float64],
    sin_k: npt.NDArray[np.float64],
    black_level_dn: float,
    saturation_dn: int,
    g: np.float32,
    q: np.float32,
    min_modulation_dn: np.float32,
    min_modulation_ratio: float,
    max_sigma_rad: float,
) -> None:
    """Rows r0:r1 merged per frame, then their phase, modulation, offset, σ_φ, validity
    and exposure index (base units: DN above black at the base exposure).

    Frame k is taken from the longest exposure whose frame k is unsaturated (the base
    where none is), as ``(I − black) / m``. Masks are OpenCV's 0/255 bytes: NumPy's
    masked copies branch per pixel, 40 times slower on a speckled mask.
    """
    n, rows, nb = len(cos_k), r1 - r0, len(exposure_sets) - 1
    c, s, a, top, v, x, z2, b, shot, var_c, var_s, cov, e, t = (
        work.f32(i, rows) for i in range(14)
    )
    # Per bracket j, Σ cos^p δ_k sin^q δ_k over the frames taken from it, (p, q) in MOMENTS.
    mom = [
        {pq: work.f32(14 + len(MOMENTS) * j + i, rows) for i, pq in enumerate(MOMENTS)}
        for j in range(nb)
    ]
    count = [work.byte(2 + j, rows) for j in range(nb)]  # how many frames from bracket j
    masks = [work.byte(2 + nb + j, rows) for j in range(nb)]
    codes = [work.byte(2 + 2 * nb + j, rows) for j in range(nb)]
    bit = work.byte(0, rows)  # free until the exposure index
    for buf in (c, s, a):
        buf.fill(0)
    for code in codes:
        code.fill(0)
    top.fill(-np.inf)  # the brightest merged frame
    black = np.float32(black_level_dn)
    for k in range(n):
        np.subtract(np.asarray(exposure_sets[0][1][k][r0:r1]), black, out=v)
        taken: U8 | None = None
        for j in range(nb, 0, -1):  # longest first: it wins
            m, frames = exposure_sets[j]
            block = np.asarray(frames[k][r0:r1])
            use = masks[j - 1]
            cv2.compare(block, float(saturation_dn), cv2.CMP_LT, dst=use)  # type: ignore[call-overload]
            if taken is not None:
                cv2.bitwise_and(use, cv2.bitwise_not(taken), dst=use)
                cv2.bitwise_or(taken, use, dst=taken)
            else:
                taken = use.copy() if nb > 1 else use
            np.subtract(block, black, out=x)
            x *= np.float32(1.0 / m)  # exact for power-of-two brackets (the scanners' ×8)
            cv2.copyTo(x, use, v)
            # Bit k of code_j: frame k came from bracket j (N ≤ 8).
            np.bitwise_and(use, np.uint8(1 << k), out=bit)
            np.bitwise_or(codes[j - 1], bit, out=codes[j - 1])
        np.maximum(top, v, out=top)
        cv2.scaleAdd(v, float(cos_k[k]), c, dst=c)
        if k:  # sin δ_0 = 0
            cv2.scaleAdd(v, float(sin_k[k]), s, dst=s)
        a += v
    a *= np.float32(1.0 / n)
    # The moments of the frames each bracket gave, by table from its code (OpenCV's LUT:
    # cheaper than adding each frame's constants under its mask).
    bits = (np.arange(256)[:, None] >> np.arange(n)) & 1  # (code, frame)
    for code, mj, cnt in zip(codes, mom, count, strict=True):
        for (pp, qq), dst in mj.items():
            table = (bits * (cos_k**pp * sin_k**qq)).sum(axis=1).astype(np.float32)
            cv2.LUT(code, table, dst=dst)
        cv2.LUT(code, bits.sum(axis=1).astype(np.uint8), dst=cnt)
    np.multiply(c, c, out=z2)
    np.multiply(s, s, out=t)
    z2 += t  # |Σ v_k e^{iδ_k}|² = (N B / 2)²
    np.sqrt(z2, out=b)
    b *= np.float32(2.0 / n)
    # Frame k's variance in base units, from its level L_k and the exposure m_k it came
    # from: (L_k m_k g + σ_read²) / (g m_k)² + 1/12 / m_k² = L_k / (g m_k) + q / m_k², with
    # the fitted L_k = A + (2/N)(c cos δ_k + s sin δ_k) (the saturating frames are the
    # bright ones: A alone underestimates the base frames' noise). Weighted sums over the
    # frames, Σ f_k / m_k = Σ_all f_k + Σ_j (1/m_j − 1) Σ_{k from j} f_k, reduce to
    # the moments Σ cos^p sin^q; A ≥ 0 as in wrapped_phase (where every frame shares one
    # exposure the level terms cancel for N = 4 and 6: wrapped_phase's σ).
    np.maximum(a, np.float32(0.0), out=shot)
    two_n = np.float32(2.0 / n)
    longest = x  # the longest multiplier any frame came from (reuses x)
    longest.fill(1.0)
    for dst, (p_a, p_c, p_s) in (
        (var_c, ((2, 0), (3, 0), (2, 1))),
        (var_s, ((0, 2), (1, 2), (0, 3))),
        (cov, ((1, 1), (2, 1), (1, 2))),
    ):
        full = {pq: np.float32(np.sum(cos_k ** pq[0] * sin_k ** pq[1])) for pq in (p_a, p_c, p_s)}
        # Σ_all f_k L_k / g + q Σ_all f_k
        np.multiply(shot, full[p_a], out=dst)
        cv2.scaleAdd(c, float(two_n * full[p_c]), dst, dst=dst)
        cv2.scaleAdd(s, float(two_n * full[p_s]), dst, dst=dst)
        np.multiply(dst, np.float32(1.0) / g, out=dst)
        np.add(dst, q * full[p_a], out=dst)
        for j in range(1, nb + 1):
            m, mj = exposure_sets[j][0], mom[j - 1]
            if p_a == (0, 2):  # Σ sin² = count − Σ cos²
                np.subtract(count[j - 1], mj[(2, 0)], out=e)
                f_a = e
            else:
                f_a = mj[p_a]
            np.multiply(shot, f_a, out=t)
            np.multiply(c, mj[p_c], out=v)  # v: free once merged
            cv2.scaleAdd(v, float(two_n), t, dst=t)
            np.multiply(s, mj[p_s], out=v)
            cv2.scaleAdd(v, float(two_n), t, dst=t)
            cv2.scaleAdd(t, float((1.0 / m - 1.0) / g), dst, dst=dst)
            cv2.scaleAdd(f_a, float(q * (1.0 / m**2 - 1.0)), dst, dst=dst)
    for j in range(1, nb + 1):
        m = exposure_sets[j][0]
        np.minimum(count[j - 1], 1, out=masks[j - 1])  # branch-free: ascending m, last wins
        np.multiply(masks[j - 1], np.float32(m), out=t)
        np.maximum(longest, t, out=longest)
    # φ = atan2(−s, c): dφ = (s dc − c ds) / |z|², so σ_φ² = (s² var_c + c² var_s
    # − 2 c s cov(c, s)) / |z|⁴ (|z| floored as wrapped_phase floors B at 1e-3); unequal
    # var_k make cov(c, s) = Σ cos δ_k sin δ_k var_k non-zero.
    np.multiply(s, s, out=t)
    var_c *= t
    np.multiply(c, c, out=t)
    var_s *= t
    var_c += var_s
    np.multiply(c, s, out=t)
    t *= cov
    t *= np.float32(2.0)
    var_c -= t
    np.maximum(var_c, np.float32(0.0), out=var_c)
    np.sqrt(var_c, out=var_c)
    np.maximum(z2, np.float32((1e-3 * n / 2.0) ** 2), out=z2)
    sig = var_c
    sig /= z2
    np.negative(c, out=t)
    phase = out.phase[r0:r1]
    phase[...] = cv2.phase(t, s)
    phase -= np.float32(np.pi)
    out.modulation_dn[r0:r1] = b
    out.offset_dn[r0:r1] = a
    out.sigma_rad[r0:r1] = sig
    valid = out.valid[r0:r1]
    np.multiply(b, longest, out=t)
    np.greater_equal(t, min_modulation_dn, out=valid)  # in the longest contributing codes
    valid &= sig <= max_sigma_rad
    np.maximum(a, np.float32(1e-3), out=t)
    t *= np.float32(min_modulation_ratio)
    valid &= b >= t
    # A bracket's frame is below (saturation − black) / m; only a saturated base frame
    # reaches saturation − black (whole codes: half a code of margin).
    valid &= top < np.float32(saturation_dn - black_level_dn - 0.5)
    # The shortest exposure any frame came from: the base if any frame is its, else the
    # shortest bracket that gave one (descending, branch-free).
    index = out.exposure_index
    assert index is not None
    shortest = index[r0:r1]
    shortest.fill(0)
    from_base = work.byte(0, rows)
    from_base.fill(n)
    has = work.byte(1, rows)
    for j in range(nb, 0, -1):
        from_base -= count[j - 1]
        np.minimum(count[j - 1], 1, out=has)
        shortest *= 1 - has
        shortest += has * np.uint8(j)
    shortest *= from_base == 0
