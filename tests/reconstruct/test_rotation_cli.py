"""``paintscan rotation-consistency`` on stitched folders on disk, and the report's table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import typer
from scipy.ndimage import gaussian_filter
from typer.testing import CliRunner

from processing import cli_export, cli_rotation
from processing.stitched_maps import write_stitched_maps

ORIGINS = {0: (40, 30), 90: (46, 35), 180: (38, 41), 270: (44, 28)}


def _app() -> typer.Typer:
    app = typer.Typer()

    @app.callback()
    def root() -> None:
        """paintscan (test)"""

    cli_rotation.register(app)
    cli_export.register(app)
    return app


@pytest.fixture(scope="module")
def scans(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    """Four stitched folders: crops of one painting at known offsets, turned CCW by 0..270°."""
    rng = np.random.default_rng(3)
    shape = (220, 220)
    albedo = 0.2 + 0.6 * np.clip(
        gaussian_filter(rng.normal(size=(*shape, 3)), (3, 3, 0)) + 0.5, 0, 1
    )
    height = (300.0 * gaussian_filter(rng.normal(size=shape), 4)).astype(np.float32)
    gloss = (1.0 + gaussian_filter(rng.normal(size=shape), 2)).astype(np.float32)
    root = tmp_path_factory.mktemp("rot")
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
        t = {n: np.ascontiguousarray(np.rot90(a, k, axes=(0, 1))) for n, a in crop.items()}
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
