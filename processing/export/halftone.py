"""Blue-noise halftoning of the gloss layers and of the color voxels.

A void-and-cluster threshold mask (Ulichney 1993) gives dots with no low
spatial frequencies, so a dithered layer looks smooth; thresholding against it
is a pure per-pixel comparison, so a page of any size is halftoned strip by
strip with bounded memory, and the mean coverage of any region matches its
input to within the mask's quantisation (1 / mask.size).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray


def _gaussian_kernel_fft(size: int, sigma: float) -> NDArray[np.complex128]:
    d = np.minimum(np.arange(size), size - np.arange(size)).astype(np.float64)
    g1 = np.exp(-(d**2) / (2 * sigma**2))
    return np.fft.rfft2(np.outer(g1, g1))


@lru_cache(maxsize=4)
def blue_noise_mask(size: int = 64, *, seed: int = 7, sigma: float = 1.5) -> NDArray[np.float32]:
    """A toroidal void-and-cluster threshold mask.

    Parameters
    ----------
    size
        Side of the square mask, pixels.
    seed
        Seed of the initial random pattern; the mask is deterministic given it.
    sigma
        Width of the Gaussian energy filter, pixels.

    Returns
    -------
    (size, size) float32 thresholds in (0, 1), each value used once: rank + 0.5 over size².
    """
    n = size * size
    rng = np.random.default_rng(seed)
    kernel = _gaussian_kernel_fft(size, sigma)

    def energy(pattern: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.fft.irfft2(np.fft.rfft2(pattern) * kernel, s=pattern.shape)

    # Initial binary pattern: 10 % ones, relaxed until the tightest cluster is the largest void.
    ones = np.zeros((size, size))
    ones.flat[rng.choice(n, size=max(n // 10, 1), replace=False)] = 1.0
    for _ in range(n):
        e = energy(ones)
        tightest = int(np.argmax(np.where(ones > 0, e, -np.inf)))
        ones.flat[tightest] = 0.0
        e = energy(ones)
        largest_void = int(np.argmin(np.where(ones == 0, e, np.inf)))
        if largest_void == tightest:
            ones.flat[tightest] = 1.0
            break
        ones.flat[largest_void] = 1.0
    initial = ones.copy()
    n_ones = int(initial.sum())
    rank = np.zeros(n, dtype=np.int64)

    # Phase 1: remove the tightest clusters, ranking downwards.
    pattern = initial.copy()
    for r in range(n_ones - 1, -1, -1):
        e = energy(pattern)
        cluster = int(np.argmax(np.where(pattern > 0, e, -np.inf)))
        pattern.flat[cluster] = 0.0
        rank[cluster] = r
    # Phase 2 and 3: fill the largest voids, ranking upwards.
    pattern = initial.copy()
    for r in range(n_ones, n):
        e = energy(pattern)
        void = int(np.argmin(np.where(pattern == 0, e, np.inf)))
        pattern.flat[void] = 1.0
        rank[void] = r
    return ((rank.reshape(size, size) + 0.5) / n).astype(np.float32)


def tiled_thresholds(
    mask: NDArray[np.float32], rows: slice, cols: slice, *, offset: tuple[int, int] = (0, 0)
) -> NDArray[np.float32]:
    """The mask repeated over the page, cut to ``rows`` × ``cols`` of that page.

    ``offset`` shifts the mask (rows, columns) so that stacked layers do not
    place their dots on top of each other.
    """
    size_r, size_c = mask.shape
    r = (np.arange(rows.start, rows.stop) + offset[0]) % size_r
    c = (np.arange(cols.start, cols.stop) + offset[1]) % size_c
    return mask[np.ix_(r, c)]


def dither_coverage(
    coverage: NDArray[np.floating],
    *,
    mask: NDArray[np.float32],
    row0: int = 0,
    col0: int = 0,
    offset: tuple[int, int] = (0, 0),
) -> NDArray[np.bool_]:
    """Halftone a coverage map into dots.

    Parameters
    ----------
    coverage
        (H, W) wanted ink coverage, 0 (none) to 1 (full).
    mask
        Threshold mask from :func:`blue_noise_mask`.
    row0, col0
        Position of ``coverage``'s first pixel on the page, so that strips of one
        page line up with each other.
    offset
        Per-layer mask shift.

    Returns
    -------
    (H, W) bool: True where a dot of ink is placed.
    """
    h, w = coverage.shape
    t = tiled_thresholds(mask, slice(row0, row0 + h), slice(col0, col0 + w), offset=offset)
    return np.asarray(coverage, dtype=np.float32) > t


def gloss_layer_offsets(n_layers: int, mask_size: int) -> list[tuple[int, int]]:
    """Mask shifts for each dithered gloss layer (a golden-ratio walk over the torus)."""
    phi = (np.sqrt(5.0) - 1.0) / 2.0
    return [
        (round(mask_size * ((k * phi) % 1.0)), round(mask_size * ((k * phi * phi) % 1.0)))
        for k in range(n_layers)
    ]


def matte_coverage(print_value: NDArray[np.floating]) -> NDArray[np.float32]:
    """Clear-ink coverage of a dithered gloss layer for print values 0-100.

    Each dithered layer cures rough, so more of it makes the surface more matte:
    print value 100 (highest gloss) gets no dots, 0 (most matte) full coverage.
    """
    return np.clip(1.0 - np.asarray(print_value, dtype=np.float32) / 100.0, 0.0, 1.0)
