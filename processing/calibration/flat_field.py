"""Flat field from a Spectralon frame: the camera's response to a uniform white, per pixel.

The frame of a uniform Lambertian white (99 % Spectralon) holds everything that
makes a uniform painting look non-uniform: lens vignetting (cos⁴ here), the
light's fall-off across the field, the sensor. A low-order polynomial fitted
to block means of that frame is the smooth response; noise, dust specks and
hot pixels do not get in (the fit is robust), and a floor keeps dark corners
from being amplified without bound. Dividing a frame by it gives the
**reflectance factor** relative to the white's known reflectance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
SPECTRALON_REFLECTANCE = 0.99


@dataclass(frozen=True, eq=False)
class FlatField:
    """A camera's relative response and its absolute scale.

    Attributes
    ----------
    relative : (H, W, C) float32
        Response relative to its maximum (1.0), clipped below at ``floor``.
    peak_dn_per_s : (C,) float64
        DN per second above black of a 100 % reflector where ``relative`` = 1.
    floor : float
        Smallest relative response used (corners darker than this are not
        corrected further).
    """

    relative: F32
    peak_dn_per_s: F64
    floor: float

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the camera."""
        return int(self.relative.shape[0]), int(self.relative.shape[1])


def _design(u: F64, v: F64, degree: int) -> F64:
    cols = [u**i * v**j for i in range(degree + 1) for j in range(degree + 1 - i)]
    return np.stack(cols, axis=-1)


def _block_means(image: F32, block: int) -> tuple[F64, F64, F64]:
    h, w = image.shape[:2]
    hb, wb = h // block, w // block
    cut = image[: hb * block, : wb * block].reshape(hb, block, wb, block, -1)
    means = cut.mean(axis=(1, 3), dtype=np.float64)
    v = (np.arange(hb) + 0.5) * block - 0.5
    u = (np.arange(wb) + 0.5) * block - 0.5
    uu, vv = np.meshgrid(u, v)
    return uu, vv, means


def fit_flat_field(
    image_dn: npt.NDArray[np.uint16],
    *,
    black_level_dn: float,
    exposure_s: float,
    reflectance: float = SPECTRALON_REFLECTANCE,
    degree: int = 4,
    block_px: int = 8,
    floor: float = 0.05,
    min_coverage: float = 0.1,
) -> FlatField:
    """Fit the flat field of one camera to a frame of a uniform white.

    Parameters
    ----------
    image_dn : (H, W) or (H, W, C) uint16
        Raw DN of the white target, black level included.
    black_level_dn : float
        Sensor black level, DN (subtracted first).
    exposure_s : float
        The frame's exposure, s.
    reflectance : float
        The white's reflectance factor (0.99 for Spectralon).
    degree : int
        Total degree of the polynomial in normalised (u, v) ∈ [−1, 1]²
        (u along columns, v along rows).
    block_px : int
        Side of the blocks averaged before fitting, px.
    floor : float
        Smallest relative response kept.
    min_coverage : float
        Blocks darker than this fraction of the 90th-percentile block are taken
        to be off the target and are not fitted.

    Returns
    -------
    FlatField
    """
    img = np.asarray(image_dn)
    if img.ndim == 2:
        img = img[..., None]
    h, w, c = img.shape
    # float32 signal and a separable evaluation keep a full 7424 × 4924 frame within ~1 GB.
    signal = img.astype(np.float32) - np.float32(black_level_dn)
    uu, vv, means = _block_means(signal, block_px)
    n_terms = (degree + 1) * (degree + 2) // 2
    a = _design(2 * uu / (w - 1) - 1, 2 * vv / (h - 1) - 1, degree).reshape(-1, n_terms)
    u_pow = [(2 * np.arange(w) / (w - 1) - 1) ** i for i in range(degree + 1)]
    v_pow = [(2 * np.arange(h) / (h - 1) - 1) ** j for j in range(degree + 1)]
    exponents = [(i, j) for i in range(degree + 1) for j in range(degree + 1 - i)]
    fitted = np.empty((h, w, c), dtype=np.float32)
    for ch in range(c):
        y = means[..., ch].reshape(-1)
        # Blocks where the white does not cover the field (far below the bright blocks) are
        # left out: the polynomial extrapolates the smooth fall-off over them.
        keep = y >= min_coverage * np.percentile(y, 90)
        for _ in range(3):  # drop blocks with dust, hot pixels or the target's edge
            coef, *_ = np.linalg.lstsq(a[keep], y[keep], rcond=None)
            resid = y - a @ coef
            sigma = 1.4826 * np.median(np.abs(resid[keep]))
            keep &= np.abs(resid) <= max(3.0 * sigma, 1e-9)
        plane = np.zeros((h, w), dtype=np.float64)
        for k, (i, j) in enumerate(exponents):
            plane += coef[k] * np.outer(v_pow[j], u_pow[i])
        fitted[..., ch] = plane
    peak = fitted.reshape(-1, c).max(axis=0).astype(np.float64)
    if np.any(peak <= 0):
        raise ValueError("the white frame has no signal above black")
    relative = np.clip(fitted / peak.astype(np.float32), floor, None).astype(np.float32)
    return FlatField(
        relative=relative,
        peak_dn_per_s=peak / exposure_s / reflectance,
        floor=floor,
    )


def reflectance_image(
    image_dn: npt.NDArray[np.uint16],
    flat: FlatField,
    *,
    black_level_dn: float,
    exposure_s: float,
) -> F32:
    """Flat-fielded reflectance factor of a raw frame.

    Parameters
    ----------
    image_dn : (H, W) or (H, W, C) uint16, raw DN with black level
    flat : the camera's flat field (same H, W and C)
    black_level_dn : sensor black level, DN
    exposure_s : the frame's exposure, s

    Returns
    -------
    (H, W, C) float32 reflectance factor (1.0 = a perfect white diffuser under
    the calibration light); not clipped, so noise keeps its sign.
    """
    img = np.asarray(image_dn)
    if img.ndim == 2:
        img = img[..., None]
    if img.shape != flat.relative.shape:
        raise ValueError(f"frame shape {img.shape} does not match flat field {flat.relative.shape}")
    dn_per_s = (img.astype(np.float32) - np.float32(black_level_dn)) / np.float32(exposure_s)
    scale = (flat.relative * flat.peak_dn_per_s.astype(np.float32)).astype(np.float32)
    return (dn_per_s / scale).astype(np.float32)
