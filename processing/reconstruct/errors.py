"""Errors of tile reconstruction; each message names the tile and the file or key."""

from __future__ import annotations


class ReconstructError(Exception):
    """Base class: a tile could not be reconstructed."""


class FrameInputError(ReconstructError):
    """A frame is missing, unreadable, or of the wrong size or kind."""


class CalibrationMismatchError(ReconstructError):
    """The calibration does not fit the archive (cameras, image sizes, preset)."""


class ReconstructionFailedError(ReconstructError):
    """The data were read but too little of the tile could be measured."""
