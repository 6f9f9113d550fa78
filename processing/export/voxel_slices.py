"""Voxel slice stacks: one page per printed layer, giving each voxel's material.

Following the paper's stratigraphy, a pixel of height h has white ink in every
layer below ``floor(h / t)`` and its color in that layer (t: layer thickness),
so the color sits on a white body. The color of a voxel is halftoned into one
ink (C, M, Y, K or W) with a blue-noise threshold, since a voxel holds one
material. Pages are made strip by strip from two per-pixel maps kept on disk
(top layer and color material), so memory stays bounded whatever the
painting's size.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import png
import tifffile
from numpy.typing import NDArray

from processing.export.halftone import tiled_thresholds

EMPTY, WHITE, CYAN, MAGENTA, YELLOW, BLACK, CLEAR = range(7)
MATERIAL_NAMES = {
    EMPTY: "empty",
    WHITE: "W",
    CYAN: "C",
    MAGENTA: "M",
    YELLOW: "Y",
    BLACK: "K",
    CLEAR: "clear",
}
# Display colors of the materials in GCVF-style PNG slices (palette PNG).
MATERIAL_RGB = {
    EMPTY: (0, 0, 0),
    WHITE: (255, 255, 255),
    CYAN: (0, 255, 255),
    MAGENTA: (255, 0, 255),
    YELLOW: (255, 255, 0),
    BLACK: (40, 40, 40),
    CLEAR: (128, 128, 255),
}
PAGE_TILE = 256


def top_layer_index(height_um: NDArray[np.floating], *, layer_um: float) -> NDArray[np.uint16]:
    """Index of the layer that carries each pixel's color: floor(h / t), h clipped at 0."""
    h = np.nan_to_num(np.asarray(height_um, dtype=np.float64), nan=0.0)
    return np.floor(np.maximum(h, 0.0) / layer_um).astype(np.uint16)


def color_materials(
    cmyk: NDArray[np.floating], *, mask: NDArray[np.float32], row0: int, col0: int
) -> NDArray[np.uint8]:
    """Halftone CMYK coverages into one ink per voxel.

    Parameters
    ----------
    cmyk
        (H, W, 4) coverages 0-1 of C, M, Y and K.
    mask
        Blue-noise threshold mask.
    row0, col0
        Position of the block on the page, so strips line up.

    Returns
    -------
    (H, W) uint8 material codes: the ink whose cumulative coverage band holds the
    pixel's threshold, white where the threshold lies above the sum.
    """
    h, w = cmyk.shape[:2]
    c = np.asarray(cmyk, dtype=np.float32)
    total = c.sum(axis=-1, keepdims=True)
    c = np.where(total > 1.0, c / np.maximum(total, 1e-6), c)
    t = tiled_thresholds(mask, slice(row0, row0 + h), slice(col0, col0 + w))
    cum = np.cumsum(c, axis=-1)
    out = np.full((h, w), WHITE, dtype=np.uint8)
    for ink, k in zip((BLACK, YELLOW, MAGENTA, CYAN), (3, 2, 1, 0), strict=True):
        out = np.where(t < cum[..., k], np.uint8(ink), out)
    return out


@dataclass(frozen=True)
class SliceSource:
    """Per-pixel maps on disk that every page is made from.

    Attributes
    ----------
    top
        (H, W) uint16 memory map: index of each pixel's color layer.
    color
        (H, W) uint8 memory map: material of each pixel's color voxel.
    n_layers
        Number of pages: the highest top index plus one.
    """

    top: NDArray[np.uint16]
    color: NDArray[np.uint8]
    n_layers: int


def page_strips(source: SliceSource, layer: int, *, strip_rows: int) -> Iterator[NDArray[np.uint8]]:
    """Material codes of one page, strip by strip: white below, color on top, empty above."""
    rows = source.top.shape[0]
    for r0 in range(0, rows, strip_rows):
        yield _materials(source, layer, slice(r0, r0 + strip_rows), slice(0, source.top.shape[1]))


def _materials(source: SliceSource, layer: int, rows: slice, cols: slice) -> NDArray[np.uint8]:
    top = np.asarray(source.top[rows, cols])
    lo, hi = int(top.min()), int(top.max())
    if layer < lo:
        return np.full(top.shape, WHITE, dtype=np.uint8)
    if layer > hi:
        return np.zeros(top.shape, dtype=np.uint8)
    color = np.asarray(source.color[rows, cols])
    below = np.where(top > layer, np.uint8(WHITE), np.uint8(EMPTY))
    return np.where(top == layer, color, below).astype(np.uint8)


def page_tiles(source: SliceSource, layer: int, *, tile: int) -> Iterator[NDArray[np.uint8]]:
    """Material codes of one page as row-major ``tile`` × ``tile`` blocks, edges zero-padded.

    Each block is made from its own region of the on-disk maps, so memory does
    not grow with the painting's width or height.
    """
    rows, cols = source.top.shape
    for r0 in range(0, rows, tile):
        for c0 in range(0, cols, tile):
            part = _materials(source, layer, slice(r0, r0 + tile), slice(c0, c0 + tile))
            if part.shape == (tile, tile):
                yield part
            else:
                block = np.zeros((tile, tile), dtype=np.uint8)
                block[: part.shape[0], : part.shape[1]] = part
                yield block


def write_slice_stack_tiff(
    path: Path, source: SliceSource, *, pixel_mm: float, layer_um: float
) -> int:
    """Stream the voxel stack into a multi-page BigTIFF, one page per layer.

    Returns the number of pages written. Pages are tiled and deflate-compressed;
    the page description gives the layer index and its height.
    """
    rows, cols = source.top.shape
    per_cm = 10.0 / pixel_mm
    with tifffile.TiffWriter(path, bigtiff=True) as tif:
        for layer in range(source.n_layers):
            tif.write(
                page_tiles(source, layer, tile=PAGE_TILE),
                shape=(rows, cols),
                dtype=np.uint8,
                tile=(PAGE_TILE, PAGE_TILE),
                compression="zlib",
                compressionargs={"level": 1},
                resolution=(per_cm, per_cm),
                resolutionunit="CENTIMETER",
                description=(
                    f"paintscan voxel layer {layer} of {source.n_layers}; "
                    f"z {layer * layer_um:.3f}-{(layer + 1) * layer_um:.3f} um; "
                    "materials " + ",".join(f"{k}={v}" for k, v in MATERIAL_NAMES.items())
                ),
                metadata=None,
            )
    return source.n_layers


def write_slice_pngs(folder: Path, source: SliceSource, *, pixel_mm: float) -> list[Path]:
    """GCVF-style slices: one palette PNG per layer, a material per palette color.

    Rows are streamed into each PNG (pypng), so memory stays bounded.
    """
    folder.mkdir(parents=True, exist_ok=True)
    rows, cols = source.top.shape
    palette = [MATERIAL_RGB[k] for k in sorted(MATERIAL_RGB)]
    ppm = round(1000.0 / pixel_mm)
    paths = []
    for layer in range(source.n_layers):
        path = folder / f"slice_{layer:05d}.png"
        writer = png.Writer(
            width=cols,
            height=rows,
            palette=palette,
            bitdepth=8,
            x_pixels_per_unit=ppm,
            y_pixels_per_unit=ppm,
            unit_is_meter=True,
        )

        def row_iter(layer: int = layer) -> Iterator[NDArray[np.uint8]]:
            for strip in page_strips(source, layer, strip_rows=16):
                yield from strip

        with path.open("wb") as fh:
            writer.write(fh, row_iter())
        paths.append(path)
    return paths
