"""Calibration frames: ChArUco detectable and calibratable by OpenCV, Spectralon, ColorChecker."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from processing.virtual_rig import Rig, perturbed_rig, render_calibration
from processing.virtual_rig.calibration import colorchecker_patches


def _to_8bit(img: np.ndarray, black_level_dn: float) -> np.ndarray:
    g = img.astype(np.float32) - black_level_dn
    return np.clip(g / np.percentile(g, 99.5) * 255.0, 0, 255).astype(np.uint8)


def test_charuco_views_calibrate_the_true_focal_length_within_half_a_percent() -> None:
    rig = perturbed_rig("sixteenth", seed=4)
    cal = render_calibration(rig, kind="charuco", seed=9, n_poses=6, cameras=("left",))
    assert cal.board is not None
    board = cal.board.opencv_board()
    detector = cv2.aruco.CharucoDetector(board)
    objs, imgs = [], []
    for f in cal.frames:
        corners, ids, _, _ = detector.detectBoard(_to_8bit(f.image, rig.sensor.black_level_dn))
        assert ids is not None and len(ids) >= 30, f.name
        o, i = board.matchImagePoints(corners, ids)
        objs.append(o)
        imgs.append(i)
    cam = rig.cam_left
    rms, K, _, _, _ = cv2.calibrateCamera(objs, imgs, (cam.width, cam.height), None, None)
    assert rms < 0.5
    assert K[0, 0] == pytest.approx(cam.K[0, 0], rel=0.005)
    assert K[1, 1] == pytest.approx(cam.K[1, 1], rel=0.005)


def test_spectralon_is_uniform_white_apart_from_lens_and_light_falloff(true_sixteenth: Rig) -> None:
    cal = render_calibration(true_sixteenth, kind="spectralon", seed=1, cameras=("left", "gloss"))
    s = true_sixteenth.sensor
    left = next(f for f in cal.frames if f.camera == "left").image.astype(float) - s.black_level_dn
    h, w = left.shape[:2]
    centre = left[h // 2 - 10 : h // 2 + 10, w // 2 - 10 : w // 2 + 10].mean()
    full = s.max_dn - s.black_level_dn
    assert 0.38 * full < centre < 0.89 * full  # well exposed, not saturated
    assert left.min() > 0.6 * centre  # smooth fall-off only
    g0, g90 = (f.image.astype(float) for f in cal.frames if f.camera == "gloss")
    assert g0.mean() == pytest.approx(g90.mean(), rel=0.01)  # Spectralon depolarises


def test_colorchecker_reference_and_rendered_patches_agree(true_sixteenth: Rig) -> None:
    patches = colorchecker_patches()
    assert len(patches) == 140
    white = min(patches, key=lambda p: -p.xyy_d50[2])
    assert white.xyy_d50[2] > 0.85 and min(white.albedo_rgb) > 0.8
    cal = render_calibration(
        true_sixteenth, kind="colorchecker_sg", seed=2, cameras=("left",), noise=False
    )
    assert len(cal.patches) == 140
    img = cal.frames[0].image.astype(float) - true_sixteenth.sensor.black_level_dn
    cam = true_sixteenth.cam_left
    # Patch green values, relative to the white patch, follow the albedo (same light at both).
    darkest = min(patches, key=lambda p: p.xyy_d50[2])
    vals = []
    for p in (white, darkest):
        u, v = cam.project(np.array([[p.centre_mm[0], p.centre_mm[1], 0.0]]))[0]
        vals.append(img[round(v) - 1 : round(v) + 2, round(u) - 1 : round(u) + 2, 1].mean())
    assert vals[1] / vals[0] == pytest.approx(darkest.albedo_rgb[1] / white.albedo_rgb[1], rel=0.1)
