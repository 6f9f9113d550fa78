"""World-frame algebra: the left-handed world, OpenCV's board frame, and the rigid fits.

Exact inputs (a rig's own relative poses, a board exactly on the painting)
must give back that rig's world poses to rounding: this pins down the
diag(1, 1, −1) handling that the simulated frames only test through noise.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from processing.calibration.world_frame import WorldFrameMethod, poses_in_world, rigid_fit
from processing.virtual_rig.rig import Rig, perturbed_rig

FLIP = np.diag([1.0, 1.0, -1.0])


def _relative(rig_seed: int) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], Rig]:
    rig = perturbed_rig("sixteenth", rig_seed)
    left = rig.cam_left
    rel = {}
    for cam in (rig.cam_left, rig.cam_right, rig.cam_gloss):
        r = cam.R @ left.R.T
        rel[cam.name] = (r, cam.t - r @ left.t)
    return rel, rig


@pytest.mark.parametrize("method", ("flat_view", "nominal"))
def test_exact_inputs_give_back_the_world_poses(method: WorldFrameMethod) -> None:
    rel, rig = _relative(7)
    left = rig.cam_left
    # Board lying face-up on the painting, origin at world (10, -5), x along world x:
    # board coordinates x_b = diag(1, 1, -1) x_w - (10, -5, 0).
    shift = np.array([-10.0, 5.0, 0.0])
    r0 = left.R @ FLIP
    t0 = left.t - r0 @ shift
    rvec, _ = cv2.Rodrigues(r0)
    centres = {c: rig.camera(c).centre for c in rel}
    poses = poses_in_world(
        rel,
        centres,
        method=method,
        flat_board_pose=(np.asarray(rvec, dtype=np.float64).reshape(3), t0),
    )
    for name, (r, t) in poses.items():
        cam = rig.camera(name)
        assert np.linalg.det(r) == pytest.approx(-1.0)
        assert np.allclose(r, cam.R, atol=1e-9)
        assert np.allclose(t, cam.t, atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(
    angle=st.floats(-3.0, 3.0),
    axis=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.1, 1)),
    shift=st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-50, 50)),
)
def test_rigid_fit_recovers_a_rigid_motion(
    angle: float, axis: tuple[float, float, float], shift: tuple[float, float, float]
) -> None:
    a = np.asarray(axis)
    rot, _ = cv2.Rodrigues(a / np.linalg.norm(a) * angle)
    p = np.random.default_rng(0).normal(0.0, 100.0, (5, 3))
    q = p @ rot.T + np.asarray(shift)
    r_fit, s_fit = rigid_fit(p, q)
    assert np.allclose(r_fit, rot, atol=1e-9)
    assert np.allclose(s_fit, shift, atol=1e-6)
