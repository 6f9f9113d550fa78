"""Exceptions of the scan-archive area. Catch ``ArchiveError`` for all of them."""

from __future__ import annotations


class ArchiveError(Exception):
    """Base class of every scan-archive error."""


class NotAnArchiveError(ArchiveError):
    """The path is not a scan archive (no folder, or no manifest.json)."""


class ManifestError(ArchiveError):
    """manifest.json is unreadable or does not follow the schema."""


class TileError(ArchiveError):
    """A tile cannot be written or read as asked."""


class TileExistsError(TileError):
    """The tile is already complete in the archive; it is never written twice."""


class FrameError(TileError):
    """A frame is missing, corrupt, or does not match the capture plan."""


class TilingError(ArchiveError):
    """A tile grid that cannot be planned (bad sizes or overlap)."""
