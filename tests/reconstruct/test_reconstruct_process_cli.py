"""``paintscan process`` on a SIMULATED archive (1/16, 2 tiles), calibrated by the calibration area.

The process path reads only the archive and the calibration file, never the truth.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import tifffile
import typer
from typer.testing import CliRunner

from processing.archive.reader import open_archive
from processing.calibration.solve import solve_calibration, write_solution
from processing.cli_process import register
from processing.reconstruct.tile_pipeline import default_calibration_path
from processing.synthetic.simulate_scan import SimulationRequest, simulate_scan
from processing.tile_maps import read_tile_maps


def _app() -> typer.Typer:
    app = typer.Typer()

    @app.callback()
    def root() -> None:
        """paintscan (test)"""

    register(app)
    return app


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("tile_maps"))
    cal = default_calibration_path(open_archive(src)).parent
    shutil.copytree(cal, dst.with_name(dst.name + ".calibration"))
    return dst


@pytest.fixture(scope="module")
def archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("process") / "scan"
    simulate_scan(
        SimulationRequest(
            out=out, preset="sixteenth", tiles=(2, 1), seed=2, workers=2, contact_sheet=False
        )
    )
    arc = open_archive(out)
    target = default_calibration_path(arc)
    target.parent.mkdir(parents=True)
    write_solution(solve_calibration(arc), target)
    return out


@pytest.fixture(scope="module")
def processed(archive: Path) -> tuple[Path, str]:
    result = CliRunner().invoke(_app(), ["process", str(archive), "--workers", "1"])
    return archive, result.output + f"\nexit={result.exit_code}"


def test_process_writes_every_tile_in_the_tile_maps_format(processed: tuple[Path, str]) -> None:
    archive, output = processed
    assert "exit=0" in output, output
    for tid in ("r00_c00", "r00_c01"):
        maps = read_tile_maps(archive / "tile_maps" / tid)
        assert maps.info.pixel_mm == pytest.approx(0.4)
        assert maps.height_um.dtype == np.float32 and np.isfinite(maps.height_um).all()
        assert maps.valid.mean() > 0.9
        assert 0.0 < maps.mask_normal.mean() < 0.5
        assert maps.mask_infilled is not None  # contains the normal and shadow masks
        assert not ((maps.mask_normal | maps.mask_shadow) & ~maps.mask_infilled.astype(bool)).any()
        assert np.isfinite(maps.gloss[maps.valid > 0]).mean() > 0.95
        assert (archive / "tile_maps" / tid / "height_um.exr").is_file()
    info = json.loads((archive / "tile_maps" / "tilemaps.json").read_text())
    assert [t["tile_id"] for t in info["planned"]] == ["r00_c00", "r00_c01"]


def test_process_skips_tiles_already_done(processed: tuple[Path, str]) -> None:
    archive, _ = processed
    result = CliRunner().invoke(_app(), ["process", str(archive)])
    assert result.exit_code == 0, result.output
    assert "2 tile(s) already done" in result.output


def test_a_corrupt_frame_names_the_tile_and_file_and_the_other_tile_goes_on(
    archive: Path, tmp_path: Path
) -> None:
    copy = _copy(archive, tmp_path / "scan")
    bad = copy / "tiles" / "r00_c01" / "left_fringe_h_p16_s2.tiff"
    bad.write_bytes(bad.read_bytes()[:1000])
    result = CliRunner().invoke(_app(), ["process", str(copy)])
    assert result.exit_code == 1
    assert "tile r00_c01" in result.output and "left_fringe_h_p16_s2.tiff" in result.output
    assert "Traceback" not in result.output
    assert (copy / "tile_maps" / "r00_c00" / "tile.json").is_file()
    assert not (copy / "tile_maps" / "r00_c01" / "tile.json").exists()


def test_a_frame_of_the_wrong_size_names_the_tile_and_file(archive: Path, tmp_path: Path) -> None:
    copy = _copy(archive, tmp_path / "scan")
    bad = copy / "tiles" / "r00_c00" / "right_fringe_v_p16_s0.tiff"
    tifffile.imwrite(bad, np.full((100, 120), 700, np.uint16))
    result = CliRunner().invoke(_app(), ["process", str(copy)])
    assert result.exit_code == 1
    text = result.output.replace("\n", "")
    assert "tile r00_c00" in text and "right_fringe_v_p16_s0.tiff" in text and "shape" in text
    assert (copy / "tile_maps" / "r00_c01" / "tile.json").is_file()


def test_a_calibration_that_does_not_match_the_archive_is_refused(
    archive: Path, tmp_path: Path
) -> None:
    copy = _copy(archive, tmp_path / "scan")
    cal = default_calibration_path(open_archive(copy))
    doc = json.loads(cal.read_text())
    doc["cameras"][0]["width_px"] += 8
    cal.write_text(json.dumps(doc))
    result = CliRunner().invoke(_app(), ["process", str(copy)])
    assert result.exit_code == 2
    assert str(cal) in result.output.replace("\n", "") and "image size" in result.output
    assert not (copy / "tile_maps" / "r00_c00").exists()
