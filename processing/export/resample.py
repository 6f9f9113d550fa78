"""Strip-wise anti-aliased resampling of a map to the printer's pixel grid.

The output grid covers the same physical extent as the source (its pixel
centres at (j + 0.5) · out_pitch), so strips of output rows can be made one at
a time from the matching source rows plus a margin, and memory stays bounded
whatever the painting's size.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage


@dataclass(frozen=True)
class ResampleGrid:
    """Source and output pixel grids over the same physical extent.

    Attributes
    ----------
    src_shape
        (rows, cols) of the source map.
    src_pitch_mm, out_pitch_mm
        Pixel pitch of the source and of the output, mm.
    """

    src_shape: tuple[int, int]
    src_pitch_mm: float
    out_pitch_mm: float

    @property
    def out_shape(self) -> tuple[int, int]:
        """(rows, cols) of the output: the source extent divided by the output pitch, rounded."""
        r, c = self.src_shape
        f = self.src_pitch_mm / self.out_pitch_mm
        return max(1, round(r * f)), max(1, round(c * f))

    @property
    def factor(self) -> float:
        """Output pitch over source pitch (> 1 when downsampling)."""
        return self.out_pitch_mm / self.src_pitch_mm

    def src_coords(self, out_index: NDArray[np.float64], axis: int) -> NDArray[np.float64]:
        """Source pixel coordinate (pixel centres at integers) of output pixel centres."""
        extent = self.src_shape[axis] * self.src_pitch_mm
        pitch = extent / self.out_shape[axis]
        return (out_index + 0.5) * pitch / self.src_pitch_mm - 0.5


def resample_strips(
    read_rows: Callable[[int, int], NDArray[Any]],
    grid: ResampleGrid,
    *,
    strip_rows: int = 512,
    order: int = 1,
) -> Iterator[tuple[int, NDArray[np.float32]]]:
    """Resample a 2-D or (H, W, C) map strip by strip.

    Parameters
    ----------
    read_rows
        ``read_rows(r0, r1)`` returns source rows ``r0:r1`` (all columns).
    grid
        The source and output grids.
    strip_rows
        Output rows per strip.
    order
        Spline order of the interpolation (1 = bilinear). When downsampling, a
        Gaussian prefilter of sigma 0.4 · factor source pixels removes aliasing.

    Yields
    ------
    (first output row, (rows, out_cols[, C]) float32 strip)
    """
    out_rows, out_cols = grid.out_shape
    sigma = 0.4 * grid.factor if grid.factor > 1.0 else 0.0
    margin = int(np.ceil(3 * sigma)) + order + 2
    cols_src = grid.src_coords(np.arange(out_cols, dtype=np.float64), axis=1)
    for o0 in range(0, out_rows, strip_rows):
        o1 = min(out_rows, o0 + strip_rows)
        rows_src = grid.src_coords(np.arange(o0, o1, dtype=np.float64), axis=0)
        s0 = max(0, int(np.floor(rows_src[0])) - margin)
        s1 = min(grid.src_shape[0], int(np.ceil(rows_src[-1])) + margin + 1)
        block = np.asarray(read_rows(s0, s1), dtype=np.float32)
        channels = [block] if block.ndim == 2 else [block[..., k] for k in range(block.shape[2])]
        rr, cc = np.meshgrid(rows_src - s0, cols_src, indexing="ij")
        out = []
        for ch in channels:
            src = ndimage.gaussian_filter(ch, sigma, mode="nearest") if sigma > 0 else ch
            out.append(
                ndimage.map_coordinates(src, [rr, cc], order=order, mode="nearest").astype(
                    np.float32
                )
            )
        yield o0, out[0] if block.ndim == 2 else np.stack(out, axis=-1)
