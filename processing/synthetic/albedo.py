"""Diffuse albedo from real photographs shipped with scikit-image."""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import colour
import numpy as np
import numpy.typing as npt
import skimage.data
from skimage.transform import resize

from processing.synthetic.fields import Grid

PhotoName = Literal["astronaut", "coffee", "chelsea", "rocket"]

_PHOTOS: dict[str, Callable[[], npt.NDArray[np.uint8]]] = {
    "astronaut": skimage.data.astronaut,
    "coffee": skimage.data.coffee,
    "chelsea": skimage.data.chelsea,
    "rocket": skimage.data.rocket,
}


def srgb8_to_linear(image: npt.NDArray[np.uint8]) -> npt.NDArray[np.float64]:
    """Decode 8-bit sRGB (H, W, 3) to linear RGB in [0, 1] with the exact EOTF of IEC 61966-2-1."""
    if image.dtype != np.uint8:
        raise TypeError(f"expected 8-bit sRGB, got {image.dtype}")
    return np.asarray(colour.cctf_decoding(image / 255.0, function="sRGB"), dtype=np.float64)


def albedo_from_photo(
    photo: PhotoName, grid: Grid, *, max_albedo: float = 0.9
) -> npt.NDArray[np.float64]:
    """A photograph as linear-RGB albedo (H, W, 3) filling the painting grid.

    The photo is centre-cropped to the painting's aspect ratio, decoded to linear
    light and then resampled (area-averaging in linear light, as a sensor would).
    Values are scaled into [0, ``max_albedo``]: real paint never reflects 100 %.
    """
    rgb = srgb8_to_linear(_PHOTOS[photo]()[..., :3])
    h, w = rgb.shape[:2]
    aspect = grid.cols / grid.rows
    if w / h > aspect:
        cw = round(h * aspect)
        rgb = rgb[:, (w - cw) // 2 : (w - cw) // 2 + cw]
    else:
        ch = round(w / aspect)
        rgb = rgb[(h - ch) // 2 : (h - ch) // 2 + ch]
    out = resize(rgb, (grid.rows, grid.cols, 3), order=1, anti_aliasing=True, preserve_range=True)
    return np.clip(np.asarray(out, dtype=np.float64), 0.0, 1.0) * max_albedo
