"""``paintscan rotation-consistency`` on stitched folders and tile maps on disk, and the report."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import typer
from scipy.ndimage import gaussian_filter
from typer.testing import CliRunner

from processing import cli_export, cli_rotation
from processing.stitched_maps import write_stitched_maps
from processing.tile_maps import OPTIONAL_FILES, TileMaps, TileMapsInfo, write_tile_maps

ORIGINS = {0: (40, 30), 90: (46, 35), 180: (38, 41), 270: (44, 28)}


def _app() -> typer.Typer:
    app = typer.Typer()

    @app.callback()
    def root() -> None:
        """paintscan (test)"""

    cli_rotation.register(app)
    cli_export.register(app)
    return app


def _turned_crops() -> dict[int, dict[str, np.ndarray]]:
    """Crops of one painting at known offsets (100 x 140 px), turned CCW by 0..270°."""
    rng = np.random.default_rng(3)
    shape = (220, 220)
    albedo = 0.2 + 0.6 * np.clip(
        gaussian_filter(rng.normal(size=(*shape, 3)), (3, 3, 0)) + 0.5, 0, 1
    )
    height = (300.0 * gaussian_filter(rng.normal(size=shape), 4)).astype(np.float32)
    gloss = (1.0 + gaussian_filter(rng.normal(size=shape), 2)).astype(np.float32)
    out = {}
    for rot, (r, c) in ORIGINS.items():
        k = rot // 90
        sl = (slice(r, r + 100), slice(c, c + 140))
        crop = {
            "color_linear": np.round(albedo[sl] * 65535).astype(np.uint16),
            "height_um": height[sl],
            "gloss": gloss[sl],
            "mask_normal": np.zeros((100, 140), np.uint8),
            "mask_shadow": np.zeros((100, 140), np.uint8),
            "coverage": np.ones((100, 140), np.uint8),
        }
        out[rot] = {n: np.ascontiguousarray(np.rot90(a, k, axes=(0, 1))) for n, a in crop.items()}
    return out


@pytest.fixture(scope="module")
def scans(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    """Four stitched folders of the turned crops."""
    root = tmp_path_factory.mktemp("rot")
    out = {}
    for rot, t in _turned_crops().items():
        folder = root / f"rot{rot:03d}"
        write_stitched_maps(
            folder,
            painting="constructed",
            pixel_mm=0.4,
            color_linear=t["color_linear"],
            height_um=t["height_um"],
            gloss=t["gloss"],
            mask_normal=t["mask_normal"],
            mask_shadow=t["mask_shadow"],
            coverage=t["coverage"],
        )
        out[rot] = folder
    return out


def test_the_command_prints_and_writes_the_table_of_every_pair(
    scans: dict[int, Path], tmp_path: Path
) -> None:
    table = tmp_path / "rot.json"
    args = [str(p) for p in scans.values()]
    result = CliRunner().invoke(
        _app(),
        ["rotation-consistency", *args, "--rotations", "0,90,180,270", "--json", str(table)],
    )
    assert result.exit_code == 0, result.output
    assert "I270 - I90" in result.output
    doc = json.loads(table.read_text())
    assert [p["pair"] for p in doc["pairs"]][:3] == ["I90 - I0", "I180 - I0", "I270 - I0"]
    for p in doc["pairs"]:
        assert p["unmasked"]["std_pct"] < 0.05  # of a 15 % spread: 0.003 px residual shifts
    for s in doc["scans"]:
        r0, c0 = ORIGINS[0]
        r, c = ORIGINS[s["rotation_deg"]]
        assert s["shift_px"] == pytest.approx([r - r0, c - c0], abs=0.05)


def test_the_report_shows_the_rotation_table(scans: dict[int, Path], tmp_path: Path) -> None:
    table = tmp_path / "rot.json"
    args = [str(p) for p in scans.values()]
    runner = CliRunner()
    first = runner.invoke(
        _app(), ["rotation-consistency", *args, "--rotations", "0,90,180,270", "--json", str(table)]
    )
    assert first.exit_code == 0, first.output
    report = runner.invoke(
        _app(),
        ["report", str(scans[0]), "--out", str(tmp_path / "rep"), "--rotation-table", str(table)],
    )
    assert report.exit_code == 0, report.output
    page = (tmp_path / "rep" / "report.html").read_text()
    assert "<h2>Rotation consistency</h2>" in page
    assert "I270 - I90 (unmasked in both)" in page and "I90 - I0 (all, infill included)" in page


def test_a_folder_that_is_no_scan_is_named_without_a_traceback(
    scans: dict[int, Path], tmp_path: Path
) -> None:
    bogus = tmp_path / "not_a_scan"
    bogus.mkdir()
    result = CliRunner().invoke(
        _app(), ["rotation-consistency", str(scans[0]), str(bogus), "--rotations", "0,90"]
    )
    assert result.exit_code == 2
    text = result.output.replace("\n", "")
    assert "not_a_scan" in text and "not a stitched folder" in text
    assert "Traceback" not in result.output
    unknown = CliRunner().invoke(_app(), ["rotation-consistency", str(scans[0]), str(scans[90])])
    assert unknown.exit_code == 2 and "give --rotations" in unknown.output.replace("\n", "")


JUNK = (slice(20, 40), slice(30, 60))  # in the 90° scan's own frame


@pytest.fixture(scope="module")
def tile_scans(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    """Four tile-maps folders of the turned crops; the 90° scan's gloss is junk in JUNK,
    recorded only by its ``mask_infilled`` (as a lobe off the panel would be)."""
    root = tmp_path_factory.mktemp("rot_tiles")
    out = {}
    for rot, t in _turned_crops().items():
        shape = t["gloss"].shape
        gloss = t["gloss"].copy()
        infilled = np.zeros(shape, np.uint8)
        if rot == 90:
            gloss[JUNK] = 4.0
            infilled[JUNK] = 1
        info = TileMapsInfo(
            tile_id="r00_c00",
            row=0,
            col=0,
            stage_commanded_mm=(0.0, 0.0),
            pixel_mm=0.4,
            shape=shape,
            origin_mm=(0.0, 0.0),
            simulated=True,
        )
        maps = TileMaps(
            info=info,
            color_linear=t["color_linear"],
            height_um=t["height_um"],
            gloss=gloss,
            mask_normal=t["mask_normal"],
            mask_shadow=t["mask_shadow"],
            quality=np.ones(shape, np.float32),
            valid=t["coverage"],
            mask_infilled=infilled,
        )
        out[rot] = root / f"rot{rot:03d}"
        write_tile_maps(out[rot], maps, exr=False)
    return out


def _unmasked_std_pct(folders: list[Path], table: Path) -> list[float]:
    args = ["--rotations", "0,90,180,270", "--json", str(table)]
    result = CliRunner().invoke(_app(), ["rotation-consistency", *map(str, folders), *args])
    assert result.exit_code == 0, result.output
    return [p["unmasked"]["std_pct"] for p in json.loads(table.read_text())["pairs"]]


def test_tile_maps_count_every_infilled_pixel_as_masked(
    tile_scans: dict[int, Path], tmp_path: Path
) -> None:
    stds = _unmasked_std_pct(list(tile_scans.values()), tmp_path / "rot.json")
    assert max(stds) < 0.05  # the junk gloss is recorded as infilled: left out


def test_tile_maps_without_mask_infilled_fall_back_to_normal_and_shadow(
    tile_scans: dict[int, Path], tmp_path: Path
) -> None:
    old = {}
    for rot, folder in tile_scans.items():  # an older set: no mask_infilled.tif
        old[rot] = tmp_path / folder.name
        shutil.copytree(
            folder, old[rot], ignore=shutil.ignore_patterns(OPTIONAL_FILES["mask_infilled"])
        )
    stds = _unmasked_std_pct(list(old.values()), tmp_path / "rot.json")
    # The junk (600 px of ~13 000) now counts as measured: every pair with I90 differs.
    assert min(stds[0], stds[3], stds[5]) > 1.0
    assert max(stds[1], stds[2], stds[4]) < 0.05
