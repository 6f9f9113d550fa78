"""Stitching whole-painting maps from per-tile maps (see docs/stitching.md).

Pure maths over arrays: ``registration``, ``global_solve``, ``harmonise``,
``blending``, ``resample``. The plan (``plan``) and the in-memory or
out-of-core assembly (``stitch``, ``canvas``) sit on top.
"""

from processing.stitching.errors import LayoutError, SolveError, StitchError
from processing.stitching.params import StitchParams
from processing.stitching.report import StitchReport
from processing.stitching.stitch import stitch_folder, stitch_in_memory

__all__ = [
    "LayoutError",
    "SolveError",
    "StitchError",
    "StitchParams",
    "StitchReport",
    "stitch_folder",
    "stitch_in_memory",
]
