"""The calibration file round-trips, refuses bad files, and refuses archives it does not fit."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import typer
from calibration_fixtures import Calibrated
from typer.testing import CliRunner

from processing.calibration.calibration_file import (
    load_flat_field,
    read_calibration,
    write_calibration,
)
from processing.calibration.errors import CalibrationFileError, CalibrationMismatchError
from processing.calibration.rig_match import check_calibration_matches
from processing.cli_calibrate import register


@pytest.fixture
def calibration_copy(calibrated: Calibrated, tmp_path: Path) -> Path:
    """A private copy of the written calibration folder, free to break."""
    folder = tmp_path / "cal"
    shutil.copytree(calibrated.file.parent, folder)
    return folder / "calibration.json"


def test_file_round_trips(calibrated: Calibrated, tmp_path: Path) -> None:
    doc = read_calibration(calibrated.file)
    assert doc == calibrated.doc
    for key, (flat, *_) in calibrated.solution.flats.items():
        back = load_flat_field(calibrated.file, doc, key)
        assert np.array_equal(back.relative, flat.relative)
        assert np.allclose(back.peak_dn_per_s, flat.peak_dn_per_s)
    # Writing what was read gives the same document again.
    copy = tmp_path / "again" / "calibration.json"
    shutil.copytree(calibrated.file.parent, copy.parent)
    write_calibration(copy, doc)
    assert read_calibration(copy) == doc


def test_file_records_where_it_came_from(calibrated: Calibrated) -> None:
    import hashlib

    manifest = calibrated.archive.root / "manifest.json"
    assert (
        calibrated.doc.source.manifest_sha256 == hashlib.sha256(manifest.read_bytes()).hexdigest()
    )
    assert calibrated.doc.rig.preset == "sixteenth"
    assert {c.name for c in calibrated.doc.cameras} == {"left", "right", "gloss"}
    assert calibrated.doc.camera("left").width_px == 464


def test_unknown_key_is_refused_naming_it(calibration_copy: Path) -> None:
    data = json.loads(calibration_copy.read_text())
    data["cameras"][0]["focal_mm"] = 85.0
    calibration_copy.write_text(json.dumps(data))
    with pytest.raises(CalibrationFileError, match=r"calibration.json: key cameras\.0\.focal_mm"):
        read_calibration(calibration_copy)


def test_unknown_format_version_is_refused(calibration_copy: Path) -> None:
    data = json.loads(calibration_copy.read_text())
    data["format_version"] = 2
    calibration_copy.write_text(json.dumps(data))
    with pytest.raises(CalibrationFileError, match="format_version"):
        read_calibration(calibration_copy)


def test_altered_flat_field_is_refused(calibration_copy: Path) -> None:
    doc = read_calibration(calibration_copy)
    flat = calibration_copy.parent / doc.flat_field_entry("left").file
    data = bytearray(flat.read_bytes())
    data[-1] ^= 0xFF
    flat.write_bytes(bytes(data))
    with pytest.raises(CalibrationFileError, match=r"flat_left\.tiff: SHA-256"):
        load_flat_field(calibration_copy, doc, "left")


def test_matching_archive_is_accepted(calibrated: Calibrated) -> None:
    check_calibration_matches(calibrated.doc, calibrated.archive.manifest, where="cal.json")


def test_other_preset_is_refused_naming_it(calibrated: Calibrated) -> None:
    m = calibrated.archive.manifest
    other = m.model_copy(update={"rig": m.rig.model_copy(update={"preset": "eighth"})})
    with pytest.raises(
        CalibrationMismatchError,
        match=r"cal\.json: .*preset: calibration 'sixteenth', archive 'eighth'",
    ):
        check_calibration_matches(calibrated.doc, other, where="cal.json")


def test_other_image_size_is_refused_naming_camera_and_sizes(calibrated: Calibrated) -> None:
    m = calibrated.archive.manifest
    frames = tuple(
        f.model_copy(update={"shape": (615, 928, *f.shape[2:])}) if f.meta.camera == "gloss" else f
        for f in m.capture.frames
    )
    other = m.model_copy(update={"capture": m.capture.model_copy(update={"frames": frames})})
    with pytest.raises(
        CalibrationMismatchError, match=r"camera gloss: image size 464 x 307 .*928 x 615"
    ):
        check_calibration_matches(calibrated.doc, other, where="cal.json")


def test_other_nominal_rig_is_refused(calibrated: Calibrated) -> None:
    m = calibrated.archive.manifest
    geometry = json.loads(json.dumps(m.rig.geometry))
    geometry["cameras"]["left"]["fx_px"] += 10.0
    other = m.model_copy(update={"rig": m.rig.model_copy(update={"geometry": geometry})})
    with pytest.raises(CalibrationMismatchError, match=r"rig: the archive's nominal rig"):
        check_calibration_matches(calibrated.doc, other, where="cal.json")


def _app() -> typer.Typer:
    app = typer.Typer()

    @app.callback()
    def root() -> None:
        """Test root."""

    register(app)
    return app


def test_frames_of_another_code_width_are_refused_naming_the_frame(
    simulated_archive: Path, tmp_path: Path
) -> None:
    """14-bit DN calibration frames cannot calibrate a 1/16 archive (16-bit quarter-DN codes)."""
    from processing.archive.reader import open_archive
    from processing.calibration.errors import CalibrationInputError
    from processing.calibration.solve import solve_calibration

    root = tmp_path / "scan"
    shutil.copytree(simulated_archive, root)
    index_path = root / "calibration" / "calibration.json"
    index = json.loads(index_path.read_text())
    index["frames"][0]["bits"] = 14
    index_path.write_text(json.dumps(index))
    name = index["frames"][0]["name"]
    with pytest.raises(CalibrationInputError, match=rf"frame {name} holds 14-bit codes.*16-bit"):
        solve_calibration(open_archive(root))


def test_cli_writes_calibration_and_prints_figures(simulated_archive: Path, tmp_path: Path) -> None:
    out = tmp_path / "c" / "calibration.json"
    result = CliRunner().invoke(_app(), ["calibrate", str(simulated_archive), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "ΔE2000 mean" in result.output
    doc = read_calibration(out)
    assert all(c.reprojection_rms_px < 0.5 for c in doc.cameras)


def test_cli_error_is_one_line_exit_2(tmp_path: Path) -> None:
    result = CliRunner().invoke(_app(), ["calibrate", str(tmp_path / "nothing")])
    assert result.exit_code == 2
    assert "error:" in result.output
    assert "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1
