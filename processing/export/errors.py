"""Exceptions raised while turning stitched maps into a print package."""

from __future__ import annotations


class ExportError(Exception):
    """Base class: an export could not be made; the message says what and where."""


class PrinterProfileError(ExportError):
    """A printer profile file is missing, unreadable or has a wrong key or value."""
