"""Tiles written frame by frame (begin_tile, add, commit); frames hashed as they are written."""

from __future__ import annotations

import io
import json
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import tifffile
from archive_fixtures import capture_record, make_manifest, tile_frames

from processing.archive.digest import file_sha256
from processing.archive.errors import FrameError, TileError
from processing.archive.frames import open_frame, read_frame_meta, write_frame_tiff
from processing.archive.validate import check_archive
from processing.archive.writer import ArchiveWriter


@pytest.fixture
def writer(tmp_path: Path) -> ArchiveWriter:
    root = tmp_path / "scan"
    return ArchiveWriter.create(root, make_manifest(root))


def _tifffile_bytes(image: np.ndarray, meta_json: dict[str, object], exposure_s: float) -> bytes:
    """The same frame written by tifffile in one call, as the writer did before streaming."""
    e = Fraction(exposure_s).limit_denominator(1_000_000)
    out = io.BytesIO()
    tifffile.imwrite(
        out,
        image,
        photometric="rgb" if image.ndim == 3 else "minisblack",
        planarconfig="contig",
        description=json.dumps({"paintscan_frame": meta_json}, sort_keys=True),
        metadata=None,
        software="paintscan test",
        contiguous=True,
        extratags=[(33434, 5, 1, (e.numerator, e.denominator), True)],
    )
    return out.getvalue()


def test_frame_written_front_to_back_is_tifffiles_file_and_its_hash_is_the_files(
    tmp_path: Path,
) -> None:
    for meta, image in tile_frames(3):
        path = tmp_path / f"{meta.name}.tiff"
        written = write_frame_tiff(path, image, meta, software="paintscan test")
        data = path.read_bytes()
        assert data == _tifffile_bytes(image, meta.model_dump(mode="json"), meta.exposure_s)
        assert written.bytes == len(data)
        assert written.sha256 == file_sha256(path)
        assert np.array_equal(open_frame(path), image)
        assert read_frame_meta(path) == meta


def test_tile_appears_only_at_commit_and_holds_the_frames_in_plan_order(
    writer: ArchiveWriter,
) -> None:
    frames = list(tile_frames(0))
    final = writer.tiles_dir / "r00_c00"
    with writer.begin_tile("r00_c00") as tile:
        for meta, image in reversed(frames):  # completion order, not plan order
            tile.add(meta, image)
            assert not final.exists()
            assert (tile.folder / f"{meta.name}.tiff").is_file()
        assert tile.missing == []
        record = tile.commit(capture_record(0.0, 0.0))
    assert final.is_dir() and not tile.folder.exists()
    assert [f.meta.name for f in record.frames] == [m.name for m, _ in frames]
    assert writer.tile_done("r00_c00")
    assert list((writer.tiles_dir / ".partial").iterdir()) == []


def test_leaving_a_tile_between_frames_deletes_its_folder(writer: ArchiveWriter) -> None:
    frames = list(tile_frames(0))
    with pytest.raises(RuntimeError, match="camera gone"), writer.begin_tile("r00_c00") as tile:
        tile.add(*frames[0])
        tile.add(*frames[1])
        folder = tile.folder
        assert len(list(folder.iterdir())) == 2
        raise RuntimeError("camera gone")
    assert not folder.exists()
    assert not (writer.tiles_dir / "r00_c00").exists()
    with pytest.raises(TileError, match="already committed or aborted"):
        tile.add(*frames[2])
    writer.write_tile("r00_c00", iter(frames), capture_record(0.0, 0.0))
    assert writer.tile_done("r00_c00")


def test_commit_refuses_a_tile_missing_a_frame_and_leaves_nothing(writer: ArchiveWriter) -> None:
    frames = list(tile_frames(0))
    tile = writer.begin_tile("r00_c00")
    for item in frames[:-1]:
        tile.add(*item)
    assert tile.missing == [frames[-1][0].name]
    with pytest.raises(FrameError, match="1 planned frame"):
        tile.commit(capture_record(0.0, 0.0))
    assert not tile.folder.exists()
    assert not (writer.tiles_dir / "r00_c00").exists()


def test_a_wrong_frame_aborts_the_tile(writer: ArchiveWriter) -> None:
    (m0, i0), (m1, _) = list(tile_frames(0))[:2]
    tile = writer.begin_tile("r00_c00")
    tile.add(m0, i0)
    with pytest.raises(FrameError, match="planned uint16"):
        tile.add(m1, np.zeros((3, 3), np.uint16))
    assert not tile.folder.exists()
    codes = {p.code for p in check_archive(writer.root)}
    assert codes == {"tile-missing"}
