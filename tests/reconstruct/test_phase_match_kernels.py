"""The phase step's, the phase smoothing's and the dense matching's Numba kernels give
their former OpenCV/NumPy forms' bits: the bracket merge (``_bracket_kernel``), the
weighted smoothing's element-wise passes, the Newton matching (``_match_kernel``) and
its bilinear read (``cv2.remap``'s, fused multiply-adds)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import pytest

from processing.reconstruct import phase as phase_module
from processing.reconstruct.phase import (
    BLOCK_PIXELS,
    MOMENTS,
    WrappedPhase,
    wrapped_phase_bracketed,
)
from processing.reconstruct.smoothing import _gauss, exact_median, keep_or_nan, smooth_weighted
from processing.reconstruct.stereo import PhaseMaps, _bilinear_kernel, match_by_phase, phase_maps
from processing.reconstruct.threads import run_strips
from processing.reconstruct.unwrap import (
    TWO_PI,
    coarse_unwrap,
    fix_fringe_order,
    fringe_order_shifts,
    spatial_unwrap,
)

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
I32 = npt.NDArray[np.int32]
BoolArray = npt.NDArray[np.bool_]
U8 = npt.NDArray[np.uint8]
U16 = npt.NDArray[np.uint16]
BLACK, GAIN, READ, SAT = 600.0, 2.75, 3.0, 16383


# --- the former forms, verbatim but for names (references) ---------------------------


def _bracketed_reference(
    out: WrappedPhase,
    exposure_sets: Sequence[tuple[float, Sequence[U16]]],
    block_rows: int,
    **constants: Any,
) -> None:
    """The former block form of ``phase._bracketed`` (as of d76247f): one
    ``_bracket_block`` per block of rows, on buffers reused by every block."""
    h, w = out.phase.shape
    work = _Work(block_rows, w, len(exposure_sets) - 1)
    for r0 in range(0, h, block_rows):
        _bracket_block(out, r0, min(h, r0 + block_rows), exposure_sets, work, **constants)


def _bracket_reference(
    exposure_sets: Sequence[tuple[float, Sequence[U16]]], **kw: Any
) -> WrappedPhase:
    """``wrapped_phase_bracketed`` (its checks and constants) with the former block form
    in place of the kernel's driver ``phase._bracketed``."""
    assert len(exposure_sets) > 1  # the kernel is the bracketed path's
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(phase_module, "_bracketed", _bracketed_reference)
        return wrapped_phase_bracketed(exposure_sets, **kw)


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


def _remap(a: F32, u: F32, v: F32) -> F32:
    return np.asarray(
        cv2.remap(a, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan),
        np.float32,
    )


_ROW = 2048  # active pixels are remapped as (N / _ROW, _ROW) images (OpenCV: sides < 32767)


