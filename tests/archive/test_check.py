"""Each way of breaking an archive is found by check_archive, named and located."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import tifffile

from processing.archive.digest import file_sha256
from processing.archive.validate import Problem, check_archive, is_clean

TILE = "tiles/r00_c00"


def _edit_json(path: Path, edit: Callable[[dict], None]) -> None:  # type: ignore[type-arg]
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def _rewrite_frame(root: Path, name: str, image: np.ndarray, description: str | None) -> None:
    """Replace a frame's file and update tile.json so only the intended fault remains."""
    path = root / TILE / f"{name}.tiff"
    tifffile.imwrite(path, image, description=description, metadata=None)

    def fix(d: dict) -> None:  # type: ignore[type-arg]
        for e in d["frames"]:
            if e["meta"]["name"] == name:
                e["sha256"] = file_sha256(path)
                e["bytes"] = path.stat().st_size

    _edit_json(root / TILE / "tile.json", fix)


def _original_description(root: Path, name: str) -> str:
    with tifffile.TiffFile(root / TILE / f"{name}.tiff") as tif:
        return str(tif.pages.first.description)


def delete_frame(root: Path) -> None:
    (root / TILE / "left_color.tiff").unlink()


def flip_a_byte(root: Path) -> None:
    path = root / TILE / "left_color.tiff"
    data = bytearray(path.read_bytes())
    data[-1] ^= 0x01
    path.write_bytes(bytes(data))


def truncate_tiff(root: Path) -> None:
    path = root / TILE / "left_color.tiff"
    path.write_bytes(path.read_bytes()[:-100])


def unknown_manifest_key(root: Path) -> None:
    _edit_json(root / "manifest.json", lambda d: d.update(colour_profile="sRGB"))


def unknown_nested_key(root: Path) -> None:
    _edit_json(root / "manifest.json", lambda d: d["painting"].update(varnish="dammar"))


def missing_manifest_key(root: Path) -> None:
    _edit_json(root / "manifest.json", lambda d: d.pop("capture"))


def wrong_manifest_value(root: Path) -> None:
    _edit_json(root / "manifest.json", lambda d: d["grid"].update(overlap=1.5))


def manifest_not_json(root: Path) -> None:
    (root / "manifest.json").write_text('{"format": "paintscan-scan-archive",')


def tile_outside_grid(root: Path) -> None:
    shutil.copytree(root / TILE, root / "tiles" / "r07_c00")


def tile_folder_not_in_manifest(root: Path) -> None:
    (root / "tiles" / "scratch").mkdir()


def tile_dropped_from_manifest(root: Path) -> None:
    _edit_json(root / "manifest.json", lambda d: d["grid"]["tiles"].pop())


def duplicate_tile_in_manifest(root: Path) -> None:
    _edit_json(root / "manifest.json", lambda d: d["grid"]["tiles"].append(d["grid"]["tiles"][0]))


def duplicate_tile_folder(root: Path) -> None:
    shutil.rmtree(root / "tiles" / "r00_c01")
    shutil.copytree(root / TILE, root / "tiles" / "r00_c01")


def missing_tile(root: Path) -> None:
    shutil.rmtree(root / "tiles" / "r01_c00")


def missing_tile_record(root: Path) -> None:
    (root / TILE / "tile.json").unlink()


def invalid_tile_record(root: Path) -> None:
    _edit_json(root / TILE / "tile.json", lambda d: d.update(operator="anna"))


def frame_listed_twice(root: Path) -> None:
    _edit_json(root / TILE / "tile.json", lambda d: d["frames"].append(d["frames"][0]))


def unreadable_tiff(root: Path) -> None:
    path = root / TILE / "left_color.tiff"
    path.write_bytes(b"this is not a TIFF" * 50)

    def fix(d: dict) -> None:  # type: ignore[type-arg]
        for e in d["frames"]:
            if e["file"] == "left_color.tiff":
                e["sha256"], e["bytes"] = file_sha256(path), path.stat().st_size

    _edit_json(root / TILE / "tile.json", fix)


def metadata_stripped(root: Path) -> None:
    img = tifffile.imread(root / TILE / "left_color.tiff")
    _rewrite_frame(root, "left_color", img, None)


def metadata_disagrees(root: Path) -> None:
    img = tifffile.imread(root / TILE / "gloss_pol0.tiff")
    desc = _original_description(root, "gloss_pol0").replace(
        '"exposure_s": 0.1', '"exposure_s": 0.2'
    )
    _rewrite_frame(root, "gloss_pol0", img, desc)


def wrong_shape(root: Path) -> None:
    desc = _original_description(root, "left_color")
    _rewrite_frame(root, "left_color", np.zeros((6, 8, 3), np.uint16), desc)


