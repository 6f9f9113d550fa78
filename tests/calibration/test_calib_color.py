"""Colour correction on the ColorChecker SG: mean ΔE2000 ≤ 1.0, and the colour map path."""

from __future__ import annotations

import colour
import numpy as np
import pytest
from calibration_fixtures import Calibrated

from processing.calibration.calibration_file import load_flat_field
from processing.calibration.color_correction import D50_XY, reference_patches
from processing.calibration.frame_index import load_frame, read_index
from processing.calibration.rig_match import calibrated_rig
from processing.reconstruct.color import corrected_color, sample_at_world


@pytest.mark.parametrize("camera", ("left", "right"))
def test_mean_delta_e2000_on_sg_patches_at_most_one(calibrated: Calibrated, camera: str) -> None:
    entry = calibrated.doc.color_entry(camera)
    assert len(entry.delta_e2000) == 140
    assert entry.mean_delta_e2000 <= 1.0
    assert entry.mean_delta_e2000 == pytest.approx(np.mean(list(entry.delta_e2000.values())))
    assert entry.max_delta_e2000 == pytest.approx(max(entry.delta_e2000.values()))


def test_colour_map_of_chart_frame_matches_reference_at_patch_centres(
    calibrated: Calibrated,
) -> None:
    """corrected_color + sample_at_world, the path tile reconstruction uses, on the chart."""
    folder = calibrated.archive.calibration_path()
    assert folder is not None
    index = read_index(folder)
    frame = index.frames_of("colorchecker_sg", "left")[0]
    entry = calibrated.doc.color_entry("left")
    xyz = corrected_color(
        load_frame(folder, frame),
        flat=load_flat_field(calibrated.file, calibrated.doc, "left"),
        matrix=np.asarray(entry.matrix_camera_to_xyz_d50),
        black_level_dn=calibrated.doc.black_level_dn,
        exposure_s=frame.exposure_s,
    )
    assert xyz.dtype == np.float32
    cam = calibrated_rig(calibrated.doc, calibrated.archive.nominal_rig()).cam_left
    patches = reference_patches({p.name: p.nominal_centre_mm for p in index.colorchecker_sg})
    centres = np.array([[p.centre_mm[0], p.centre_mm[1], 0.0] for p in patches])
    measured = sample_at_world(xyz, cam, centres).astype(np.float64)
    ref = colour.xyY_to_XYZ(np.array([p.xyy_d50 for p in patches]))
    de = colour.delta_E(
        colour.XYZ_to_Lab(measured, D50_XY), colour.XYZ_to_Lab(ref, D50_XY), method="CIE 2000"
    )
    assert float(np.mean(de)) <= 1.0


def test_sample_at_world_is_nan_outside_the_frame(calibrated: Calibrated) -> None:
    cam = calibrated_rig(calibrated.doc, calibrated.archive.nominal_rig()).cam_left
    image = np.ones((cam.height, cam.width, 3), np.float32)
    out = sample_at_world(image, cam, np.array([[0.0, 0.0, 0.0], [500.0, 0.0, 0.0]]))
    assert np.allclose(out[0], 1.0)
    assert np.all(np.isnan(out[1]))


def test_linear_srgb_matrix_maps_white_to_equal_rgb(calibrated: Calibrated) -> None:
    """D50 white through the Bradford-adapted sRGB matrix is sRGB white (R = G = B)."""
    entry = calibrated.doc.color_entry("left")
    m_xyz = np.asarray(entry.matrix_camera_to_xyz_d50)
    m_rgb = np.asarray(entry.matrix_camera_to_linear_srgb)
    cam_white = np.linalg.solve(m_xyz, colour.xy_to_XYZ(D50_XY))
    rgb = m_rgb @ cam_white
    assert rgb == pytest.approx(np.full(3, rgb.mean()), rel=1e-3)
