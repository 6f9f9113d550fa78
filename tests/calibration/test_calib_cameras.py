"""Camera calibration recovers the simulated as-built rig from the ChArUco and chart frames.

Tolerances, at the 1/16 preset (0.39 mm per pixel on the painting):

* focal length 0.5 % (the brief's bound; 9 views give ~0.1 %);
* projection of the painting plane 0.5 px (0.2 mm): what a pose error does to
  the data, and the quantity the chart pose is fitted on;
* rotation 0.25° and optical centre 2.5 mm: the weakly determined principal
  point trades against a rotation (12 full-resolution px ↔ 0.03°) and the focal
  length against a shift along the 510 mm viewing direction (0.1 % ↔ 0.5 mm);
  neither moves the projection of the painting plane much;
* stereo: left–right relative rotation 0.03° (what heights need: with the
  principal point held at the image centre it was 0.09°, and the heights had a
  curved error of ~16 µm), left–gloss 0.25°; baseline vector 1.5 mm (0.7 % of
  212 mm);
* ChArUco corners: 0.1 px RMS against the true projection (measured 0.06 px).
"""

from __future__ import annotations

import numpy as np
import pytest
from calibration_fixtures import Calibrated

from processing.calibration.evaluation import camera_error, relative_pose_error
from processing.calibration.rig_match import calibrated_rig

CAMERAS = ("left", "right", "gloss")


@pytest.mark.parametrize("camera", CAMERAS)
def test_focal_length_within_half_percent_of_truth(calibrated: Calibrated, camera: str) -> None:
    rig = calibrated_rig(calibrated.doc, calibrated.archive.nominal_rig())
    err = camera_error(rig.camera(camera), calibrated.true_rig.camera(camera))
    assert abs(err.focal_pct) < 0.5


@pytest.mark.parametrize("camera", CAMERAS)
def test_world_pose_projects_painting_plane_within_half_pixel(
    calibrated: Calibrated, camera: str
) -> None:
    rig = calibrated_rig(calibrated.doc, calibrated.archive.nominal_rig())
    err = camera_error(rig.camera(camera), calibrated.true_rig.camera(camera))
    assert err.plane_projection_px < 0.5
    assert err.rotation_deg < 0.25
    assert err.centre_mm < 2.5


@pytest.mark.parametrize("camera", CAMERAS)
def test_reprojection_rms_below_half_pixel(calibrated: Calibrated, camera: str) -> None:
    entry = calibrated.doc.camera(camera)
    assert entry.charuco_views >= 4
    assert 0.0 < entry.reprojection_rms_px < 0.5


@pytest.mark.parametrize("other", ("right", "gloss"))
def test_stereo_extrinsics_match_true_relative_pose(calibrated: Calibrated, other: str) -> None:
    rig = calibrated_rig(calibrated.doc, calibrated.archive.nominal_rig())
    true = calibrated.true_rig
    rot_deg, shift_mm = relative_pose_error(
        rig.cam_left, rig.camera(other), true.cam_left, true.camera(other)
    )
    print(f"left-{other}: relative rotation {rot_deg:.4f} deg, baseline {shift_mm:.3f} mm")
    assert rot_deg < (0.03 if other == "right" else 0.25)
    assert shift_mm < 1.5


def test_charuco_corners_are_within_a_tenth_pixel_of_the_true_projection() -> None:
    from processing.calibration.charuco import detect_charuco
    from processing.calibration.frame_index import BoardDefinition
    from processing.virtual_rig import perturbed_rig
    from processing.virtual_rig.calibration import render_calibration

    rig = perturbed_rig("sixteenth", seed=4)
    cs = render_calibration(rig, kind="charuco", seed=4, n_poses=4, cameras=("left",))
    assert cs.board is not None
    b = cs.board
    board = BoardDefinition(
        squares_x=b.squares_x,
        squares_y=b.squares_y,
        square_mm=b.square_mm,
        marker_mm=b.marker_mm,
        dictionary=b.dictionary,
    )
    errors = []
    for f in cs.frames:
        view = detect_charuco(
            f.image, board, pose_index=f.pose_index, black_level_dn=rig.sensor.black_level_dn
        )
        assert view is not None
        world = view.object_mm @ f.board_to_world[:3, :3].T + f.board_to_world[:3, 3]
        errors.append(view.image_px - rig.cam_left.project(world))
    e = np.concatenate(errors)
    rms = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
    print(f"ChArUco corners vs truth: {rms:.3f} px RMS over {len(e)} corners")
    assert rms < 0.1


def test_nominal_world_frame_is_worse_than_chart_frame(calibrated: Calibrated) -> None:
    """The design-only frame misses by the mounting tolerances; the chart frame removes that."""
    from processing.calibration.solve import CalibrationOptions, build_file, solve_calibration

    sol = solve_calibration(calibrated.archive, CalibrationOptions(world_frame="nominal"))
    doc = build_file(sol, {k: "0" * 64 for k in sol.flats})
    nominal_rig = calibrated_rig(doc, calibrated.archive.nominal_rig())
    chart_rig = calibrated_rig(calibrated.doc, calibrated.archive.nominal_rig())
    true = calibrated.true_rig.cam_left
    nominal_err = camera_error(nominal_rig.cam_left, true).plane_projection_px
    chart_err = camera_error(chart_rig.cam_left, true).plane_projection_px
    assert chart_err < nominal_err / 3


@pytest.mark.parametrize("max_width", (464, 232))
def test_chart_located_on_reduced_frame_within_a_pixel(
    calibrated: Calibrated, max_width: int
) -> None:
    """Full-resolution frames are located block-averaged; the points stay in full-frame pixels."""
    from processing.calibration.calibration_file import load_flat_field
    from processing.calibration.chart_pose import locate_chart
    from processing.calibration.color_correction import reference_patches
    from processing.calibration.flat_field import reflectance_image
    from processing.calibration.frame_index import load_frame, read_index

    folder = calibrated.archive.calibration_path()
    assert folder is not None
    index = read_index(folder)
    frame = index.frames_of("colorchecker_sg", "left")[0]
    refl = reflectance_image(
        load_frame(folder, frame),
        load_flat_field(calibrated.file, calibrated.doc, "left"),
        black_level_dn=calibrated.doc.black_level_dn,
        exposure_s=frame.exposure_s,
    )
    patches = reference_patches({p.name: p.nominal_centre_mm for p in index.colorchecker_sg})
    rig = calibrated_rig(calibrated.doc, calibrated.archive.nominal_rig())
    view = locate_chart(refl, rig.cam_left, patches, max_width=max_width)
    err = view.image_px - calibrated.true_rig.cam_left.project(view.world_mm)
    assert len(view.world_mm) == 140
    assert float(np.sqrt(np.mean(np.sum(err**2, axis=1)))) < 1.0
