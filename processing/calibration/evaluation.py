"""How far a calibration is from a known rig (the simulated truth, in tests and benchmarks).

Reconstruction never calls this: it takes the rig to compare with as an
argument and reads nothing itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from processing.virtual_rig.rig import PinholeModel

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class CameraError:
    """Differences of one calibrated camera from the reference camera.

    Attributes
    ----------
    focal_pct : (fx_cal / fx_ref − 1) · 100
    principal_point_px : |(cx, cy)_cal − (cx, cy)_ref|, px
    rotation_deg : angle of R_cal R_refᵀ, degrees
    centre_mm : distance between the optical centres, mm
    plane_projection_px : RMS distance between the two cameras' projections of
        a grid over the camera's view of the painting plane z = 0, px (what a
        pose and lens error does to the data)
    """

    focal_pct: float
    principal_point_px: float
    rotation_deg: float
    centre_mm: float
    plane_projection_px: float


def plane_points_in_view(cam: PinholeModel, n: int = 15) -> F64:
    """(n², 3) world points on z = 0 seen by ``cam``'s pixel grid (inner 90 % of the frame)."""
    u = np.linspace(0.05, 0.95, n) * (cam.width - 1)
    v = np.linspace(0.05, 0.95, n) * (cam.height - 1)
    uu, vv = np.meshgrid(u, v)
    origins, dirs = cam.rays(np.stack([uu.ravel(), vv.ravel()], axis=1))
    s = -origins[:, 2] / dirs[:, 2]
    return np.asarray(origins + s[:, None] * dirs)


def camera_error(calibrated: PinholeModel, reference: PinholeModel) -> CameraError:
    """Compare a calibrated camera with the reference (e.g. true) one."""
    rvec, _ = cv2.Rodrigues(calibrated.R @ reference.R.T)
    pts = plane_points_in_view(reference)
    d = calibrated.project(pts) - reference.project(pts)
    return CameraError(
        focal_pct=float((calibrated.K[0, 0] / reference.K[0, 0] - 1.0) * 100.0),
        principal_point_px=float(np.linalg.norm(calibrated.K[:2, 2] - reference.K[:2, 2])),
        rotation_deg=float(np.degrees(np.linalg.norm(rvec))),
        centre_mm=float(np.linalg.norm(calibrated.centre - reference.centre)),
        plane_projection_px=float(np.sqrt(np.mean(np.sum(d * d, axis=1)))),
    )


def relative_pose_error(
    cal_a: PinholeModel, cal_b: PinholeModel, ref_a: PinholeModel, ref_b: PinholeModel
) -> tuple[float, float]:
    """(rotation deg, baseline-vector mm) error of camera b relative to camera a."""
    r_cal = cal_b.R @ cal_a.R.T
    r_ref = ref_b.R @ ref_a.R.T
    rvec, _ = cv2.Rodrigues(r_cal @ r_ref.T)
    # Centre of b in a's camera frame.
    c_cal = cal_a.R @ cal_b.centre + cal_a.t
    c_ref = ref_a.R @ ref_b.centre + ref_a.t
    return float(np.degrees(np.linalg.norm(rvec))), float(np.linalg.norm(c_cal - c_ref))
