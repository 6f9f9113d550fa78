"""Write a tiled TIFF page from strips of rows, so no page is ever whole in memory."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import tifffile
from numpy.typing import NDArray

TILE = 256


def tiles_from_strips(
    strips: Iterable[NDArray[Any]], *, width: int, tile: int = TILE
) -> Iterator[NDArray[Any]]:
    """Cut strips of ``tile`` rows into row-major tiles, padding the edge tiles with zeros."""
    for strip in strips:
        for c in range(0, width, tile):
            part = strip[:, c : c + tile]
            block = np.zeros((tile, tile, *strip.shape[2:]), dtype=strip.dtype)
            block[: part.shape[0], : part.shape[1]] = part
            yield block


def write_tiled_page(
    tif: tifffile.TiffWriter,
    strips: Iterable[NDArray[Any]],
    *,
    shape: tuple[int, ...],
    dtype: np.dtype[Any] | type,
    pixel_mm: float,
    description: str,
    photometric: str,
    iccprofile: bytes | None = None,
    compression: str = "zlib",
) -> None:
    """Append one tiled, compressed page built from strips of ``TILE`` rows.

    Parameters
    ----------
    tif
        An open BigTIFF writer.
    strips
        Row strips of the page, each ``TILE`` rows (the last may be shorter).
    shape
        (rows, cols) or (rows, cols, channels) of the page.
    pixel_mm
        Pixel pitch, written as the resolution in pixels per centimetre.
    """
    per_cm = 10.0 / pixel_mm
    tif.write(
        tiles_from_strips(strips, width=shape[1]),
        shape=shape,
        dtype=dtype,
        tile=(TILE, TILE),
        compression=compression,
        compressionargs={"level": 3} if compression == "zlib" else None,
        resolution=(per_cm, per_cm),
        resolutionunit="CENTIMETER",
        photometric=photometric,
        iccprofile=iccprofile,
        description=description,
        metadata=None,
    )


def write_tiled_tiff(path: Path, strips: Iterable[NDArray[Any]], **page: Any) -> None:
    """Write a one-page tiled BigTIFF at ``path``; ``page`` as for :func:`write_tiled_page`."""
    with tifffile.TiffWriter(path, bigtiff=True) as tif:
        write_tiled_page(tif, strips, **page)
