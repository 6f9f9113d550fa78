"""Camera intrinsics, lens distortion and stereo extrinsics from ChArUco views (OpenCV).

The 85 mm lenses see only ±10° of field, so some parameters are weakly
determined by a handful of views and are held at values that are better
known a priori (see ``docs/calibration.md``): the aspect ratio at 1, k2 and
k3 at the lens design values, no tangential term. The principal point is
solved: held at the image centre, its error (~12 full-resolution px) comes
back as a rotation of each camera that breaks the stereo geometry (0.09° of
relative rotation, tens of µm of curved height error).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from processing.calibration.charuco import CharucoView, common_corners
from processing.calibration.errors import DetectionError

F64 = npt.NDArray[np.float64]


class CameraSolveOptions(BaseModel):
    """Which intrinsic parameters ``calibrate_intrinsics`` solves and which it holds."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    fix_principal_point: bool = False
    fix_aspect_ratio: bool = True
    zero_tangential: bool = True
    fix_k2: bool = True
    min_views: int = Field(default=4, ge=3)
    min_corners: int = Field(default=8, ge=6)


@dataclass(frozen=True, eq=False)
class Intrinsics:
    """One camera's calibrated lens.

    Attributes
    ----------
    K : (3, 3) camera matrix, px
    dist : (5,) OpenCV (k1, k2, p1, p2, k3)
    rms_px : reprojection RMS over every corner of every view used, px
    board_poses : pose index -> (rvec (3,), tvec (3,) mm), board frame -> camera
    """

    K: F64
    dist: F64
    rms_px: float
    board_poses: dict[int, tuple[F64, F64]]


@dataclass(frozen=True)
class StereoPair:
    """Rigid motion from camera a to camera b: ``x_b = R x_a + t`` (mm)."""

    R: F64
    t: F64
    rms_px: float
    n_views: int


def calibrate_intrinsics(
    views: list[CharucoView],
    image_size: tuple[int, int],
    *,
    K_guess: F64,
    dist_guess: F64,
    options: CameraSolveOptions,
    camera: str,
) -> Intrinsics:
    """Solve K and distortion of one camera (``cv2.calibrateCamera``).

    Parameters
    ----------
    views : the camera's detected views
    image_size : (width, height) px
    K_guess, dist_guess : the nominal lens (start values; held parameters keep them)
    options : which parameters are solved
    camera : name, for messages
    """
    if len(views) < options.min_views:
        raise DetectionError(
            f"camera {camera}: board found in {len(views)} ChArUco frames, "
            f"need at least {options.min_views}"
        )
    flags = cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_K3
    if options.fix_principal_point:
        flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
    if options.fix_aspect_ratio:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
    if options.zero_tangential:
        flags |= cv2.CALIB_ZERO_TANGENT_DIST
    if options.fix_k2:
        flags |= cv2.CALIB_FIX_K2
    obj = [v.object_mm.astype(np.float32) for v in views]
    img = [v.image_px.astype(np.float32) for v in views]
    dist0 = np.asarray(dist_guess, dtype=np.float64).copy()
    if options.zero_tangential:
        dist0[2:4] = 0.0
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
        obj, img, image_size, np.asarray(K_guess, dtype=np.float64).copy(), dist0, flags=flags
    )
    poses = {
        v.pose_index: (
            np.asarray(r, dtype=np.float64).reshape(3),
            np.asarray(t, dtype=np.float64).reshape(3),
        )
        for v, r, t in zip(views, rvecs, tvecs, strict=True)
    }
    return Intrinsics(
        K=np.asarray(K, dtype=np.float64),
        dist=np.asarray(dist, dtype=np.float64).reshape(-1)[:5],
        rms_px=float(rms),
        board_poses=poses,
    )


def stereo_extrinsics(
    views_a: list[CharucoView],
    views_b: list[CharucoView],
    a: Intrinsics,
    b: Intrinsics,
    *,
    names: tuple[str, str],
    min_views: int = 3,
) -> StereoPair:
    """Pose of camera b relative to camera a from the poses both saw (intrinsics held).

    ``cv2.stereoCalibrate`` with ``CALIB_FIX_INTRINSIC`` over the corners common
    to both views of each pose.
    """
    by_pose = {v.pose_index: v for v in views_b}
    obj, img_a, img_b = [], [], []
    for va in views_a:
        vb = by_pose.get(va.pose_index)
        if vb is None:
            continue
        o, pa, pb = common_corners(va, vb)
        if len(o) >= 6:
            obj.append(o.astype(np.float32))
            img_a.append(pa.astype(np.float32))
            img_b.append(pb.astype(np.float32))
    if len(obj) < min_views:
        raise DetectionError(
            f"cameras {names[0]} and {names[1]}: {len(obj)} ChArUco poses seen by both, "
            f"need at least {min_views}"
        )
    rms, *_, R, t, _, _ = cv2.stereoCalibrate(
        obj,
        img_a,
        img_b,
        a.K.copy(),
        a.dist.copy(),
        b.K.copy(),
        b.dist.copy(),
        (0, 0),
        flags=cv2.CALIB_FIX_INTRINSIC,
    )
    return StereoPair(
        R=np.asarray(R, dtype=np.float64),
        t=np.asarray(t, dtype=np.float64).reshape(3),
        rms_px=float(rms),
        n_views=len(obj),
    )