def _match_reference(
    left_h: F32,
    left_v: F32,
    right: PhaseMaps,
    guess_u: F32,
    guess_v: F32,
    *,
    iterations: int = 8,
    tolerance_px: float = 0.05,
    converged_px: float = 1e-3,
    max_step_px: float = 50.0,
) -> tuple[F32, F32, BoolArray, BoolArray, F32]:
    """The former packed form: a ``cv2.remap`` pass per Newton iteration."""
    shape = left_h.shape
    u = guess_u.astype(np.float32, copy=True).reshape(-1)
    v = guess_v.astype(np.float32, copy=True).reshape(-1)
    th, tv = left_h.reshape(-1), left_v.reshape(-1)
    todo = np.flatnonzero(np.isfinite(th) & np.isfinite(tv))
    conv = np.zeros(u.size, bool)
    lim = np.float32(max_step_px)
    # The active pixels' state is kept packed (index ``act``), and written back as they
    # stop: the same arithmetic as on the full arrays, without gathers and scatters.
    act = todo
    ua, va, tha, tva = u[act], v[act], th[act], tv[act]
    prev = np.full(act.size, np.inf, np.float32)  # residual before the last step
    su = np.zeros(act.size, np.float32)  # the last step taken
    sv = np.zeros(act.size, np.float32)
    for _ in range(iterations):
        if act.size == 0:
            break
        pu, pv = _pack(ua), _pack(va)
        n = act.size
        rh = _remap(right.x_h, pu, pv).reshape(-1)[:n] - tha
        rv = _remap(right.x_v, pu, pv).reshape(-1)[:n] - tva
        norm = np.abs(rh) + np.abs(rv)
        # Damping: a step that made the residual grow is halved (and judged again next time).
        worse = ~(norm <= prev) & np.isfinite(prev)  # NaN: stepped off the maps
        j = _remap(right.jacobian, pu, pv).reshape(-1, 4)[:n]
        a, b, c, d = j[:, 0], j[:, 1], j[:, 2], j[:, 3]
        det = a * d - b * c
        det = np.where(np.abs(det) > 1e-8, det, np.float32(np.nan))
        du = np.clip((b * rv - d * rh) / det, -lim, lim)
        dv = np.clip((c * rh - a * rv) / det, -lim, lim)
        finite = np.isfinite(du) & np.isfinite(dv)
        lost = ~worse & ~finite  # outside the maps: give up
        step = ~worse & finite
        # Selections by np.where, not masked assignment (same values, no scatter):
        # a worse pixel steps back by half its last step, a fresh one takes (du, dv),
        # a lost one stays where it is (+ 0).
        prev = np.where(step, norm, prev)
        half_u, half_v = su * np.float32(0.5), sv * np.float32(0.5)
        zero = np.float32(0.0)
        ua += np.where(worse, -half_u, np.where(finite, du, zero))
        va += np.where(worse, -half_v, np.where(finite, dv, zero))
        su = np.where(worse, half_u, du)
        sv = np.where(worse, half_v, dv)
        small = (np.abs(su) < converged_px) & (np.abs(sv) < converged_px) & ~lost
        conv[act[small]] = True
        stop = small | lost
        if stop.any():
            done = np.flatnonzero(stop)
            u[act[done]], v[act[done]] = ua[done], va[done]
            go = np.flatnonzero(~stop)
            act, ua, va, tha, tva = act[go], ua[go], va[go], tha[go], tva[go]
            prev, su, sv = prev[go], su[go], sv[go]
    u[act], v[act] = ua, va
    res = np.full(u.size, np.nan, np.float32)
    if todo.size:
        pu, pv = _pack(u[todo]), _pack(v[todo])
        n = todo.size
        rh = _remap(right.x_h, pu, pv).reshape(-1)[:n] - th[todo]
        rv = _remap(right.x_v, pu, pv).reshape(-1)[:n] - tv[todo]
        res[todo] = np.maximum(np.abs(rh), np.abs(rv))
    ok = res < tolerance_px  # NaN: False
    return (
        u.reshape(shape),
        v.reshape(shape),
        ok.reshape(shape),
        conv.reshape(shape),
        res.reshape(shape),
    )


