"""Frames on disk: uncompressed 16-bit TIFF with the frame's metadata inside.

Each TIFF holds one page, stored contiguously and uncompressed so readers can
memory-map it. The ImageDescription tag carries the frame's ``FrameMeta`` as
JSON under the key ``paintscan_frame``; the standard tags carry Software,
ExposureTime (EXIF 33434, in IFD0 as TIFF/EP allows) and BitsPerSample 16.
"""

from __future__ import annotations

import json
import os
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import tifffile

from processing.archive.errors import FrameError
from processing.archive.models import FrameMeta

FRAME_SUFFIX = ".tiff"
DESCRIPTION_KEY = "paintscan_frame"
_EXPOSURE_TIME_TAG = 33434
_RATIONAL = 5


def frame_file_name(name: str) -> str:
    """File name of the frame called ``name`` inside its tile folder."""
    if not name or "/" in name or name.startswith("."):
        raise FrameError(f"frame name {name!r} cannot be a file name")
    return name + FRAME_SUFFIX


def write_frame_tiff(
    path: Path, image: npt.NDArray[np.uint16], meta: FrameMeta, *, software: str
) -> int:
    """Write one frame and fsync it; return its size in bytes.

    Parameters
    ----------
    path : Path
        Destination file.
    image : (H, W) or (H, W, 3) uint16
        Raw sensor values (``meta.bits`` significant bits), never rescaled.
    meta : FrameMeta
        Stored as JSON in ImageDescription.
    software : str
        Software tag, e.g. ``"paintscan 0.1.0"``.
    """
    if image.dtype != np.uint16:
        raise FrameError(f"frame {meta.name}: expected uint16, got {image.dtype}")
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
        raise FrameError(f"frame {meta.name}: expected (H, W) or (H, W, 3), got {image.shape}")
    limit = (1 << meta.bits) - 1
    if image.size and int(image.max()) > limit:
        raise FrameError(
            f"frame {meta.name}: value {int(image.max())} exceeds {meta.bits}-bit range"
        )
    exposure = Fraction(meta.exposure_s).limit_denominator(1_000_000)
    description = json.dumps({DESCRIPTION_KEY: meta.model_dump(mode="json")}, sort_keys=True)
    with path.open("wb") as fh:
        tifffile.imwrite(
            fh,
            image,
            photometric="rgb" if image.ndim == 3 else "minisblack",
            planarconfig="contig",
            description=description,
            metadata=None,
            software=software,
            contiguous=True,
            extratags=[
                (_EXPOSURE_TIME_TAG, _RATIONAL, 1, (exposure.numerator, exposure.denominator), True)
            ],
        )
        fh.flush()
        os.fsync(fh.fileno())
        return fh.tell()


def read_frame_meta(path: Path) -> FrameMeta:
    """The ``FrameMeta`` stored in a frame TIFF; ``FrameError`` if absent or invalid."""
    try:
        with tifffile.TiffFile(path) as tif:
            desc = tif.pages.first.description
    except (OSError, ValueError, tifffile.TiffFileError) as exc:
        raise FrameError(f"{path.name}: unreadable TIFF ({exc})") from exc
    try:
        payload = json.loads(desc)[DESCRIPTION_KEY]
    except (ValueError, KeyError, TypeError) as exc:
        raise FrameError(f"{path.name}: no paintscan metadata in ImageDescription") from exc
    try:
        return FrameMeta.model_validate(payload)
    except ValueError as exc:
        raise FrameError(f"{path.name}: bad frame metadata: {exc}") from exc


def read_frame_pixels(path: Path) -> npt.NDArray[Any]:
    """A TIFF's pixels of any dtype, memory-mapped read-only when the file allows it."""
    try:
        return tifffile.memmap(path, mode="r")
    except (ValueError, OSError, tifffile.TiffFileError):
        pass
    try:
        return tifffile.imread(path)
    except (OSError, ValueError, KeyError, IndexError, tifffile.TiffFileError) as exc:
        raise FrameError(f"{path.name}: unreadable TIFF ({exc})") from exc


def open_frame(path: Path) -> npt.NDArray[np.uint16]:
    """The frame's pixels, memory-mapped read-only when the file allows it.

    Returns
    -------
    (H, W) or (H, W, 3) uint16
    """
    arr = read_frame_pixels(path)
    if arr.dtype != np.uint16:
        raise FrameError(f"{path.name}: expected uint16 pixels, got {arr.dtype}")
    return arr