def wrong_dtype(root: Path) -> None:
    desc = _original_description(root, "left_color")
    _rewrite_frame(root, "left_color", np.zeros((12, 16, 3), np.uint8), desc)


def value_beyond_the_sensors_clip(root: Path) -> None:
    desc = _original_description(root, "left_color")  # 1/16: 16-bit codes, clip 65532
    _rewrite_frame(root, "left_color", np.full((12, 16, 3), 65535, np.uint16), desc)


def stray_file(root: Path) -> None:
    (root / TILE / "notes.txt").write_text("lens cap was on\n")


def calibration_changed(root: Path) -> None:
    (root / "calibration" / "spectralon_left.txt").write_text("changed\n")


def calibration_gone(root: Path) -> None:
    shutil.rmtree(root / "calibration")


BREAKAGES: list[tuple[Callable[[Path], None], str, str]] = [
    (delete_frame, "frame-missing", f"{TILE}/left_color.tiff"),
    (flip_a_byte, "frame-checksum", f"{TILE}/left_color.tiff"),
    (truncate_tiff, "frame-truncated", f"{TILE}/left_color.tiff"),
    (unknown_manifest_key, "manifest-unknown-key", "manifest.json: colour_profile"),
    (unknown_nested_key, "manifest-unknown-key", "manifest.json: painting.varnish"),
    (missing_manifest_key, "manifest-missing-key", "manifest.json"),
    (wrong_manifest_value, "manifest-invalid", "manifest.json: grid.overlap"),
    (manifest_not_json, "manifest-unreadable", "manifest.json"),
    (tile_outside_grid, "tile-outside-grid", "tiles/r07_c00"),
    (tile_folder_not_in_manifest, "tile-unknown", "tiles/scratch"),
    (tile_dropped_from_manifest, "tile-not-in-manifest", "tiles/r01_c00"),
    (duplicate_tile_in_manifest, "grid-duplicate-tile", "manifest.json: grid.tiles[4]"),
    (duplicate_tile_folder, "tile-duplicate", "tiles/r00_c01"),
    (missing_tile, "tile-missing", "tiles/r01_c00"),
    (missing_tile_record, "tile-record-missing", f"{TILE}/tile.json"),
    (invalid_tile_record, "tile-record-invalid", f"{TILE}/tile.json"),
    (frame_listed_twice, "frame-duplicate", f"{TILE}/tile.json"),
    (unreadable_tiff, "frame-unreadable", f"{TILE}/left_color.tiff"),
    (metadata_stripped, "frame-metadata-missing", f"{TILE}/left_color.tiff"),
    (metadata_disagrees, "frame-metadata", f"{TILE}/gloss_pol0.tiff"),
    (wrong_shape, "frame-layout", f"{TILE}/left_color.tiff"),
    (wrong_dtype, "frame-layout", f"{TILE}/left_color.tiff"),
    (value_beyond_the_sensors_clip, "frame-range", f"{TILE}/left_color.tiff"),
    (stray_file, "tile-stray-file", f"{TILE}/notes.txt"),
    (calibration_changed, "calibration-checksum", "manifest.json: calibration.path"),
    (calibration_gone, "calibration-missing", "manifest.json: calibration.path"),
]


@pytest.mark.parametrize(
    ("breakage", "code", "where"), BREAKAGES, ids=[b[0].__name__ for b in BREAKAGES]
)
def test_breakage_is_named_and_located(
    archive: Path, breakage: Callable[[Path], None], code: str, where: str
) -> None:
    assert check_archive(archive) == []
    breakage(archive)
    problems = check_archive(archive)
    hits = [p for p in problems if p.code == code]
    assert hits, f"expected {code}, got {[str(p) for p in problems]}"
    assert any(p.where.startswith(where) for p in hits), [str(p) for p in hits]
    assert not is_clean(problems)


def test_leftover_partial_tile_is_a_warning_only(archive: Path) -> None:
    partial = archive / "tiles" / ".partial" / "r00_c00.deadbeef"
    partial.mkdir(parents=True)
    (partial / "left_color.tiff").write_bytes(b"half")
    problems = check_archive(archive)
    assert [p.code for p in problems] == ["tile-partial"]
    assert problems[0].severity == "warning"
    assert is_clean(problems)


def test_timestamps_going_backwards_are_a_warning(archive: Path) -> None:
    def reverse(d: dict) -> None:  # type: ignore[type-arg]
        d["capture"]["events"].reverse()

    _edit_json(archive / TILE / "tile.json", reverse)
    problems = check_archive(archive)
    assert [(p.code, p.severity) for p in problems] == [("events-order", "warning")]


def test_problem_text_names_file_and_code() -> None:
    p = Problem("frame-missing", "tiles/r00_c00/left_color.tiff", "gone")
    assert str(p) == "error: tiles/r00_c00/left_color.tiff: gone [frame-missing]"