def _pack(x: F32) -> F32:
    """A 1-D coordinate list as a (ceil(N / _ROW), _ROW) float32 map, NaN-padded."""
    rows = max(1, -(-x.size // _ROW))
    out = np.full(rows * _ROW, np.nan, np.float32)
    out[: x.size] = x
    return out.reshape(rows, _ROW)


def _smooth_reference(values: F32, sigma: F32, *, sigma_px: float) -> tuple[F32, F32]:
    """The former NumPy form of ``smooth_weighted``."""
    if sigma_px <= 0:
        return values.copy(), sigma.copy()
    ok = np.isfinite(values) & np.isfinite(sigma) & (sigma > 0)
    w = np.where(ok, 1.0 / np.maximum(sigma, 1e-12) ** 2, 0.0).astype(np.float32, copy=False)
    k = _gauss(sigma_px)
    k2 = k * k
    # Subtract a local reference first: projector coordinates are large, float32 sums lose bits.
    ref = np.float32(exact_median(values[ok])) if ok.any() else np.float32(0.0)
    v = np.where(ok, values - ref, 0.0).astype(np.float32, copy=False)
    v *= w
    num: F32 = np.asarray(
        cv2.sepFilter2D(v, cv2.CV_32F, k, k, borderType=cv2.BORDER_CONSTANT), np.float32
    )
    del v
    den: F32 = np.asarray(
        cv2.sepFilter2D(w, cv2.CV_32F, k, k, borderType=cv2.BORDER_CONSTANT), np.float32
    )
    den2: F32 = np.asarray(
        cv2.sepFilter2D(w, cv2.CV_32F, k2, k2, borderType=cv2.BORDER_CONSTANT), np.float32
    )
    del w
    np.maximum(den, np.float32(1e-30), out=den)
    num /= den
    num += ref
    out = np.where(ok, num, np.float32(np.nan))
    np.sqrt(den2, out=den2)
    den2 /= den
    sig = np.where(ok, den2, np.float32(np.nan))
    return out, sig


def _apply_coarse_orders_reference(
    phase: F32, valid: BoolArray, near_cols: F32, lab_cols: I32, rr: npt.NDArray[np.intp]
) -> tuple[F32, I32]:
    """The former NumPy form of ``spatial_unwrap``'s full-resolution step."""
    h, w = phase.shape
    out = np.empty((h, w), np.float32)
    labels = np.empty((h, w), np.int32)
    for r0 in range(0, h, 64):  # strips: no full-size temporaries
        rows = rr[r0 : r0 + 64]
        near, lab = near_cols[rows], lab_cols[rows]
        ph = phase[r0 : r0 + 64]
        ok = valid[r0 : r0 + 64] & (lab > 0)
        order = np.round((near - ph) / TWO_PI)
        out[r0 : r0 + 64] = keep_or_nan(ph + TWO_PI * order, ok)
        labels[r0 : r0 + 64] = lab * ok
    return out, labels


def _apply_fringe_shifts_reference(
    ph: F32, labels: I32, shifts: dict[int, int], *, period_px: float
) -> F32:
    """The former NumPy form of ``fix_fringe_order``'s application of the voted shifts."""
    table = np.full(int(labels.max()) + 1, np.nan, np.float32)
    for k, v in shifts.items():
        table[k] = v
    out = (ph - TWO_PI * table[labels]) * np.float32(period_px / (2.0 * np.pi))
    return keep_or_nan(out, labels > 0)


def _phase_maps_reference(
    x_h: F32, x_v: F32, *, window_px: int = 7, block_rows: int = 64, threads: int = 1
) -> PhaseMaps:
    """The former NumPy/OpenCV form of ``phase_maps``."""
    if window_px < 1 or window_px % 2 == 0:
        raise ValueError(f"phase_maps: window_px must be an odd integer >= 1, got {window_px}")
    h, w = x_h.shape
    half = window_px // 2
    jac = np.empty((h, w, 4), np.float32)

    def block(r0: int) -> None:
        r1 = min(h, r0 + block_rows)
        a0, a1 = max(0, r0 - 1 - half), min(h, r1 + 1 + half)
        if a1 - a0 < 2:
            jac[r0:r1] = np.nan
            return
        gy_h, gx_h = np.gradient(x_h[a0:a1])
        gy_v, gx_v = np.gradient(x_v[a0:a1])
        g = np.stack([gx_h, gy_h, gx_v, gy_v], -1).astype(np.float32)
        if half:
            fin = np.isfinite(g)
            g[~fin] = 0.0
            k = (window_px, window_px)
            num = np.asarray(
                cv2.boxFilter(g, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT),
                np.float32,
            )
            cnt = np.asarray(
                cv2.boxFilter(
                    fin.astype(np.float32), -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT
                ),
                np.float32,
            )
            g = np.where(cnt >= 0.5 * window_px * window_px, num / np.maximum(cnt, 1.0), np.nan)
        jac[r0:r1] = g[r0 - a0 : r1 - a0]

    run_strips(block, range(0, h, block_rows), threads)
    return PhaseMaps(x_h, x_v, jac)


# --- the tests -----------------------------------------------------------------------


def _bracket_frames(
    multipliers: tuple[float, ...], n: int, shape: tuple[int, int], seed: int
) -> list[tuple[float, list[U16]]]:
    """Fringe sets over dark to saturating levels, with codes at 0, SAT − 1 and SAT."""
    rng = np.random.default_rng(seed)
    h, w = shape
    x = rng.uniform(0, 64, shape)
    a = np.geomspace(2.0, 9000.0, w)[None, :] * rng.uniform(0.5, 1.5, (h, 1))
    b = a * rng.uniform(0.0, 1.0, shape)
    sets = []
    for m in multipliers:
        frames = []
        for k in range(n):
            mean = m * (a + b * np.cos(2 * np.pi * x / 16 + 2 * np.pi * k / n))
            e = rng.poisson(np.maximum(mean, 0) * GAIN) + rng.normal(0, READ, shape)
            f = np.clip(np.round(e / GAIN + BLACK), 0, SAT).astype(np.uint16)
            spots = rng.random(shape)
            f[spots < 0.002] = 0  # below black
            f[(spots > 0.5) & (spots < 0.502)] = SAT - 1
            f[spots > 0.998] = SAT
            frames.append(f)
        sets.append((m, frames))
    return sets


FIELDS = ("phase", "modulation_dn", "offset_dn", "sigma_rad", "valid", "exposure_index")


@pytest.mark.parametrize(
    ("multipliers", "n", "w"),
    [
        ((1.0, 8.0), 6, 2000),  # the scanners' bracket; several row blocks
        ((1.0, 4.0, 8.0), 6, 301),
        ((1.0, 3.0), 4, 517),  # not a power of two: 1/m rounds
        ((1.0, 2.0, 4.0, 16.0), 8, 64),
        ((1.0, 8.0), 3, 999),
    ],
)
def test_bracket_kernel_gives_the_block_forms_bits(
    multipliers: tuple[float, ...], n: int, w: int
) -> None:
    h = 2 * (BLOCK_PIXELS // w) + 7 if w >= 2000 else 23
    sets = _bracket_frames(multipliers, n, (h, w), seed=n * w)
    kw: dict[str, Any] = dict(
        black_level_dn=BLACK, saturation_dn=SAT, gain_e_per_dn=GAIN, read_noise_e=READ
    )
    got, want = wrapped_phase_bracketed(sets, **kw), _bracket_reference(sets, **kw)
    for f in FIELDS:
        assert getattr(got, f).tobytes() == getattr(want, f).tobytes(), f
    # The inputs reach every case: invalid and valid, each exposure the shortest used.
    assert 0.05 < want.valid.mean() < 0.95
    assert want.exposure_index is not None
    assert set(np.unique(want.exposure_index).tolist()) == set(range(len(multipliers)))


def test_bracket_kernel_takes_the_thresholds_and_strided_frames() -> None:
    sets = _bracket_frames((1.0, 8.0), 6, (40, 300), seed=7)
    kw: dict[str, Any] = dict(
        black_level_dn=BLACK,
        saturation_dn=12000,  # frames at 12000 and above count as saturated
        gain_e_per_dn=GAIN,
        read_noise_e=READ,
        min_modulation_read_sigmas=5.0,
        min_modulation_ratio=0.3,
        max_sigma_rad=0.05,
    )
    want = _bracket_reference(sets, **kw)
    # The same frames as column-strided views (not C-contiguous) of wider arrays.
    strided = []
    for m, frames in sets:
        wide = [np.repeat(f, 2, axis=1) for f in frames]
        strided.append((m, [f[:, ::2] for f in wide]))
    assert not strided[0][1][0].flags.c_contiguous
    got = wrapped_phase_bracketed(strided, **kw)
    for f in FIELDS:
        assert getattr(got, f).tobytes() == getattr(want, f).tobytes(), f
    assert 0.05 < want.valid.mean() < 0.95


def _points_near_the_edges(h: int, w: int, size: int, rng: np.random.Generator) -> tuple[F32, F32]:
    """Coordinates inside, across and on the edges (W − 1, H − 1, −0, tiny negatives, NaN, inf)."""
    u = rng.uniform(-2, w + 1, size).astype(np.float32)
    v = rng.uniform(-2, h + 1, size).astype(np.float32)
    specials = np.array(
        [
            0.0,
            -0.0,
            -1e-7,
            w - 1,
            np.nextafter(np.float32(w - 1), 0),
            np.nan,
            np.inf,
            -np.inf,
            1e12,
        ],
        np.float32,
    )
    u[: specials.size * 50] = np.repeat(specials, 50)
    v[specials.size * 50 : specials.size * 100] = np.repeat(
        np.where(specials == w - 1, h - 1, specials), 50
    )
    return u, v


@pytest.mark.parametrize("channels", [1, 4])
def test_bilinear_read_is_cv2_remaps_bits(channels: int) -> None:
    # Each channel as cv2.remap reads its plane with a NaN border (a 4-channel remap's
    # scalar border would be (NaN, 0, 0, 0); the kernel's is NaN in every channel).
    rng = np.random.default_rng(channels)
    h, w = 37, 53
    img = (rng.normal(size=(h, w, channels)) * 100).astype(np.float32)
    img[rng.random((h, w)) < 0.03] = np.nan  # invalid map pixels
    u, v = _points_near_the_edges(h, w, 4096, rng)
    want = np.stack(
        [
            np.asarray(
                cv2.remap(
                    np.ascontiguousarray(img[..., ch]),
                    u.reshape(2, -1),
                    v.reshape(2, -1),
                    cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=np.nan,
                ),
                np.float32,
            ).reshape(-1)
            for ch in range(channels)
        ],
        axis=1,
    )
    points = zip(u, v, strict=True)
    got = np.array(
        [[_bilinear_kernel(img, ch, x, y) for ch in range(channels)] for x, y in points],
        np.float32,
    )
    assert got.tobytes() == want.tobytes()
    assert np.isnan(want).mean() > 0.1 and np.isfinite(want).mean() > 0.5


def _noisy_maps(h: int, w: int, rng: np.random.Generator) -> tuple[F32, F32]:
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
    x_h = 0.09 * uu + 0.004 * vv + 2e-5 * uu * vv + rng.normal(0, 0.09, uu.shape)
    x_v = -0.003 * uu + 0.09 * vv + 3e-5 * vv * vv + rng.normal(0, 0.09, uu.shape)
    x_h[rng.random(uu.shape) < 0.01] = np.nan
    x_v[100:120, 200:260] = np.nan  # an invalid patch
    return x_h.astype(np.float32), x_v.astype(np.float32)


@pytest.mark.parametrize("iterations", [3, 8, 20])
def test_match_kernel_gives_the_packed_forms_bits(iterations: int) -> None:
    rng = np.random.default_rng(iterations)
    h, w = 240, 400
    right = phase_maps(*_noisy_maps(h, w, rng))
    tu, tv = rng.uniform(-5, w + 5, (60, 333)), rng.uniform(-5, h + 5, (60, 333))
    lh = (0.09 * tu + 0.004 * tv + 2e-5 * tu * tv + rng.normal(0, 0.09, tu.shape)).astype(
        np.float32
    )
    lv = (-0.003 * tu + 0.09 * tv + 3e-5 * tv * tv).astype(np.float32)
    lh[rng.random(lh.shape) < 0.02] = np.nan  # skipped left pixels
    gu = (tu + rng.uniform(-8, 8, tu.shape)).astype(np.float32)
    gv = (tv + rng.uniform(-1, 1, tv.shape)).astype(np.float32)
    gu[0, :50] = np.nan  # no guess
    got = match_by_phase(lh, lv, right, gu, gv, iterations=iterations)
    want = _match_reference(lh, lv, right, gu, gv, iterations=iterations)
    for name, a, b in zip(
        ("u", "v", "ok", "converged", "residual_px"), _fields(got), want, strict=True
    ):
        assert a.tobytes() == b.tobytes(), name
    # Every outcome occurs: matched, converged or not, lost (NaN residual), skipped.
    conv, res = want[3], want[4]
    assert 0 < want[2].mean() < 1 and 0 < conv.mean() < 1
    assert (np.isnan(res) & np.isfinite(lh)).any()


def test_match_kernel_honours_its_step_limits() -> None:
    rng = np.random.default_rng(9)
    right = phase_maps(*_noisy_maps(240, 400, rng))
    tu, tv = rng.uniform(20, 380, (40, 200)), rng.uniform(20, 220, (40, 200))
    lh = (0.09 * tu + 0.004 * tv + 2e-5 * tu * tv).astype(np.float32)
    lv = (-0.003 * tu + 0.09 * tv + 3e-5 * tv * tv).astype(np.float32)
    gu = (tu + rng.uniform(-30, 30, tu.shape)).astype(np.float32)
    gv = tv.astype(np.float32)
    kw: dict[str, Any] = dict(tolerance_px=0.2, converged_px=0.05, max_step_px=2.0)
    got = match_by_phase(lh, lv, right, gu, gv, **kw)
    want = _match_reference(lh, lv, right, gu, gv, **kw)
    for a, b in zip(_fields(got), want, strict=True):
        assert a.tobytes() == b.tobytes()
    # 2 px steps: 8 iterations reach at most 16 px from the guess.
    assert np.nanmax(np.abs(want[0] - gu)) <= 16.0 + 1e-3


def _fields(m: Any) -> tuple[Any, ...]:
    return (m.u, m.v, m.ok, m.converged, m.residual_px)


@pytest.mark.parametrize("sigma_px", [0.7, 1.5, 3.0])
def test_smooth_weighted_kernels_give_the_numpy_forms_bits(sigma_px: float) -> None:
    rng = np.random.default_rng(int(sigma_px * 10))
    h, w = 150, 211
    values = (np.arange(w, dtype=np.float32)[None, :] * 3.1 + 500.0).repeat(h, 0)
    values += rng.normal(0, 0.2, (h, w)).astype(np.float32)
    values[rng.random((h, w)) < 0.05] = np.nan
    values[:, :4] = np.nan  # an invalid edge
    sigma = rng.uniform(0.0, 0.3, (h, w)).astype(np.float32)
    sigma[rng.random((h, w)) < 0.02] = np.nan
    sigma[rng.random((h, w)) < 0.02] = 1e-14  # below the 1e-12 floor
    sigma[rng.random((h, w)) < 0.02] = 0.0  # not a weight
    got = smooth_weighted(values, sigma, sigma_px=sigma_px)
    want = _smooth_reference(values, sigma, sigma_px=sigma_px)
    assert got[0].tobytes() == want[0].tobytes()
    assert got[1].tobytes() == want[1].tobytes()
    assert 0.5 < np.isfinite(want[0]).mean() < 0.95


def _wrapped_ramp(h: int, w: int, rng: np.random.Generator) -> tuple[F32, BoolArray]:
    """A wrapped phase ramp with noise and two valid regions split by an invalid band."""
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
    phi = 0.21 * uu + 0.03 * vv + 2e-4 * uu * vv + rng.normal(0, 0.05, uu.shape)
    wrapped = (np.angle(np.exp(1j * phi))).astype(np.float32)
    valid = rng.random((h, w)) > 0.03
    valid[:, w // 2 - 6 : w // 2 + 6] = False
    return wrapped, valid


@pytest.mark.parametrize("decimation", [1, 3])
def test_spatial_unwrap_and_fringe_order_kernels_give_the_numpy_forms_bits(
    decimation: int,
) -> None:
    rng = np.random.default_rng(decimation)
    h, w = 130, 260
    left, left_valid = _wrapped_ramp(h, w, rng)
    right, right_valid = _wrapped_ramp(h, w, rng)
    # spatial_unwrap = coarse_unwrap (unchanged) + apply_coarse_orders (the kernel)
    coarse_l = coarse_unwrap(left, left_valid, decimation=decimation)
    coarse_r = coarse_unwrap(right, right_valid, decimation=decimation)
    got_l = spatial_unwrap(left, left_valid, decimation=decimation)
    want_l = _apply_coarse_orders_reference(left, left_valid, *coarse_l)
    got_r = spatial_unwrap(right, right_valid, decimation=decimation)
    want_r = _apply_coarse_orders_reference(right, right_valid, *coarse_r)
    for a, b in zip(got_l + got_r, want_l + want_r, strict=True):
        assert a.tobytes() == b.tobytes()
    assert len(np.unique(want_l[1])) == 3  # two regions and none
    # Matches on both regions (same pixel in both cameras: the ramps share their slope).
    pts = np.stack([rng.uniform(5, w - 5, 400), rng.uniform(5, h - 5, 400)], 1)
    got = fix_fringe_order(*want_l, *want_r, pts, pts, period_px=16.0)
    shift_l, shift_r = fringe_order_shifts(*want_l, *want_r, pts, pts)
    want = (
        _apply_fringe_shifts_reference(*want_l, shift_l, period_px=16.0),
        _apply_fringe_shifts_reference(*want_r, shift_r, period_px=16.0),
    )
    for a, b in zip(got, want, strict=True):
        assert a.tobytes() == b.tobytes()
    assert 0.3 < np.isfinite(want[0]).mean() < 1  # one region fixed, one without votes


@pytest.mark.parametrize(("window_px", "block_rows"), [(7, 64), (3, 17), (1, 64), (5, 1)])
def test_phase_maps_kernels_give_the_numpy_forms_bits(window_px: int, block_rows: int) -> None:
    rng = np.random.default_rng(window_px * block_rows)
    x_h, x_v = _noisy_maps(150, 203, rng)
    x_v[rng.random(x_v.shape) < 0.05] = np.nan  # speckled: windows below half valid
    got = phase_maps(x_h, x_v, window_px=window_px, block_rows=block_rows, threads=2)
    want = _phase_maps_reference(x_h, x_v, window_px=window_px, block_rows=block_rows)
    assert got.jacobian.tobytes() == want.jacobian.tobytes()
    assert 0.001 < np.isnan(want.jacobian).mean() < 0.5
