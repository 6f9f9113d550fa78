"""Stereo correspondence: sparse feature matches and dense matching by absolute phase.

Pixels are OpenCV (u, v) = (column, row), centres at integers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from processing.reconstruct.errors import ReconstructionFailedError
from processing.reconstruct.fma import fma32
from processing.reconstruct.geometry import project_xyz, ray_directions
from processing.reconstruct.jit import kernel
from processing.reconstruct.threads import run_strips
from processing.virtual_rig.rig import CameraModel

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def _to_8bit(
    image: npt.NDArray[np.uint16], black_level_dn: float, scale: float
) -> npt.NDArray[np.uint8]:
    """Green channel above black, reduced by ``scale`` (area), square-root encoded to 8 bits."""
    g = image[..., 1] if image.ndim == 3 else image
    x = np.asarray(g, np.float32) - np.float32(black_level_dn)
    if scale < 1.0:  # reduce first: the percentile and the encoding then cost little
        size = (round(x.shape[1] * scale), round(x.shape[0] * scale))
        x = np.asarray(cv2.resize(x, size, interpolation=cv2.INTER_AREA), np.float32)
    hi = float(np.percentile(x, 99.5)) or 1.0
    return np.asarray(np.clip(np.sqrt(np.clip(x / hi, 0, 1)) * 255.0, 0, 255), np.uint8)


def sparse_matches(
    left_image: npt.NDArray[np.uint16],
    right_image: npt.NDArray[np.uint16],
    *,
    black_level_dn: float,
    max_side_px: int = 1800,
    ratio: float = 0.75,
    threads: int = 1,
) -> tuple[F64, F64]:
    """SIFT matches between the two 3D cameras' colour frames, RANSAC-filtered.

    Parameters
    ----------
    left_image, right_image : (H, W, 3) or (H, W) uint16 raw DN
    black_level_dn : float
        The sensor's black level (``rig.sensor.black_level_dn``: 600 at full
        resolution, 2400 at the binned presets' quarter-DN codes).
    max_side_px : int
        Images are reduced to this longer side for detection (speed); the
        matched positions are scaled back to full-resolution pixels.
    ratio : float
        Lowe's ratio test.
    threads : int
        The two images' features are found on this many threads (same result).

    Returns
    -------
    left_pts, right_pts : (M, 2) float64 pixel coordinates (u, v)
    """
    scale = min(1.0, max_side_px / max(left_image.shape[:2]))
    found: dict[int, tuple[Any, Any]] = {}

    def detect(i: int) -> None:
        img = _to_8bit((left_image, right_image)[i], black_level_dn, scale)
        found[i] = cv2.SIFT.create(nfeatures=6000).detectAndCompute(img, None)

    run_strips(detect, range(2), threads)  # the two images at once (OpenCV frees the GIL)
    (ka, da), (kb, db) = found[0], found[1]
    if da is None or db is None or len(ka) < 8 or len(kb) < 8:
        raise ReconstructionFailedError("too few features in the colour frames to match")
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(da, db, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    if len(good) < 8:
        raise ReconstructionFailedError(f"only {len(good)} feature matches between the cameras")
    pa = np.array([ka[m.queryIdx].pt for m in good], np.float64)
    pb = np.array([kb[m.trainIdx].pt for m in good], np.float64)
    _, inl = cv2.findFundamentalMat(pa, pb, cv2.FM_RANSAC, 1.5, 0.999)
    keep = inl.ravel().astype(bool) if inl is not None else np.ones(len(pa), bool)
    # Map reduced-image coordinates (centres at integers) back to full resolution.
    back = lambda p: (p + 0.5) / scale - 0.5  # noqa: E731
    return back(pa[keep]), back(pb[keep])


def plane_guess_map(
    left: CameraModel,
    right: CameraModel,
    rows: range,
    *,
    z_mm: float = 0.0,
    step_px: int = 16,
) -> tuple[F32, F32]:
    """Right pixel (u, v) where each left pixel's ray meets the plane z = ``z_mm``, for rows.

    Exact at nodes every ``step_px`` pixels and bilinear between them: the map is
    a homography with a mild lens distortion on each side, far smoother than the
    Newton refinement that follows needs (it is only the starting point).

    Parameters
    ----------
    left, right : CameraModel (calibrated, at the tile's stage position)
    rows : left image rows to cover (all columns)

    Returns
    -------
    guess_u, guess_v : (len(rows), left.width) float32 right pixel coordinates
    """
    s = float(step_px)
    r0, r1 = rows.start, rows.stop
    nu = np.arange(0.0, left.width - 1 + s, s)
    nv = np.arange(r0 - r0 % step_px, r1 - 1 + s, s)
    uu, vv = np.meshgrid(nu, nv)
    dx, dy, dz = ray_directions(left, uu, vv)
    o = left.centre
    t = (z_mm - o[2]) / dz
    gu, gv = project_xyz(right, o[0] + t * dx, o[1] + t * dy, np.full(dx.shape, z_mm))
    shape = (r1 - r0, left.width)
    mx = np.broadcast_to(np.arange(left.width, dtype=np.float32) / np.float32(s), shape)
    my = np.broadcast_to(((np.arange(r0, r1) - nv[0]) / s).astype(np.float32)[:, None], shape)
    mx, my = np.ascontiguousarray(mx), np.ascontiguousarray(my)
    return (
        np.asarray(cv2.remap(gu.astype(np.float32), mx, my, cv2.INTER_LINEAR), np.float32),
        np.asarray(cv2.remap(gv.astype(np.float32), mx, my, cv2.INTER_LINEAR), np.float32),
    )


@dataclass(frozen=True, eq=False)
class PhaseMaps:
    """The right camera's projector-coordinate maps and their Jacobian, for ``match_by_phase``.

    The four gradients are packed in one 4-channel image: a bilinear read of
    ``match_by_phase`` finds all four in the same cache lines.

    Attributes
    ----------
    x_h, x_v : (H, W) float32, projector px (NaN = invalid)
    jacobian : (H, W, 4) float32, (∂x_h/∂u, ∂x_h/∂v, ∂x_v/∂u, ∂x_v/∂v), projector px per
        camera px: central differences averaged over a square window (NaN = too few
        valid neighbours)
    """

    x_h: F32
    x_v: F32
    jacobian: F32


def phase_maps(
    x_h: F32, x_v: F32, *, window_px: int = 7, block_rows: int = 64, threads: int = 1
) -> PhaseMaps:
    """Two (H, W) float32 projector-coordinate maps with their packed, smoothed Jacobian.

    The Jacobian is ``np.gradient``'s central differences (one-sided at the image
    edges) averaged over a ``window_px`` × ``window_px`` box, NaN pixels left out.
    Why: at full resolution the projector coordinate moves only ~0.09 px per
    camera pixel, about one dark pixel's noise, so single-pixel differences make
    Newton's step noisy and it does not converge; Newton only needs the Jacobian
    for its step direction, the solution is set by the maps themselves (exact on
    noise-free data whatever the window). A pixel whose window is less than half
    valid gets NaN. Built a block of rows at a time (with a halo), so no
    full-size temporaries.

    Parameters
    ----------
    x_h, x_v : (H, W) float32, projector px (NaN = invalid)
    window_px : odd int >= 1, side of the averaging box, camera px (1 = raw differences)
    block_rows, threads : rows per block, blocks worked on at once (same result)
    """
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
        if not half:
            gy_h, gx_h = np.gradient(x_h[a0:a1])
            gy_v, gx_v = np.gradient(x_v[a0:a1])
            g = np.stack([gx_h, gy_h, gx_v, gy_v], -1).astype(np.float32)
            jac[r0:r1] = g[r0 - a0 : r1 - a0]
            return
        # np.gradient's differences, 0 where not finite, and 1/0 finite flags, in one pass.
        g = np.empty((a1 - a0, w, 4), np.float32)
        fin = np.empty_like(g)
        _gradient_kernel(x_h[a0:a1], x_v[a0:a1], g, fin)
        k = (window_px, window_px)
        num = np.asarray(
            cv2.boxFilter(g, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT), np.float32
        )
        cnt = np.asarray(
            cv2.boxFilter(fin, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT), np.float32
        )
        _box_mean_kernel(num, cnt, np.float32(0.5 * window_px * window_px), r0 - a0, jac[r0:r1])

    run_strips(block, range(0, h, block_rows), threads)
    return PhaseMaps(x_h, x_v, jac)


@dataclass(frozen=True, eq=False)
class PhaseMatch:
    """Right pixels matched by ``match_by_phase``.

    Attributes
    ----------
    u, v : (R, C) float32 right pixel coordinates
    ok : (R, C) bool, both projector coordinates agree within the tolerance inside
        the valid right area
    converged : (R, C) bool, the last Newton step was below ``converged_px``
    residual_px : (R, C) float32, the larger of the two projector-coordinate residuals
        at (u, v), projector px (NaN = not matched); for a test against the noise
    """

    u: F32
    v: F32
    ok: BoolArray
    converged: BoolArray
    residual_px: F32


def match_by_phase(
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
) -> PhaseMatch:
    """For each left pixel, the sub-pixel right pixel with the same (x_h, x_v).

    Newton's method on the right camera's absolute-phase maps, bilinearly
    interpolated with exact weights (the bits of ``cv2.remap``'s INTER_LINEAR, which
    OpenCV 5.1 does not quantise to 1/32 px on 1-, 3- and 4-channel float images;
    NaN where a neighbour is outside), with their smoothed
    Jacobian (``phase_maps``), from an initial guess on the epipolar geometry
    (``plane_guess_map``). A pixel stops once its step is below ``converged_px``;
    a step that makes the residual grow is halved (damping), and no step exceeds
    ``max_step_px``.

    Parameters
    ----------
    left_h, left_v : (R, C) float32
        Projector coordinates (px) at the left pixels to match (NaN = skip).
    right : PhaseMaps of the right camera
    guess_u, guess_v : (R, C) float32
        Initial right pixel (u, v).
    tolerance_px : float
        Matched when both projector coordinates agree within this, projector px.
    converged_px, max_step_px : float, camera px

    Returns
    -------
    PhaseMatch
    """
    shape = left_h.shape
    u = guess_u.astype(np.float32, copy=True)
    v = guess_v.astype(np.float32, copy=True)
    conv = np.zeros(shape, bool)
    res = np.full(shape, np.nan, np.float32)
    th = np.ascontiguousarray(left_h, np.float32)
    tv = np.ascontiguousarray(left_v, np.float32)
    _match_kernel(
        th.reshape(-1),
        tv.reshape(-1),
        np.asarray(right.x_h, np.float32)[..., None],  # (H, W, 1) views: one bilinear read
        np.asarray(right.x_v, np.float32)[..., None],
        np.asarray(right.jacobian, np.float32),
        u.reshape(-1),
        v.reshape(-1),
        conv.reshape(-1),
        res.reshape(-1),
        iterations,
        np.float32(converged_px),
        np.float32(max_step_px),
    )
    return PhaseMatch(u, v, res < tolerance_px, conv, res)  # NaN residual: not ok


@kernel
def _bilinear_kernel(img: Any, ch: int, x: np.float32, y: np.float32) -> np.float32:
    """Channel ``ch`` of (H, W, C) ``img`` at (x, y), bit for bit as ``cv2.remap``'s
    INTER_LINEAR reads that channel's plane with a NaN constant border (NaN unless all
    four neighbours are inside; the former 4-channel remap's border was (NaN, 0, 0, 0),
    which gave the Newton step the same NaN through the determinant)."""
    h, w = img.shape[0], img.shape[1]
    if not (x >= 0 and x < w - 1 and y >= 0 and y < h - 1):  # NaN: outside
        return np.float32(np.nan)
    fx, fy = np.floor(x), np.floor(y)
    ix, iy = int(fx), int(fy)
    ax, ay = x - fx, y - fy
    a00, a01 = img[iy, ix, ch], img[iy, ix + 1, ch]
    a10, a11 = img[iy + 1, ix, ch], img[iy + 1, ix + 1, ch]
    t0 = fma32(ax, a01 - a00, a00)
    t1 = fma32(ax, a11 - a10, a10)
    return fma32(ay, t1 - t0, t0)


@kernel
def _gradient_kernel(x_h: Any, x_v: Any, g: Any, fin: Any) -> None:
    """g[..., :] = (∂x_h/∂u, ∂x_h/∂v, ∂x_v/∂u, ∂x_v/∂v) as ``np.gradient`` takes them
    (central, one-sided at the edges; rows and columns ≥ 2), 0 where not finite; fin the
    1/0 finite flags (float32)."""
    rows, cols = x_h.shape
    half = np.float32(0.5)
    for r in range(rows):
        rp, rm = min(r + 1, rows - 1), max(r - 1, 0)
        sv = half if 0 < r < rows - 1 else np.float32(1.0)
        for c in range(cols):
            cp, cm = min(c + 1, cols - 1), max(c - 1, 0)
            su = half if 0 < c < cols - 1 else np.float32(1.0)
            # (a − b) / 2 and (a − b) × 0.5 are the same float32 (exact halving)
            d0 = (x_h[r, cp] - x_h[r, cm]) * su
            d1 = (x_h[rp, c] - x_h[rm, c]) * sv
            d2 = (x_v[r, cp] - x_v[r, cm]) * su
            d3 = (x_v[rp, c] - x_v[rm, c]) * sv
            for ch, d in ((0, d0), (1, d1), (2, d2), (3, d3)):
                ok = np.isfinite(d)
                g[r, c, ch] = d if ok else np.float32(0.0)
                fin[r, c, ch] = np.float32(1.0) if ok else np.float32(0.0)


@kernel
def _box_mean_kernel(num: Any, cnt: Any, need: np.float32, skip: int, out: Any) -> None:
    """out = num / max(cnt, 1) where cnt ≥ need, else NaN, from row ``skip`` of num on."""
    one = np.float32(1.0)
    nan = np.float32(np.nan)
    for r in range(out.shape[0]):
        for c in range(out.shape[1]):
            for ch in range(4):
                n = cnt[r + skip, c, ch]
                out[r, c, ch] = num[r + skip, c, ch] / max(n, one) if n >= need else nan


@kernel
def _clip_kernel(x: np.float32, lim: np.float32) -> np.float32:
    """np.clip(x, −lim, lim) (NaN stays NaN)."""
    if x > lim:
        return lim
    if x < -lim:
        return -lim
    return x


@kernel
def _match_kernel(
    th: Any,
    tv: Any,
    x_h: Any,
    x_v: Any,
    jac: Any,
    u: Any,
    v: Any,
    conv: Any,
    res: Any,
    iterations: int,
    converged_px: np.float32,
    lim: np.float32,
) -> None:
    """Newton of ``match_by_phase`` pixel by pixel, all iterations while its data is in
    cache; the float32 operations of the former packed NumPy form in its order (same bits).
    u, v: the guess in, the match out; conv, res: written where th and tv are finite."""
    half = np.float32(0.5)
    zero = np.float32(0.0)
    tiny = np.float32(1e-8)
    for i in range(th.size):
        t_h, t_v = th[i], tv[i]
        if not (np.isfinite(t_h) and np.isfinite(t_v)):
            continue
        ui, vi = u[i], v[i]
        prev = np.float32(np.inf)  # residual before the last step
        su, sv = zero, zero  # the last step taken
        for _ in range(iterations):
            rh = _bilinear_kernel(x_h, 0, ui, vi) - t_h
            rv = _bilinear_kernel(x_v, 0, ui, vi) - t_v
            norm = abs(rh) + abs(rv)
            # Damping: a step that made the residual grow is halved (judged again next time).
            worse = not (norm <= prev) and np.isfinite(prev)  # NaN: stepped off the maps
            a = _bilinear_kernel(jac, 0, ui, vi)
            b = _bilinear_kernel(jac, 1, ui, vi)
            c = _bilinear_kernel(jac, 2, ui, vi)
            d = _bilinear_kernel(jac, 3, ui, vi)
            det = a * d - b * c
            if not (abs(det) > tiny):
                det = np.float32(np.nan)
            du = _clip_kernel((b * rv - d * rh) / det, lim)
            dv = _clip_kernel((c * rh - a * rv) / det, lim)
            finite = np.isfinite(du) and np.isfinite(dv)
            lost = not worse and not finite  # outside the maps: give up
            if not worse and finite:
                prev = norm
            half_u, half_v = su * half, sv * half
            if worse:
                ui += -half_u
                vi += -half_v
                su, sv = half_u, half_v
            else:
                ui += du if finite else zero
                vi += dv if finite else zero
                su, sv = du, dv
            small = abs(su) < converged_px and abs(sv) < converged_px and not lost
            if small:
                conv[i] = True
            if small or lost:
                break
        u[i], v[i] = ui, vi
        rh = _bilinear_kernel(x_h, 0, ui, vi) - t_h
        rv = _bilinear_kernel(x_v, 0, ui, vi) - t_v
        res[i] = max(abs(rh), abs(rv)) if np.isfinite(rh) and np.isfinite(rv) else np.nan
