"""Camera poses from the ColorChecker SG frame, which lies on the painting plane.

The chart is a planar target at a known place: its patch centres are given in
world millimetres (stage at (0, 0)) by the archive's calibration index, on
z = 0. Each colour camera's view of it is located in two steps: the expected
luminance image (reference Y of each patch on the grey surround, drawn
through the camera's current pose) is phase-correlated with the measured one
(a unique peak, since the chart is not periodic in lightness), then
``cv2.findTransformECC`` refines a homography between the two. The patch
centres mapped through it are measurements of where world points on the
painting plane appear, so the rig's pose in the world (six degrees of
freedom, shared by the cameras through the stereo extrinsics) follows by
least squares over every camera's points.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import cv2
import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from processing.calibration.color_correction import ChartPatch
from processing.virtual_rig.rig import PinholeModel

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
_FLIP_Z = np.diag([1.0, 1.0, -1.0])
_LUMA = np.array([0.2126, 0.7152, 0.0722])
#: Chart location works on frames block-averaged to at most this width (memory, speed).
MAX_LOCATE_WIDTH = 1200


@dataclass(frozen=True, eq=False)
class ChartView:
    """Where one camera sees the chart's patch centres.

    Attributes
    ----------
    world_mm : (N, 3) patch centres on z = 0, world mm
    image_px : (N, 2) their measured pixels (u, v)
    ecc : correlation coefficient of the final alignment (1 = perfect)
    """

    world_mm: F64
    image_px: F64
    ecc: float


def patch_pitch_mm(patches: tuple[ChartPatch, ...]) -> float:
    """Smallest spacing between patch centres along x, mm."""
    x = np.array([p.centre_mm[0] for p in patches])
    d = np.abs(x[:, None] - x[None, :])
    return float(np.min(d[d > 1e-6]))


def expected_luminance(
    camera: PinholeModel, patches: tuple[ChartPatch, ...], *, surround_y: float = 0.18
) -> F32:
    """(H, W) reference luminance Y of the chart as ``camera`` would see it (patch = 0.8 pitch)."""
    h, w = camera.height, camera.width
    vv, uu = np.mgrid[0:h, 0:w]
    origins, dirs = camera.rays(np.stack([uu.ravel(), vv.ravel()], axis=1).astype(np.float64))
    s = -origins[:, 2] / dirs[:, 2]
    xy = (origins + s[:, None] * dirs)[:, :2]
    pitch = patch_pitch_mm(patches)
    centres = np.array([p.centre_mm for p in patches])
    _, nearest = cKDTree(centres).query(xy)
    inside = np.all(np.abs(xy - centres[nearest]) <= 0.4 * pitch, axis=1)
    big_y = np.array([p.xyy_d50[2] for p in patches], dtype=np.float32)
    out = np.where(inside, big_y[nearest], np.float32(surround_y)).astype(np.float32)
    return out.reshape(h, w)


def luminance(reflectance: F32) -> F32:
    """Rec. 709 luminance of an (H, W, 3) linear image (approximate Y)."""
    return np.asarray(reflectance @ _LUMA.astype(np.float32), dtype=np.float32)


def reduced(lum: F32, camera: PinholeModel, max_width: int) -> tuple[F32, PinholeModel, int]:
    """Block-averaged image and the matching camera, at most ``max_width`` px wide.

    Integer factor f: reduced pixel u' = (u + ½) / f − ½, so K scales about
    the corner of the image. Returns (image, camera, f).
    """
    f = max(1, -(-lum.shape[1] // max_width))
    if f == 1:
        return lum, camera, 1
    h, w = lum.shape[0] // f, lum.shape[1] // f
    small = lum[: h * f, : w * f].reshape(h, f, w, f).mean(axis=(1, 3), dtype=np.float64)
    k = camera.K.copy()
    k[:2, :] /= f
    k[0, 2] += 0.5 / f - 0.5
    k[1, 2] += 0.5 / f - 0.5
    return small.astype(np.float32), replace(camera, width=w, height=h, K=k), f


def chart_offset_px(
    reflectance: F32,
    camera: PinholeModel,
    patches: tuple[ChartPatch, ...],
    *,
    max_width: int = MAX_LOCATE_WIDTH,
) -> tuple[float, float]:
    """Image shift (du, dv) px of the chart from where ``camera`` projects it (phase correlation).

    The chart's patches are not periodic in lightness, so the peak is unique
    even when the pose error is larger than a patch. Computed on the frame
    reduced to ``max_width``; returned in full-frame pixels.
    """
    lum, cam, f = reduced(luminance(reflectance), camera, max_width)
    expected = expected_luminance(cam, patches)
    h, w = expected.shape
    win = cv2.createHanningWindow((w, h), cv2.CV_64F)
    (du, dv), _ = cv2.phaseCorrelate(expected.astype(np.float64), lum.astype(np.float64), win)
    return float(du) * f, float(dv) * f


def locate_chart(
    reflectance: F32,
    camera: PinholeModel,
    patches: tuple[ChartPatch, ...],
    *,
    max_width: int = MAX_LOCATE_WIDTH,
) -> ChartView:
    """Measure where ``camera`` (approximate pose) sees each patch centre in a chart frame.

    Parameters
    ----------
    reflectance : (H, W, 3) flat-fielded chart frame
    camera : the camera with its current (approximate) world pose
    patches : the chart's patches (world centres on z = 0)
    max_width : the frame is block-averaged to at most this width first (the
        alignment's precision is a fraction of a reduced pixel)
    """
    full_h, full_w = reflectance.shape[:2]
    measured, cam, f = reduced(luminance(reflectance), camera, max_width)
    expected = expected_luminance(cam, patches)
    du, dv = chart_offset_px(reflectance, camera, patches, max_width=max_width)
    du, dv = du / f, dv / f
    # The chart appears shifted by (du, dv) from where it is expected. ECC's warp maps
    # template (measured) pixels to input (expected) pixels, so it starts at −(du, dv).
    warp = np.array([[1.0, 0.0, -du], [0.0, 1.0, -dv], [0.0, 0.0, 1.0]], dtype=np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 200, 1e-6)
    ecc, warp = cv2.findTransformECC(
        measured,
        expected,
        warp,
        cv2.MOTION_HOMOGRAPHY,
        criteria,
        None,  # type: ignore[call-overload]
        5,
    )
    world = np.array([[p.centre_mm[0], p.centre_mm[1], 0.0] for p in patches])
    uv = cam.project(world)
    inv = np.linalg.inv(warp.astype(np.float64))
    hom = np.c_[uv, np.ones(len(uv))] @ inv.T
    meas = (hom[:, :2] / hom[:, 2:3] + 0.5) * f - 0.5  # back to full-frame pixels
    inside = (
        (meas[:, 0] >= 0)
        & (meas[:, 0] <= full_w - 1)
        & (meas[:, 1] >= 0)
        & (meas[:, 1] <= full_h - 1)
    )
    return ChartView(world_mm=world[inside], image_px=meas[inside], ecc=float(ecc))


def refine_rig_pose(
    views: dict[str, ChartView],
    cameras: Mapping[str, PinholeModel],
    relative: dict[str, tuple[F64, F64]],
    reference: str,
) -> tuple[F64, F64, float]:
    """World → reference-camera pose (R (det −1), t) fitting every camera's chart points.

    Parameters
    ----------
    views : camera -> measured chart points
    cameras : camera -> current model (lens used; pose only as start value for the reference)
    relative : camera -> (R, t), ``x_cam = R x_ref + t``
    reference : the reference camera's name

    Returns
    -------
    (R, t, rms_px): the reference camera's world pose and the RMS reprojection error.
    """
    ref = cameras[reference]
    r0, _ = cv2.Rodrigues(ref.R @ _FLIP_Z)  # proper rotation of (x, y, −z)
    x0 = np.r_[np.asarray(r0).reshape(3), ref.t]

    def residual(x: F64) -> F64:
        r_ref, _ = cv2.Rodrigues(x[:3])
        out = []
        for name, view in views.items():
            r_rel, t_rel = relative[name]
            rot = r_rel @ r_ref
            t = r_rel @ x[3:] + t_rel
            cam = cameras[name]
            # The chart points have z = 0, the same in the world and in (x, y, −z).
            proj, _ = cv2.projectPoints(view.world_mm, cv2.Rodrigues(rot)[0], t, cam.K, cam.dist)
            out.append((proj.reshape(-1, 2) - view.image_px).ravel())
        return np.concatenate(out)

    sol = least_squares(residual, x0, method="lm")
    r_ref, _ = cv2.Rodrigues(sol.x[:3])
    rms = float(np.sqrt(np.mean(sol.fun**2) * 2))
    return np.asarray(r_ref) @ _FLIP_Z, np.asarray(sol.x[3:]), rms
