"""Stereo correspondence: sparse feature matches and dense matching by absolute phase.

Pixels are OpenCV (u, v) = (column, row), centres at integers.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from processing.reconstruct.errors import ReconstructionFailedError
from processing.virtual_rig.rig import CameraModel

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def _to_8bit(image: npt.NDArray[np.uint16], black_level_dn: float) -> npt.NDArray[np.uint8]:
    g = image[..., 1] if image.ndim == 3 else image
    x = np.asarray(g, np.float32) - np.float32(black_level_dn)
    hi = float(np.percentile(x, 99.5)) or 1.0
    return np.asarray(np.clip(np.sqrt(np.clip(x / hi, 0, 1)) * 255.0, 0, 255), np.uint8)


def sparse_matches(
    left_image: npt.NDArray[np.uint16],
    right_image: npt.NDArray[np.uint16],
    *,
    black_level_dn: float = 600.0,
    max_side_px: int = 1800,
    ratio: float = 0.75,
) -> tuple[F64, F64]:
    """SIFT matches between the two 3D cameras' colour frames, RANSAC-filtered.

    Parameters
    ----------
    left_image, right_image : (H, W, 3) or (H, W) uint16 raw DN
    max_side_px : int
        Images are reduced to this longer side for detection (speed); the
        matched positions are scaled back to full-resolution pixels.
    ratio : float
        Lowe's ratio test.

    Returns
    -------
    left_pts, right_pts : (M, 2) float64 pixel coordinates (u, v)
    """
    a, b = _to_8bit(left_image, black_level_dn), _to_8bit(right_image, black_level_dn)
    scale = min(1.0, max_side_px / max(a.shape))
    if scale < 1.0:
        size = (round(a.shape[1] * scale), round(a.shape[0] * scale))
        a = np.asarray(cv2.resize(a, size, interpolation=cv2.INTER_AREA), np.uint8)
        b = np.asarray(cv2.resize(b, size, interpolation=cv2.INTER_AREA), np.uint8)
    sift = cv2.SIFT.create(nfeatures=6000)
    ka, da = sift.detectAndCompute(a, None)
    kb, db = sift.detectAndCompute(b, None)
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


def plane_guess(left: CameraModel, right: CameraModel, pixels: F64, *, z_mm: float = 0.0) -> F64:
    """Right-camera pixels (N, 2) of the left pixels' rays (N, 2) meeting the plane z = z_mm."""
    o, d = left.rays(pixels)
    t = (z_mm - o[:, 2]) / d[:, 2]
    return right.project(o + t[:, None] * d)


def _remap(a: F32, u: F32, v: F32) -> F32:
    return np.asarray(
        cv2.remap(a, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan),
        np.float32,
    )


def match_by_phase(
    left_h: F32,
    left_v: F32,
    right_h: F32,
    right_v: F32,
    guess_u: F32,
    guess_v: F32,
    *,
    iterations: int = 6,
    tolerance_px: float = 0.05,
) -> tuple[F32, F32, BoolArray]:
    """For each left pixel, the sub-pixel right pixel with the same (x_h, x_v).

    Newton's method on the right camera's absolute-phase maps, bilinearly
    interpolated, from an initial guess on the epipolar geometry (the left
    ray's crossing with the painting plane, ``plane_guess``).

    Parameters
    ----------
    left_h, left_v : (R, C) float32
        Projector coordinates (px) at the left pixels to match (NaN = skip).
    right_h, right_v : (H, W) float32
        The right camera's projector-coordinate maps (NaN = invalid).
    guess_u, guess_v : (R, C) float32
        Initial right pixel (u, v).
    tolerance_px : float
        Converged when both projector coordinates agree within this, projector px.

    Returns
    -------
    u, v : (R, C) float32 right pixel coordinates
    ok : (R, C) bool, converged inside the valid right area
    """
    gy_h, gx_h = (np.asarray(g, np.float32) for g in np.gradient(right_h))
    gy_v, gx_v = (np.asarray(g, np.float32) for g in np.gradient(right_v))
    u = guess_u.astype(np.float32).copy()
    v = guess_v.astype(np.float32).copy()
    rh = rv = np.full(u.shape, np.nan, np.float32)
    for _ in range(iterations):
        rh = _remap(right_h, u, v) - left_h
        rv = _remap(right_v, u, v) - left_v
        a, b = _remap(gx_h, u, v), _remap(gy_h, u, v)
        c, d = _remap(gx_v, u, v), _remap(gy_v, u, v)
        det = a * d - b * c
        det = np.where(np.abs(det) > 1e-8, det, np.nan)
        du = (d * rh - b * rv) / det
        dv = (-c * rh + a * rv) / det
        step_ok = np.isfinite(du) & np.isfinite(dv)
        u = np.where(step_ok, u - np.clip(du, -50, 50), u)
        v = np.where(step_ok, v - np.clip(dv, -50, 50), v)
    rh = _remap(right_h, u, v) - left_h
    rv = _remap(right_v, u, v) - left_v
    ok = (np.abs(rh) < tolerance_px) & (np.abs(rv) < tolerance_px)
    return u, v, ok
