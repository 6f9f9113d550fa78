"""Frames on disk: uncompressed 16-bit TIFF with the frame's metadata inside.

Each TIFF holds one page, stored contiguously and uncompressed so readers can
memory-map it. The ImageDescription tag carries the frame's ``FrameMeta`` as
JSON under the key ``paintscan_frame``; the standard tags carry Software,
ExposureTime (EXIF 33434, in IFD0 as TIFF/EP allows) and BitsPerSample 16.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path
from typing import IO, Any, NamedTuple, cast

import numpy as np
import numpy.typing as npt
import tifffile

from processing.archive.errors import FrameError
from processing.archive.models import FrameMeta

FRAME_SUFFIX = ".tiff"
DESCRIPTION_KEY = "paintscan_frame"
_EXPOSURE_TIME_TAG = 33434
_RATIONAL = 5
#: Larger single writes than this in the layout probe would be pixels.
_HEADER_LIMIT = 1 << 20
_CHUNK = 4 << 20


def frame_file_name(name: str) -> str:
    """File name of the frame called ``name`` inside its tile folder."""
    if not name or "/" in name or name.startswith("."):
        raise FrameError(f"frame name {name!r} cannot be a file name")
    return name + FRAME_SUFFIX


class WrittenFrame(NamedTuple):
    """A frame file as written: its size and the SHA-256 of its bytes."""

    bytes: int
    sha256: str


class _LayoutProbe(io.RawIOBase):
    """A file that keeps what tifffile writes below ``limit`` bytes per call and drops the rest.

    tifffile writes a page's IFD after its pixels (seeking back); writing to this
    with ``shape``/``dtype`` instead of data gives the exact bytes that surround
    the pixels, so the real file can then be written front to back and hashed
    on the way.
    """

    def __init__(self, limit: int) -> None:
        super().__init__()
        self.pos = 0
        self.end = 0
        self.limit = limit
        self.pieces: list[tuple[int, bytes]] = []

    def write(self, data: Any) -> int:
        chunk = memoryview(data).cast("B")
        if len(chunk) > self.limit:
            raise FrameError("TIFF layout probe: tifffile wrote pixel data (unexpected)")
        self.pieces.append((self.pos, bytes(chunk)))
        self.pos += len(chunk)
        self.end = max(self.end, self.pos)
        return len(chunk)

    def seek(self, offset: int, whence: int = 0) -> int:
        base = {0: 0, 1: self.pos, 2: self.end}[whence]
        self.pos = base + offset
        return self.pos

    def tell(self) -> int:
        return self.pos

    def seekable(self) -> bool:
        return True

    def writable(self) -> bool:
        return True


def _tiff_header(image: npt.NDArray[np.uint16], meta: FrameMeta, software: str) -> bytes:
    """The bytes of the frame's TIFF before its pixels (which follow, then nothing)."""
    exposure = Fraction(meta.exposure_s).limit_denominator(1_000_000)
    description = json.dumps({DESCRIPTION_KEY: meta.model_dump(mode="json")}, sort_keys=True)
    probe = _LayoutProbe(limit=_HEADER_LIMIT)
    tifffile.imwrite(
        cast("IO[bytes]", probe),
        shape=image.shape,
        dtype=image.dtype,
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
    start = probe.end - image.nbytes  # the pixels end the file
    head = bytearray(start)
    for offset, piece in probe.pieces:
        if offset + len(piece) <= start:
            head[offset : offset + len(piece)] = piece
        elif offset < start or any(piece):
            # Only the zero byte tifffile writes to reserve the pixels may fall among them.
            raise FrameError("TIFF layout probe: metadata after the pixels (unexpected)")
    return bytes(head)


def write_frame_tiff(
    path: Path,
    image: npt.NDArray[np.uint16],
    meta: FrameMeta,
    *,
    software: str,
    max_dn: int | None = None,
) -> WrittenFrame:
    """Write one frame front to back, hashing it on the way, and fsync it.

    The file is byte for byte what ``tifffile.imwrite`` writes (one contiguous,
    uncompressed page); writing it in order lets the SHA-256 be computed from
    the bytes as they go out instead of reading the file back.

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
    max_dn : int, optional
        The sensor's saturation code (e.g. 65532 for the virtual rig's binned
        presets); values above it are refused. None: ``2**meta.bits - 1``.

    Returns
    -------
    WrittenFrame
        Size in bytes and SHA-256 (hex) of the file.
    """
    if image.dtype != np.uint16:
        raise FrameError(f"frame {meta.name}: expected uint16, got {image.dtype}")
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
        raise FrameError(f"frame {meta.name}: expected (H, W) or (H, W, 3), got {image.shape}")
    top = int(image.max()) if image.size else 0
    if top > (1 << meta.bits) - 1:
        raise FrameError(f"frame {meta.name}: value {top} exceeds {meta.bits}-bit range")
    if max_dn is not None and top > max_dn:
        raise FrameError(
            f"frame {meta.name}: value {top} exceeds the sensor's saturation code {max_dn}"
        )
    pixels = np.ascontiguousarray(image).data.cast("B")
    digest = hashlib.sha256()
    with path.open("wb") as fh:
        for chunk in _chunks(_tiff_header(image, meta, software), pixels):
            fh.write(chunk)
            digest.update(chunk)
        fh.flush()
        os.fsync(fh.fileno())
        return WrittenFrame(fh.tell(), digest.hexdigest())


def _chunks(head: bytes, pixels: memoryview) -> Iterator[bytes | memoryview]:
    yield head
    for k in range(0, len(pixels), _CHUNK):
        yield pixels[k : k + _CHUNK]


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
