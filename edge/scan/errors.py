"""Exceptions of the scan runner: one base, and the ways a scan stops or a tile fails."""

from __future__ import annotations


class ScanError(Exception):
    """Base of the scan area's errors; the message is one line for the operator."""


class ScanSetupError(ScanError):
    """The scan cannot start (journal of another scan, not enough disk, no device)."""


class ScanPaused(ScanError):  # noqa: N818 - it is an outcome, not a bug
    """The scan stopped cleanly and can continue with ``paintscan scan --resume``."""


class ScanAborted(ScanError):  # noqa: N818
    """The operator aborted the scan; the rig is safe and the archive consistent."""


class TileFailed(ScanError):  # noqa: N818
    """One attempt at a tile failed in a way a new attempt may cure."""


class FrameInvalid(TileFailed):
    """A frame failed verification (size, checksum, exposure metadata, range)."""


class TileInterrupted(TileFailed):
    """The device held, stopped or timed a light out mid-tile: the step did not happen."""
