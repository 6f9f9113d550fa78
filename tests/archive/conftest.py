"""Fixtures of the archive tests (helpers live in archive_fixtures.py)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from archive_fixtures import make_manifest, write_all_tiles

from processing.archive.writer import ArchiveWriter


@pytest.fixture(scope="session")
def pristine_archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A complete, clean 2 x 2 archive written once by ArchiveWriter (do not modify)."""
    root = tmp_path_factory.mktemp("pristine") / "scan"
    root.mkdir()
    writer = ArchiveWriter.create(root, make_manifest(root))
    write_all_tiles(writer)
    return root


@pytest.fixture
def archive(pristine_archive: Path, tmp_path: Path) -> Path:
    """A private copy of the clean archive, free to break."""
    root = tmp_path / "scan"
    shutil.copytree(pristine_archive, root)
    return root
