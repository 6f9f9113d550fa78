"""Exceptions of the calibration area. Catch ``CalibrationError`` for all of them."""

from __future__ import annotations


class CalibrationError(Exception):
    """Base class of every calibration error."""


class CalibrationInputError(CalibrationError):
    """The calibration frames or their index are missing, unreadable or inconsistent."""


class DetectionError(CalibrationError):
    """A target was not found well enough to calibrate from (too few views or corners)."""


class CalibrationFileError(CalibrationError):
    """A calibration file is unreadable, invalid, or its flat-field files do not match it."""


class CalibrationMismatchError(CalibrationError):
    """A calibration does not belong to the archive it is used with."""
