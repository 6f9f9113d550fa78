"""A print package read back from disk: every page, the resolutions, the mappings, the slices."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import png
import pytest
import tifffile
from typer.testing import CliRunner

from edge.cli import app
from processing.export.gloss_mapping import measured_gloss_range
from processing.export.print_package import ExportOptions, make_print_package
from processing.export.printer_profile import default_printer_profile, fit_glossmeter
from processing.export.voxel_slices import CLEAR, EMPTY, MATERIAL_RGB, WHITE
from processing.stitched_maps import write_stitched_maps

PIXEL_MM = 0.025
H, W = 360, 540  # 9 x 13.5 mm


@pytest.fixture(scope="module")
def stitched(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("stitched") / "maps"
    yy, xx = np.mgrid[0:H, 0:W]
    color = np.stack([xx / W, yy / H, np.full_like(xx, 0.4, dtype=float)], axis=-1)
    # Terraces of known height: 0, 100, 250 and 400 µm bands along x.
    height = np.choose(np.minimum(xx * 4 // W, 3), [0.0, 100.0, 250.0, 400.0]).astype(np.float32)
    gloss = (xx / (W - 1)).astype(np.float32)  # matte on the left, glossy on the right
    zeros = np.zeros((H, W), dtype=np.uint8)
    write_stitched_maps(
        path,
        painting="terraces",
        pixel_mm=PIXEL_MM,
        color_linear=np.round(color * 65535).astype(np.uint16),
        height_um=height,
        gloss=gloss,
        mask_normal=zeros,
        mask_shadow=zeros,
        coverage=zeros + 1,
    )
    return path


@pytest.fixture(scope="module")
def package(stitched: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pkg") / "print"
    make_print_package(
        stitched,
        default_printer_profile(),
        out,
        options=ExportOptions(voxel_slices=True, png_slices=True),
    )
    return out


def expected_shape() -> tuple[int, int]:
    pitch = default_printer_profile().pixel_mm
    return round(H * PIXEL_MM / pitch), round(W * PIXEL_MM / pitch)


def read_pages(path: Path) -> list[np.ndarray]:
    with tifffile.TiffFile(path) as tif:
        return [page.asarray() for page in tif.pages]


def test_every_page_reads_back_at_the_print_resolution(package: Path) -> None:
    files = ["color.tif", "height.tif", "gloss_print_value.tif", "gloss_layers.tif"]
    for name in [*files, "slices/voxels.tif"]:
        with tifffile.TiffFile(package / name) as tif:
            assert len(tif.pages) >= 1
            for page in tif.pages:
                assert page.shape[:2] == expected_shape(), name
                x_res = page.tags["XResolution"].value
                per_cm = x_res[0] / x_res[1]
                assert per_cm * 2.54 == pytest.approx(450.0, rel=1e-6), name
                assert page.tags["ResolutionUnit"].value == 3  # centimetre
                page.asarray()


def test_manifest_checksums_match_the_files(package: Path) -> None:
    manifest = json.loads((package / "manifest.json").read_text())
    assert manifest["resolution"]["dpi"] == 450
    assert len(manifest["files"]) > 5
    for entry in manifest["files"].values():
        data = (package / entry["path"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == entry["sha256"]
        assert len(data) == entry["bytes"]


def test_color_is_tagged_with_its_icc_profile(package: Path) -> None:
    with tifffile.TiffFile(package / "color.tif") as tif:
        page = tif.pages[0]
        assert page.shape[2] == 3
        assert 34675 in page.tags  # InterColorProfile
        color = page.asarray()
    # Red rises left to right, green top to bottom, as in the linear input.
    assert color[:, -5, 0].mean() > color[:, 5, 0].mean() + 150
    assert color[-5, :, 1].mean() > color[5, :, 1].mean() + 150


def test_height_scale_in_metadata_recovers_the_terraces(package: Path) -> None:
    manifest = json.loads((package / "manifest.json").read_text())
    scale = manifest["height"]["scale_um_per_count"]
    assert scale == pytest.approx(5000.0 / 65535)
    with tifffile.TiffFile(package / "height.tif") as tif:
        page = tif.pages[0]
        assert page.dtype == np.uint16
        assert f"value * {scale!r}" in page.description
        height = page.asarray().astype(np.float64) * scale
    cols = expected_shape()[1]
    for band, want in enumerate([0.0, 100.0, 250.0, 400.0]):
        centre = int((band + 0.5) * cols / 4)
        assert np.median(height[:, centre]) == pytest.approx(want, abs=0.1)


def test_gloss_print_values_follow_the_inverse_glossmeter_fit(package: Path) -> None:
    profile = default_printer_profile()
    fit = fit_glossmeter(profile.glossmeter)
    pv = read_pages(package / "gloss_print_value.tif")[0].astype(np.float64)
    cols = pv.shape[1]
    # The input gloss is the column fraction; the left edge maps to the printable minimum.
    x_frac = (np.arange(cols) + 0.5) / cols
    target_gu = profile.printable_gloss.min_gu + x_frac * (
        profile.printable_gloss.max_gu - profile.printable_gloss.min_gu
    )
    expected = fit.print_value(target_gu)
    assert np.abs(pv[H // 4] - expected).max() <= 1.5


def test_gloss_layers_are_one_full_page_and_six_dithered_bilevel_pages(package: Path) -> None:
    pages = read_pages(package / "gloss_layers.tif")
    assert len(pages) == 7
    assert all(p.dtype == bool for p in pages)
    assert pages[0].all()
    pv = read_pages(package / "gloss_print_value.tif")[0].astype(np.float64)
    want = 1.0 - pv / 100.0
    for page in pages[1:]:
        assert abs(page.mean() - want.mean()) <= 0.01
        # Matte (left) gets more clear ink than glossy (right).
        assert page[:, :40].mean() > page[:, -40:].mean() + 0.5


def test_voxel_stack_puts_color_on_white_at_each_pixels_height(package: Path) -> None:
    pages = np.stack(read_pages(package / "slices/voxels.tif"))
    layer_um = default_printer_profile().layer_thickness_um
    assert pages.shape[0] == int(400.0 // layer_um) + 1
    cols = pages.shape[2]
    for band, height in enumerate([0.0, 100.0, 250.0, 400.0]):
        column = pages[:, :, int((band + 0.5) * cols / 4)]
        top = int(height // layer_um)
        assert (column[:top] == WHITE).all()
        assert ((column[top] != EMPTY) & (column[top] != CLEAR)).all()
        assert (column[top + 1 :] == EMPTY).all()


def test_png_slices_show_the_same_materials_as_the_tiff_stack(package: Path) -> None:
    pages = read_pages(package / "slices/voxels.tif")
    pngs = sorted((package / "slices/png").glob("slice_*.png"))
    assert len(pngs) == len(pages)
    palette = np.array([MATERIAL_RGB[k] for k in sorted(MATERIAL_RGB)], dtype=np.uint8)
    for index in (0, len(pages) // 2, len(pages) - 1):
        width, height, rows, info = png.Reader(filename=str(pngs[index])).read()
        assert (height, width) == pages[index].shape
        indices = np.vstack([np.frombuffer(bytes(r), dtype=np.uint8) for r in rows])
        np.testing.assert_array_equal(indices, pages[index])
        assert np.array_equal(np.array(info["palette"], dtype=np.uint8)[:, :3], palette)


def test_reference_range_is_the_measured_min_and_max(stitched: Path) -> None:
    gloss = tifffile.imread(stitched / "gloss.tif")
    reference = measured_gloss_range(gloss)
    assert reference.low == 0.0 and reference.high == 1.0


def test_cli_export_writes_a_package(stitched: Path, tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["export", str(stitched), "--out", str(tmp_path / "p")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "p" / "manifest.json").is_file()
    assert "print package" in result.output


def test_cli_export_names_a_missing_stitched_folder(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["export", str(tmp_path / "absent")])
    assert result.exit_code == 2
    assert "absent: not a stitched folder" in result.output
    assert "Traceback" not in result.output


def test_cli_export_names_a_bad_printer_key(stitched: Path, tmp_path: Path) -> None:
    profile = tmp_path / "p.toml"
    profile.write_text('name = "x"\ndpi = 3\n', encoding="utf-8")
    result = CliRunner().invoke(app, ["export", str(stitched), "--printer", str(profile)])
    assert result.exit_code == 2
    assert "unknown key 'dpi'" in result.output
