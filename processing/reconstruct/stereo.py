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
from processing.reconstruct.geometry import project_xyz, ray_directions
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

    The four gradients are packed in one 4-channel image: one ``cv2.remap`` reads
    them all. (OpenCV 5.1 interpolates 1-, 3- and 4-channel float images with exact
    bilinear weights but 2-channel ones on a 1/32-pixel grid: hence no (H, W, 2).)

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


def _remap(a: F32, u: F32, v: F32) -> F32:
    return np.asarray(
        cv2.remap(a, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan),
        np.float32,
    )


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


_ROW = 2048  # active pixels are remapped as (N / _ROW, _ROW) images (OpenCV: sides < 32767)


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
    interpolated (``cv2.remap``, exact bilinear weights), with their smoothed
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
    return PhaseMatch(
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
