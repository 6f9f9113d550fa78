"""The colour map of a tile: the uniformly lit frame, flat-fielded and colour-corrected.

``corrected_color`` turns a raw colour frame into linear sRGB (D65) in the
camera's own pixels; ``sample_at_world`` reads such an image at world points
through the calibrated camera (bilinear), which is how the height grid's
resampling puts colour on the 25 µm grid.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from processing.calibration.flat_field import FlatField, reflectance_image
from processing.virtual_rig.rig import PinholeModel

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]


def corrected_color(
    image_dn: npt.NDArray[np.uint16],
    *,
    flat: FlatField,
    matrix: F64,
    black_level_dn: float,
    exposure_s: float,
) -> F32:
    """Linear colour of a raw (H, W, 3) colour frame, in camera pixels.

    Parameters
    ----------
    image_dn : (H, W, 3) uint16
        Raw DN with the black level (rows = image v, columns = image u).
    flat : FlatField
        The camera's flat field (from the Spectralon frame).
    matrix : (3, 3)
        Camera reflectance RGB -> output colour, e.g. the calibration file's
        ``matrix_camera_to_linear_srgb`` (linear sRGB, D65) or
        ``matrix_camera_to_xyz_d50``.
    black_level_dn, exposure_s : float
        Sensor black level (DN) and the frame's exposure (s).

    Returns
    -------
    (H, W, 3) float32, linear (1.0 = a perfect white diffuser); not clipped.
    """
    if image_dn.ndim != 3 or image_dn.shape[2] != 3:
        raise ValueError(f"colour frame must be (H, W, 3), got {image_dn.shape}")
    refl = reflectance_image(image_dn, flat, black_level_dn=black_level_dn, exposure_s=exposure_s)
    m = np.asarray(matrix, dtype=np.float32).reshape(3, 3)
    return np.asarray(refl @ m.T, dtype=np.float32)


def sample_at_world(image: F32, camera: PinholeModel, points_mm: F64) -> F32:
    """Bilinear samples of a camera image at world points.

    Parameters
    ----------
    image : (H, W, C) or (H, W) float32, in ``camera``'s pixels
    camera : the calibrated camera at the tile's stage position
    points_mm : (..., 3) world points, mm

    Returns
    -------
    (..., C) or (...) float32; NaN where a point projects outside the frame.
    """
    pts = np.asarray(points_mm, dtype=np.float64)
    lead = pts.shape[:-1]
    uv = camera.project(pts.reshape(-1, 3))
    h, w = image.shape[:2]
    u = uv[:, 0].astype(np.float32).reshape(1, -1)
    v = uv[:, 1].astype(np.float32).reshape(1, -1)
    img = np.ascontiguousarray(image, dtype=np.float32)
    out = np.empty((uv.shape[0], *img.shape[2:]), dtype=np.float32)
    step = 32767  # cv2.remap maps are limited to SHRT_MAX columns
    for s in range(0, uv.shape[0], step):
        part = cv2.remap(img, u[:, s : s + step], v[:, s : s + step], cv2.INTER_LINEAR)
        out[s : s + step] = part.reshape(-1, *img.shape[2:])
    outside = (uv[:, 0] < 0) | (uv[:, 0] > w - 1) | (uv[:, 1] < 0) | (uv[:, 1] > h - 1)
    out[outside] = np.nan
    return out.reshape(*lead, *img.shape[2:])
