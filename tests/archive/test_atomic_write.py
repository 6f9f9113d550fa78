"""A tile interrupted while being written is never counted as done, and can be rewritten."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from archive_fixtures import capture_record, make_manifest, tile_frames

from processing.archive.models import FrameMeta
from processing.archive.validate import check_archive
from processing.archive.writer import ArchiveWriter

HERE = Path(__file__).resolve().parent

CHILD = """
import sys, time
sys.path.insert(0, {here!r})
from pathlib import Path
from archive_fixtures import capture_record, tile_frames
from processing.archive.writer import ArchiveWriter

def frames():
    for k, item in enumerate(tile_frames(0)):
        if k == {stop_after}:
            Path({marker!r}).write_text("stopped")
            sys.stdin.read()  # block until killed
        yield item
    if {stop_after} == 99:
        Path({marker!r}).write_text("stopped")
        sys.stdin.read()

w = ArchiveWriter.open(Path({root!r}))
w.write_tile("r00_c00", frames(), capture_record(0.0, 0.0))
"""


class CameraFailedError(RuntimeError):
    pass


def _failing_frames(after: int) -> Iterator[tuple[FrameMeta, npt.NDArray[np.uint16]]]:
    for k, item in enumerate(tile_frames(0)):
        if k == after:
            raise CameraFailedError("camera stopped answering")
        yield item


@pytest.fixture
def empty_archive(tmp_path: Path) -> Path:
    root = tmp_path / "scan"
    ArchiveWriter.create(root, make_manifest(root))
    return root


@pytest.mark.parametrize("after", [0, 2, 3])
def test_exception_mid_tile_leaves_no_tile(empty_archive: Path, after: int) -> None:
    writer = ArchiveWriter.open(empty_archive)
    with pytest.raises(CameraFailedError):
        writer.write_tile("r00_c00", _failing_frames(after), capture_record(0.0, 0.0))
    assert not writer.tile_done("r00_c00")
    assert not (empty_archive / "tiles" / "r00_c00").exists()
    assert list((empty_archive / "tiles" / ".partial").iterdir()) == []
    writer.write_tile("r00_c00", tile_frames(0), capture_record(0.0, 0.0))
    assert writer.tile_done("r00_c00")


@pytest.mark.parametrize("stop_after", [0, 2, 99])
def test_kill_9_mid_tile_leaves_no_tile_and_resume_rewrites_it(
    empty_archive: Path, tmp_path: Path, stop_after: int
) -> None:
    marker = tmp_path / "marker"
    code = CHILD.format(
        here=str(HERE), stop_after=stop_after, marker=str(marker), root=str(empty_archive)
    )
    child = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE)
    try:
        while not marker.exists():
            if child.poll() is not None:
                pytest.fail(f"writer process exited early with {child.returncode}")
            time.sleep(0.01)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait()
    assert child.returncode == -signal.SIGKILL
    partial = empty_archive / "tiles" / ".partial"
    assert len(list(partial.iterdir())) == 1, "the killed writer left its unfinished folder"
    writer = ArchiveWriter.open(empty_archive)  # resume
    assert list(partial.iterdir()) == []
    assert not writer.tile_done("r00_c00")
    assert writer.done_tiles() == []
    writer.write_tile("r00_c00", tile_frames(0), capture_record(0.0, 0.0))
    assert writer.done_tiles() == ["r00_c00"]
    codes = {p.code for p in check_archive(empty_archive)}
    assert codes == {"tile-missing"}  # only the three tiles not yet scanned


def test_tile_done_rejects_a_tile_whose_frame_was_corrupted(empty_archive: Path) -> None:
    writer = ArchiveWriter.open(empty_archive)
    writer.write_tile("r00_c00", tile_frames(0), capture_record(0.0, 0.0))
    path = empty_archive / "tiles" / "r00_c00" / "left_color.tiff"
    data = bytearray(path.read_bytes())
    data[-1] ^= 0xFF
    path.write_bytes(bytes(data))
    assert not writer.tile_done("r00_c00")
    assert writer.tile_done("r00_c00", verify_checksums=False)
