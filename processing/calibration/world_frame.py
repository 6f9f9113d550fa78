"""Camera poses in the rig's world frame (painting plane z = 0, see ``docs/virtual-rig.md``).

Stereo calibration gives every camera relative to the reference (left)
camera. Two more things fix the world frame:

* the **painting plane** (z = 0, and which way is up): from a view of the
  board lying face-up on the painting (``flat_view``). OpenCV's board frame
  is right-handed with z into the board, i.e. the world's (x, y, −z)
  (the world frame is left-handed), so ``R_world = R_board · Rz · diag(1, 1, −1)``;
* the **in-plane placement** (x, y origin and the direction of x): a
  convention of the gantry, not measurable from one stage position. It is
  chosen as the planar rigid motion bringing the calibrated camera centres
  closest (least squares) to their design positions in the nominal rig.

``nominal`` instead fits all six degrees of freedom to the design centres
(no flat view needed; error of the order of the mounting tolerances, 0.3–0.9°).
``chart`` (the default of ``solve_calibration``) starts from ``nominal`` and
refines the six degrees of freedom on the ColorChecker SG frame, which lies
on the painting plane at known world positions (``chart_pose``).
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
WorldFrameMethod = Literal["chart", "flat_view", "nominal"]
_FLIP_Z = np.diag([1.0, 1.0, -1.0])


def rigid_fit(p: F64, q: F64) -> tuple[F64, F64]:
    """Proper rotation Q and shift s minimising Σ |Q p_i + s − q_i|² (Kabsch), any dimension.

    Parameters
    ----------
    p, q : (N, D) corresponding points
    """
    pc, qc = p.mean(axis=0), q.mean(axis=0)
    u, _, vt = np.linalg.svd((q - qc).T @ (p - pc))
    d = np.ones(p.shape[1])
    d[-1] = np.sign(np.linalg.det(u @ vt))
    rot = u @ np.diag(d) @ vt
    return rot, qc - rot @ pc


def poses_in_world(
    relative: dict[str, tuple[F64, F64]],
    nominal_centres: dict[str, F64],
    *,
    method: WorldFrameMethod,
    flat_board_pose: tuple[F64, F64] | None,
    board_thickness_mm: float = 0.0,
) -> dict[str, tuple[F64, F64]]:
    """World→camera (R (det −1), t mm) of every camera.

    Parameters
    ----------
    relative : camera -> (R, t) with ``x_cam = R x_ref + t`` (identity for the reference)
    nominal_centres : camera -> design optical centre, world mm (3,)
    method : "flat_view" or "nominal" (see the module docstring); "chart" starts
        from "nominal" here and is refined by ``chart_pose``
    flat_board_pose : (rvec, tvec) board → reference camera of the view with the
        board lying on the painting; required for "flat_view"
    board_thickness_mm : the board's face sits this far above the painting plane
    """
    names = sorted(relative)
    if method != "flat_view":
        # Reference-camera coordinates x_ref = Q · diag(1,1,−1) · x_world + s.
        c_ref = np.stack([-relative[n][0].T @ relative[n][1] for n in names])
        c_nom = np.stack([_FLIP_Z @ nominal_centres[n] for n in names])
        rot, s = rigid_fit(c_nom, c_ref)
        base_r, base_t = rot @ _FLIP_Z, s
    else:
        if flat_board_pose is None:
            raise ValueError("flat_view needs the pose of the board lying on the painting")
        r0, _ = cv2.Rodrigues(np.asarray(flat_board_pose[0], dtype=np.float64))
        t0 = np.asarray(flat_board_pose[1], dtype=np.float64).reshape(3)
        # Camera centres in the flat board's frame; fit their x, y to the design.
        c_board = []
        for n in names:
            r_cb = relative[n][0] @ r0
            t_cb = relative[n][0] @ t0 + relative[n][1]
            c_board.append(-r_cb.T @ t_cb)
        cb = np.stack(c_board)
        cn = np.stack([_FLIP_Z @ nominal_centres[n] for n in names])
        q2, s2 = rigid_fit(cn[:, :2], cb[:, :2])
        rz = np.eye(3)
        rz[:2, :2] = q2
        shift = np.array([s2[0], s2[1], board_thickness_mm])
        base_r = r0 @ rz @ _FLIP_Z
        base_t = r0 @ shift + t0
    out = {}
    for n in names:
        r_rel, t_rel = relative[n]
        out[n] = (r_rel @ base_r, r_rel @ base_t + t_rel)
    return out
