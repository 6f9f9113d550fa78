"""Wrapped phase, modulation and phase noise from N-step phase-shifted fringe frames.

The projected pattern is ``I_k = A + B cos(φ + 2π k / N)`` (``docs/virtual-rig.md``),
so ``Σ I_k cos(2πk/N) = N B cos(φ) / 2`` and ``Σ I_k sin(2πk/N) = −N B sin(φ) / 2``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from processing.reconstruct.errors import FrameInputError
from processing.reconstruct.fma import fma32
from processing.reconstruct.jit import kernel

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
    if bracketed:
        _bracketed(
            out,
            exposure_sets,
            block_rows,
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
        return out
    for r0 in range(0, h, block_rows):
        r1 = min(h, r0 + block_rows)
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


def _bracketed(
    out: WrappedPhase,
    exposure_sets: Sequence[tuple[float, Sequence[U16]]],
    block_rows: int,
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
    """The bracket merged per frame, then phase, modulation, offset, σ_φ, validity and
    exposure index (base units: DN above black at the base exposure), into ``out``.

    Frame k is taken from the longest exposure whose frame k is unsaturated (the base
    where none is), as ``(I − black) / m``. ``_bracket_kernel`` does it a row at a time
    (each frame's row read once); the constants are prepared here in float32 as the
    kernel's arithmetic needs them.
    """
    n = len(cos_k)
    h, w = out.phase.shape
    # Frame k of set j at index j N + k; C-contiguous 2-D views (memory maps are not read).
    frames = tuple(np.ascontiguousarray(f) for _, fs in exposure_sets for f in fs)
    mult = np.array([m for m, _ in exposure_sets], np.float64)
    # Per bracket, Σ cos^p δ_k sin^q δ_k over the frames its code (bit k: frame k came
    # from it) names, (p, q) in MOMENTS, and the code's frame count.
    bits = (np.arange(256)[:, None] >> np.arange(n)) & 1  # (code, frame)
    mom = np.array([(bits * (cos_k**pp * sin_k**qq)).sum(axis=1) for pp, qq in MOMENTS], np.float32)
    count = bits.sum(axis=1).astype(np.uint8)
    # Frame k's variance in base units, from its level L_k and the exposure m_k it came
    # from: (L_k m_k g + σ_read²) / (g m_k)² + 1/12 / m_k² = L_k / (g m_k) + q / m_k², with
    # the fitted L_k = A + (2/N)(c cos δ_k + s sin δ_k) (the saturating frames are the
    # bright ones: A alone underestimates the base frames' noise). Weighted sums over the
    # frames, Σ f_k / m_k = Σ_all f_k + Σ_j (1/m_j − 1) Σ_{k from j} f_k, reduce to
    # the moments Σ cos^p sin^q; A ≥ 0 as in wrapped_phase (where every frame shares one
    # exposure the level terms cancel for N = 4 and 6: wrapped_phase's σ).
    # Per sum (var_c, var_s, cov): the MOMENTS indices of (f_a, f_c, f_s) (−1: Σ sin² =
    # count − Σ cos²) and the all-frame constants Σ f_a, 2/N Σ f_c, 2/N Σ f_s, q Σ f_a.
    two_n = np.float32(2.0 / n)
    terms = (((2, 0), (3, 0), (2, 1)), ((0, 2), (1, 2), (0, 3)), ((1, 1), (2, 1), (1, 2)))
    index = {pq: i for i, pq in enumerate(MOMENTS)} | {(0, 2): -1}
    which = np.array([[index[pq] for pq in t] for t in terms], np.int64)
    full_c = np.empty((3, 4), np.float32)
    for i, (p_a, p_c, p_s) in enumerate(terms):
        full = {pq: np.float32(np.sum(cos_k ** pq[0] * sin_k ** pq[1])) for pq in (p_a, p_c, p_s)}
        full_c[i] = (full[p_a], two_n * full[p_c], two_n * full[p_s], q * full[p_a])
    # Per bracket: (1/m − 1)/g and q (1/m² − 1), the weights of its frames' sums.
    bracket_c = np.array(
        [[(1.0 / m - 1.0) / g, q * (1.0 / m**2 - 1.0)] for m in mult[1:]], np.float32
    )
    index_out = out.exposure_index
    assert index_out is not None
    neg_c = np.empty((block_rows, w), np.float32)  # −Σ v cos δ and Σ v sin δ of a block
    sin_sum = np.empty_like(neg_c)
    for r0 in range(0, h, block_rows):
        r1 = min(h, r0 + block_rows)
        _bracket_kernel(
            frames,
            n,
            r0,
            r1,
            cos_k.astype(np.float32),
            sin_k.astype(np.float32),
            (1.0 / mult).astype(np.float32),
            mult.astype(np.float32),
            mom,
            count,
            which,
            full_c,
            bracket_c,
            np.float32(black_level_dn),
            saturation_dn,
            np.float32(1.0) / g,
            two_n,
            np.float32((1e-3 * n / 2.0) ** 2),
            min_modulation_dn,
            np.float32(min_modulation_ratio),
            np.float32(max_sigma_rad),
            np.float32(saturation_dn - black_level_dn - 0.5),
            neg_c,
            sin_sum,
            out.modulation_dn,
            out.offset_dn,
            out.sigma_rad,
            out.valid,
            index_out,
        )
        # φ = atan2(−s, c) = phase of (−c, s) − π (OpenCV's phase: as in wrapped_phase).
        phase = out.phase[r0:r1]
        phase[...] = cv2.phase(neg_c[: r1 - r0], sin_sum[: r1 - r0])
        phase -= np.float32(np.pi)


@kernel
def _bracket_kernel(
    frames: Any,
    n: int,
    r0: int,
    r1: int,
    cos_k: Any,
    sin_k: Any,
    inv_m: Any,
    mult: Any,
    mom: Any,
    count: Any,
    which: Any,
    full_c: Any,
    bracket_c: Any,
    black: np.float32,
    saturation_dn: int,
    inv_g: np.float32,
    two_n: np.float32,
    z2_floor: np.float32,
    min_modulation_dn: np.float32,
    min_modulation_ratio: np.float32,
    max_sigma_rad: np.float32,
    top_limit: np.float32,
    neg_c: Any,
    sin_sum: Any,
    modulation: Any,
    offset: Any,
    sigma: Any,
    valid: Any,
    exposure_index: Any,
) -> None:
    """Rows r0:r1 of ``wrapped_phase_bracketed`` (``frames[j N + k]``: frame k of set j),
    except the phase: −c and s go to rows 0:r1−r0 of ``neg_c`` and ``sin_sum``.

    A row at a time, loops over its pixels inside (no branches: LLVM vectorises them).
    The float32 operations and their order are those of the former OpenCV/NumPy block
    form (``cv2.scaleAdd`` is a fused multiply-add), so the outputs are its bits.
    """
    nb = len(frames) // n - 1
    w = frames[0].shape[1]
    c = np.empty(w, np.float32)
    s = np.empty(w, np.float32)
    a = np.empty(w, np.float32)
    top = np.empty(w, np.float32)
    v = np.empty(w, np.float32)
    taken = np.empty(w, np.bool_)
    codes = np.empty((max(nb, 1), w), np.uint8)
    shot = np.empty(w, np.float32)
    var = np.empty((3, w), np.float32)  # var_c, var_s, cov
    longest = np.empty(w, np.float32)
    from_base = np.empty(w, np.int64)
    shortest = np.empty(w, np.uint8)
    zero = np.float32(0.0)
    for r in range(r0, r1):
        c[:] = 0.0
        s[:] = 0.0
        a[:] = 0.0
        top[:] = -np.inf  # the brightest merged frame
        codes[:] = 0
        for k in range(n):
            base = frames[k][r]  # row views: 1-D loops vectorise better
            for i in range(w):
                v[i] = np.float32(base[i]) - black
            taken[:] = False
            for j in range(nb, 0, -1):  # longest first: it wins
                fr = frames[j * n + k][r]
                inv = inv_m[j]
                bit = np.uint8(1 << k)  # bit k of code_j: frame k came from bracket j
                code = codes[j - 1]
                for i in range(w):
                    x = fr[i]
                    use = (x < saturation_dn) & ~taken[i]
                    taken[i] |= use
                    # exact for power-of-two brackets (the scanners' ×8)
                    v[i] = ((np.float32(x) - black) * inv) if use else v[i]
                    code[i] |= bit if use else np.uint8(0)
            ck, sk = cos_k[k], sin_k[k]
            for i in range(w):
                top[i] = max(top[i], v[i])
                c[i] = fma32(v[i], ck, c[i])
                a[i] += v[i]
            if k:  # sin δ_0 = 0
                for i in range(w):
                    s[i] = fma32(v[i], sk, s[i])
        rr = r - r0
        for i in range(w):
            a[i] *= np.float32(1.0 / n)
            shot[i] = max(a[i], zero)
        for t in range(3):
            f0, f1, f2, f3 = full_c[t, 0], full_c[t, 1], full_c[t, 2], full_c[t, 3]
            d = var[t]
            for i in range(w):
                e = fma32(s[i], f2, fma32(c[i], f1, shot[i] * f0))
                d[i] = e * inv_g + f3
            ia, ic, i_s = which[t, 0], which[t, 1], which[t, 2]
            for j in range(1, nb + 1):
                code = codes[j - 1]
                w_m, w_q = bracket_c[j - 1, 0], bracket_c[j - 1, 1]
                for i in range(w):
                    ki = code[i]
                    # Σ sin² = count − Σ cos² (ia < 0)
                    f_a = (np.float32(count[ki]) - mom[0, ki]) if ia < 0 else mom[ia, ki]
                    e = shot[i] * f_a
                    e = fma32(c[i] * mom[ic, ki], two_n, e)
                    e = fma32(s[i] * mom[i_s, ki], two_n, e)
                    d[i] = fma32(f_a, w_q, fma32(e, w_m, d[i]))
        # The longest multiplier any frame came from, and the shortest exposure any frame
        # came from (the base if any frame is its).
        longest[:] = 1.0
        from_base[:] = n
        shortest[:] = 0
        for j in range(nb, 0, -1):
            code = codes[j - 1]
            m = mult[j]
            for i in range(w):
                cnt = count[code[i]]
                has = min(cnt, 1)
                from_base[i] -= cnt
                longest[i] = max(longest[i], np.float32(has) * m)
                shortest[i] = j if has else shortest[i]
        o_nc, o_ss, o_mod, o_off = neg_c[rr], sin_sum[rr], modulation[r], offset[r]
        o_sig, o_val, o_idx = sigma[r], valid[r], exposure_index[r]
        for i in range(w):
            ci, si = c[i], s[i]
            z2 = ci * ci + si * si  # |Σ v_k e^{iδ_k}|² = (N B / 2)²
            b = np.sqrt(z2) * two_n
            # φ = atan2(−s, c): dφ = (s dc − c ds) / |z|², so σ_φ² = (s² var_c + c² var_s
            # − 2 c s cov(c, s)) / |z|⁴ (|z| floored as wrapped_phase floors B at 1e-3);
            # unequal var_k make cov(c, s) = Σ cos δ_k sin δ_k var_k non-zero.
            num = var[0, i] * (si * si) + var[1, i] * (ci * ci)
            num -= ci * si * var[2, i] * np.float32(2.0)
            sig = np.sqrt(max(num, zero)) / max(z2, z2_floor)
            o_nc[i] = -ci
            o_ss[i] = si
            o_mod[i] = b
            o_off[i] = a[i]
            o_sig[i] = sig
            # The modulation floor in the longest contributing exposure's codes. A
            # bracket's frame is below (saturation − black) / m; only a saturated base
            # frame reaches saturation − black (whole codes: half a code of margin).
            o_val[i] = (
                (b * longest[i] >= min_modulation_dn)
                & (sig <= max_sigma_rad)
                & (b >= max(a[i], np.float32(1e-3)) * min_modulation_ratio)
                & (top[i] < top_limit)
            )
            o_idx[i] = shortest[i] if from_base[i] == 0 else 0
