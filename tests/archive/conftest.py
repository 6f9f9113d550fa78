"""Fixtures of the archive tests (helpers live in archive_fixtures.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from archive_fixtures import make_manifest, write_all_tiles

from processing.archive.writer import ArchiveWriter


@pytest.fixture
def archive(tmp_path: Path) -> Path:
    """A complete, clean 2 x 2 archive."""
    root = tmp_path / "scan"
    root.mkdir()
    writer = ArchiveWriter.create(root, make_manifest(root))
    write_all_tiles(writer)
    return root
