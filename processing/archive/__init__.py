"""The scan archive: manifest, atomic tile writer, lazy reader and validator.

See docs/scan-archive.md for the layout. The edge writes archives with
``ArchiveWriter``; processing reads them with ``open_archive``; ``check_archive``
names every problem it finds.
"""

from processing.archive.errors import (
    ArchiveError,
    FrameError,
    ManifestError,
    NotAnArchiveError,
    TileError,
    TileExistsError,
    TilingError,
)
from processing.archive.models import FrameMeta, Manifest, TileCapture, TileRecord
from processing.archive.reader import Archive, TileView, open_archive
from processing.archive.tiling import TileGrid, plan_tile_grid
from processing.archive.validate import Problem, check_archive
from processing.archive.writer import ArchiveWriter

__all__ = [
    "Archive",
    "ArchiveError",
    "ArchiveWriter",
    "FrameError",
    "FrameMeta",
    "Manifest",
    "ManifestError",
    "NotAnArchiveError",
    "Problem",
    "TileCapture",
    "TileError",
    "TileExistsError",
    "TileGrid",
    "TileRecord",
    "TileView",
    "TilingError",
    "check_archive",
    "open_archive",
    "plan_tile_grid",
]
