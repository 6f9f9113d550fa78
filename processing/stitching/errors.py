"""Exceptions of the stitcher; the CLI catches ``StitchError``."""

from __future__ import annotations


class StitchError(Exception):
    """Stitching cannot go on; the message names the tile, pair or file."""


class LayoutError(StitchError):
    """The tile layout is unusable (no tiles, inconsistent pixel size or shape)."""


class SolveError(StitchError):
    """The global solve has no usable constraint."""
