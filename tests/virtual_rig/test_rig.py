"""Camera models, presets, perturbation and rig files."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from processing.virtual_rig import (
    Preset,
    RenderError,
    Rig,
    RigFileError,
    load_rig,
    nominal_rig,
    perturbed_rig,
    save_rig,
)


def test_presets_scale_sensor_and_keep_the_field_of_view() -> None:
    full, eighth = nominal_rig("full"), nominal_rig("eighth")
    assert (full.cam_left.width, full.cam_left.height) == (7424, 4924)
    assert (eighth.cam_left.width, eighth.cam_left.height) == (928, 615)
    assert eighth.cam_left.K[0, 0] == pytest.approx(full.cam_left.K[0, 0] / 8)
    width_full = full.cam_left.width * full.cam_left.footprint_mm()
    width_eighth = eighth.cam_left.width * eighth.cam_left.footprint_mm()
    assert width_full == pytest.approx(width_eighth, rel=1e-3)
    assert 175.0 < width_full < 190.0  # the paper's ~180 mm tile
    assert full.cam_left.footprint_mm() == pytest.approx(0.0244, abs=5e-4)  # ~25 µm
    with pytest.raises(RenderError, match="unknown preset"):
        Preset.named("quarter")


def test_design_geometry_distances_and_angles() -> None:
    rig = nominal_rig("sixteenth")
    g, panel = rig.cam_gloss, rig.led_panel
    assert np.linalg.norm(g.centre) == pytest.approx(450.0)
    assert np.linalg.norm(panel.centre_mm) == pytest.approx(450.0)
    for c in (g.centre, panel.centre_mm):
        assert math.degrees(math.acos(c[2] / np.linalg.norm(c))) == pytest.approx(56.2216, abs=1e-3)
    assert g.centre[0] < 0 < panel.centre_mm[0]  # camera left, lamp right (paper's figure)
    for cam in (rig.cam_left, rig.cam_right):
        assert math.degrees(math.acos(cam.centre[2] / np.linalg.norm(cam.centre))) == pytest.approx(
            12.0
        )


def test_project_and_rays_are_inverse_with_distortion(true_sixteenth: Rig) -> None:
    cam = true_sixteenth.cam_left
    assert np.any(cam.dist != 0)
    px = np.array([[0.0, 0.0], [cam.width - 1.0, cam.height - 1.0], [100.5, 33.25]])
    origins, dirs = cam.rays(px)
    pts = origins + 480.0 * dirs
    assert np.allclose(cam.project(pts), px, atol=1e-6)


def test_opencv_pose_projects_like_the_model(true_sixteenth: Rig) -> None:
    cam = true_sixteenth.cam_right
    assert np.linalg.det(cam.R) == pytest.approx(-1.0)  # left-handed world frame
    rvec, tvec = cam.opencv_pose()
    pts = np.array([[10.0, -20.0, 0.0], [-60.0, 40.0, 1.0], [0.0, 0.0, 0.5]])
    flipped = pts * np.array([1.0, 1.0, -1.0])  # the right-handed frame (x, y, -z)
    ocv, _ = cv2.projectPoints(flipped, rvec, tvec, cam.K, cam.dist)
    assert np.allclose(ocv.reshape(-1, 2), cam.project(pts), atol=1e-6)


def test_perturbed_rig_is_deterministic_and_realistically_off(nominal_sixteenth: Rig) -> None:
    a, b, c = (
        perturbed_rig("sixteenth", 1),
        perturbed_rig("sixteenth", 1),
        perturbed_rig("sixteenth", 2),
    )
    assert np.array_equal(a.cam_left.R, b.cam_left.R) and np.array_equal(
        a.led_panel.centre_mm, b.led_panel.centre_mm
    )
    assert not np.array_equal(a.cam_left.t, c.cam_left.t)
    for name in ("left", "right", "gloss"):
        moved = np.linalg.norm(a.camera(name).centre - nominal_sixteenth.camera(name).centre)
        assert 0.01 < moved < 6.0
        rel = a.camera(name).R @ nominal_sixteenth.camera(name).R.T
        angle = math.degrees(math.acos(np.clip((np.trace(rel) - 1) / 2, -1, 1)))
        assert 0.005 < angle < 1.5


def test_rig_file_round_trip(tmp_path: Path, true_sixteenth: Rig) -> None:
    path = tmp_path / "rig.toml"
    save_rig(true_sixteenth, path)
    text = path.read_text()
    assert "translation_world_to_camera_mm" in text and "luminance_cd_m2" in text
    back = load_rig(path)
    for name in ("left", "right", "gloss"):
        a, b = true_sixteenth.camera(name), back.camera(name)
        assert (
            np.allclose(a.K, b.K)
            and np.allclose(a.R, b.R)
            and np.allclose(a.t, b.t)
            and np.allclose(a.dist, b.dist)
        )
    assert np.allclose(back.led_panel.normal, true_sixteenth.led_panel.normal)
    assert back.gloss_polarizer.offset_deg == true_sixteenth.gloss_polarizer.offset_deg
    assert back.preset == true_sixteenth.preset
    assert back.sensor == true_sixteenth.sensor  # 16-bit quarter-DN codes, clip 65532


def test_rig_file_sensor_keys_old_files_and_bad_clip(tmp_path: Path) -> None:
    from processing.virtual_rig.rig_file import rig_from_dict, rig_to_dict

    data = rig_to_dict(nominal_rig("eighth"))
    assert data["sensor"]["max_dn"] == 65532 and data["sensor"]["bits"] == 16
    # Written before the sensor had max_dn: the clip was 2**bits - 1 (a 14-bit binned mean).
    old = {**data, "sensor": {**data["sensor"], "bits": 14, "black_level_dn": 600.0}}
    del old["sensor"]["max_dn"]
    assert rig_from_dict(old).sensor.max_dn == 16383
    bad = {**data, "sensor": {**data["sensor"], "bits": 14}}  # 65532 does not fit 14 bits
    with pytest.raises(RigFileError, match=r"manifest: sensor: sensor max_dn 65532 .* 14 bits"):
        rig_from_dict(bad, source="manifest")


def test_rig_file_errors_name_file_and_key(tmp_path: Path, nominal_sixteenth: Rig) -> None:
    path = tmp_path / "rig.toml"
    save_rig(nominal_sixteenth, path)
    path.write_text(path.read_text().replace("f_number =", "f_stop ="))
    with pytest.raises(RigFileError, match=r"rig.toml: key cameras\.left\.f_number"):
        load_rig(path)
    with pytest.raises(RigFileError, match="cannot read"):
        load_rig(tmp_path / "missing.toml")
    (tmp_path / "bad.toml").write_text("schema = [")
    with pytest.raises(RigFileError, match="not valid TOML"):
        load_rig(tmp_path / "bad.toml")


def test_stage_moves_the_whole_rig(nominal_sixteenth: Rig) -> None:
    moved = nominal_sixteenth.at_stage((100.0, -50.0))
    shift = np.array([100.0, -50.0, 0.0])
    for name in ("left", "right", "gloss"):
        assert np.allclose(moved.camera(name).centre, nominal_sixteenth.camera(name).centre + shift)
        assert np.allclose(
            moved.camera(name).project(shift[None]),
            nominal_sixteenth.camera(name).project(np.zeros((1, 3))),
        )
    assert np.allclose(moved.led_panel.centre_mm, nominal_sixteenth.led_panel.centre_mm + shift)
