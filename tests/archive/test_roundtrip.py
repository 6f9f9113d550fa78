"""Writing an archive to disk and reading it back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import tifffile
from archive_fixtures import FRAME_SHAPES, capture_record, frame_metas, make_manifest, tile_frames

from processing.archive.errors import FrameError, NotAnArchiveError, TileError, TileExistsError
from processing.archive.reader import open_archive
from processing.archive.validate import check_archive
from processing.archive.writer import ArchiveWriter
from processing.virtual_rig.rig_file import rig_from_dict


def test_round_trip_gives_back_every_frame_bit_for_bit(archive: Path) -> None:
    arc = open_archive(archive)
    ids = [t.id for t in arc.manifest.grid.tiles]
    assert arc.tile_ids() == ids
    for k, tid in enumerate(ids):
        expected = dict(tile_frames(k))
        view = arc.tile(tid)
        assert {e.meta.name for e in view.record.frames} == set(FRAME_SHAPES)
        for entry, arr in view.frames():
            want = next(v for m, v in expected.items() if m.name == entry.meta.name)
            assert arr.dtype == np.uint16
            assert np.array_equal(arr, want)


def test_frames_are_memory_mapped_read_only(archive: Path) -> None:
    arr = open_archive(archive).tile("r00_c00").frame("left_color")
    assert isinstance(arr, np.memmap)
    with pytest.raises(ValueError):
        arr[0, 0, 0] = 1


def test_tiff_carries_exposure_metadata_in_tags_and_description(archive: Path) -> None:
    path = archive / "tiles" / "r00_c00" / "gloss_pol0.tiff"
    with tifffile.TiffFile(path) as tif:
        page = tif.pages.first
        meta = json.loads(page.description)["paintscan_frame"]
        assert page.tags["ExposureTime"].value == (1, 10)
        assert page.tags["Software"].value.startswith("paintscan")
        assert page.bitspersample == 16
    assert meta["exposure_s"] == 0.1
    assert meta["polarizer_deg"] == 0.0
    assert meta["led_level"] == 1.0
    assert meta["camera"] == "gloss"
    assert meta["bits"] == 16  # the 1/16 preset's quarter-DN codes
    assert meta["simulated"] is True


def test_manifest_carries_the_nominal_rig_loadable_by_the_rig_module(archive: Path) -> None:
    arc = open_archive(archive)
    rig = rig_from_dict(arc.manifest.rig.geometry)
    assert rig.preset.name == "sixteenth"
    assert arc.nominal_rig().cam_left.width == rig.cam_left.width


def test_tile_record_keeps_stage_positions_and_firmware_events(archive: Path) -> None:
    arc = open_archive(archive)
    t = arc.manifest.grid.tiles[1]
    rec = arc.tile(t.id).record
    assert rec.capture.stage_commanded_mm == (t.x_mm, t.y_mm)
    assert [e.kind for e in rec.capture.events] == ["exposure_start", "led_on"]


def test_clean_archive_has_no_problems(archive: Path) -> None:
    assert check_archive(archive) == []


def test_tile_is_never_written_twice(archive: Path) -> None:
    writer = ArchiveWriter.open(archive)
    with pytest.raises(TileExistsError):
        writer.write_tile("r00_c00", tile_frames(0), capture_record(0.0, 0.0))


def test_tile_outside_the_grid_is_refused(archive: Path) -> None:
    writer = ArchiveWriter.open(archive)
    with pytest.raises(TileError, match="r05_c05"):
        writer.write_tile("r05_c05", tile_frames(0), capture_record(0.0, 0.0))


def test_frames_not_matching_the_plan_are_refused_and_leave_nothing(tmp_path: Path) -> None:
    root = tmp_path / "scan"
    writer = ArchiveWriter.create(root, make_manifest(root))
    metas = frame_metas()
    wrong_shape = [(m, np.zeros((3, 3), np.uint16)) for m in metas]
    with pytest.raises(FrameError, match="planned"):
        writer.write_tile("r00_c00", iter(wrong_shape), capture_record(0.0, 0.0))
    too_few = list(tile_frames(0))[:-1]
    with pytest.raises(FrameError, match="not given"):
        writer.write_tile("r00_c00", iter(too_few), capture_record(0.0, 0.0))
    assert not (root / "tiles" / "r00_c00").exists()
    assert list((root / "tiles" / ".partial").iterdir()) == []
    assert not writer.tile_done("r00_c00")


def test_frames_above_the_sensor_range_are_refused(tmp_path: Path) -> None:
    root = tmp_path / "scan"
    writer = ArchiveWriter.create(root, make_manifest(root))
    # 16 bits, but above the 1/16 sensor's clip (4 x 16383 = 65532).
    frames = [(m, np.full(FRAME_SHAPES[m.name], 65533, np.uint16)) for m in frame_metas()]
    with pytest.raises(FrameError, match="saturation code 65532"):
        writer.write_tile("r00_c00", iter(frames), capture_record(0.0, 0.0))


def test_open_refuses_a_folder_that_is_not_an_archive(tmp_path: Path) -> None:
    with pytest.raises(NotAnArchiveError):
        open_archive(tmp_path)
    with pytest.raises(NotAnArchiveError):
        check_archive(tmp_path / "nope")


def test_shipped_json_schema_matches_the_models() -> None:
    from processing.archive.models import manifest_json_schema
    from processing.archive.validate import manifest_schema

    assert manifest_schema() == json.loads(json.dumps(manifest_json_schema()))
