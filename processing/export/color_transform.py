"""Linear RGB reflectance to the printer's color space through ICC (LittleCMS).

The printer's ICC profile (from the printer profile) gives the conversion of
sRGB-encoded color into the printer's space (usually CMYK) with Pillow's
ImageCms, which wraps LittleCMS. Without one, the output stays sRGB and is
tagged with the sRGB profile, as most print RIPs accept.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageCms

from processing.export.errors import ExportError


def linear_to_srgb8(linear: NDArray[np.floating]) -> NDArray[np.uint8]:
    """Encode linear reflectance 0-1 with the sRGB transfer function (IEC 61966-2-1) to 8 bits.

    Parameters
    ----------
    linear
        (..., 3) linear RGB in [0, 1]; values outside are clipped.
    """
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.asarray(np.round(srgb * 255.0), dtype=np.uint8)


@dataclass(frozen=True)
class ColorConversion:
    """A ready sRGB-to-printer transform, or the sRGB fallback.

    Attributes
    ----------
    mode
        Pillow mode of the output: ``"CMYK"``, ``"RGB"`` or ``"LAB"``.
    icc_bytes
        The ICC profile to embed in the output files.
    description
        What was used, for the manifest and the report.
    """

    mode: str
    icc_bytes: bytes
    description: str
    transform: ImageCms.ImageCmsTransform | None

    @property
    def channels(self) -> int:
        """Number of channels of the output."""
        return 4 if self.mode == "CMYK" else 3

    def apply(self, srgb8: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Convert an (H, W, 3) sRGB strip to the output space, (H, W, channels) uint8."""
        if self.transform is None:
            return srgb8
        image = Image.fromarray(srgb8, mode="RGB")
        out = ImageCms.applyTransform(image, self.transform)
        if out is None:  # applyTransform returns None only when converting in place
            raise ExportError("ICC transform returned no image")
        return np.asarray(out, dtype=np.uint8)


def srgb_profile_bytes() -> bytes:
    """The sRGB ICC profile as LittleCMS builds it."""
    return ImageCms.ImageCmsProfile(ImageCms.createProfile("sRGB")).tobytes()


def color_conversion(icc_path: Path | None) -> ColorConversion:
    """Build the conversion to the printer's ICC profile, or the sRGB fallback.

    Parameters
    ----------
    icc_path
        Printer ICC profile; ``None`` or empty means sRGB output.

    Raises
    ------
    ExportError
        When the ICC file is missing or not a usable output profile.
    """
    srgb = ImageCms.ImageCmsProfile(ImageCms.createProfile("sRGB"))
    if icc_path is None or str(icc_path) == "":
        return ColorConversion(
            mode="RGB",
            icc_bytes=srgb.tobytes(),
            description="sRGB (no printer ICC profile given)",
            transform=None,
        )
    try:
        printer = ImageCms.ImageCmsProfile(str(icc_path))
    except (OSError, ImageCms.PyCMSError) as exc:
        raise ExportError(f"{icc_path}: cannot read ICC profile ({exc})") from exc
    space = printer.profile.xcolor_space.strip()
    modes = {"CMYK": "CMYK", "RGB": "RGB", "LAB": "LAB", "Lab": "LAB"}
    if space not in modes:
        raise ExportError(f"{icc_path}: ICC color space {space!r} is not CMYK, RGB or Lab")
    try:
        transform = ImageCms.buildTransform(
            srgb,
            printer,
            "RGB",
            modes[space],
            renderingIntent=ImageCms.Intent.RELATIVE_COLORIMETRIC,
            flags=ImageCms.Flags.BLACKPOINTCOMPENSATION,
        )
    except ImageCms.PyCMSError as exc:
        raise ExportError(f"{icc_path}: cannot build a transform from sRGB ({exc})") from exc
    return ColorConversion(
        mode=modes[space],
        icc_bytes=printer.tobytes(),
        description=f"{printer.profile.profile_description or icc_path.name} ({space})",
        transform=transform,
    )


def naive_cmyk(srgb8: NDArray[np.uint8]) -> NDArray[np.float32]:
    """Device CMYK coverages 0-1 from sRGB by grey-component replacement.

    Only for choosing voxel materials when no CMYK ICC profile is given; it is
    not colorimetric and says so in the manifest.
    """
    rgb = srgb8.astype(np.float32) / 255.0
    k = 1.0 - rgb.max(axis=-1)
    denom = np.where(k < 1.0, 1.0 - k, 1.0)
    cmy = (1.0 - rgb - k[..., None]) / denom[..., None]
    return np.concatenate([np.clip(cmy, 0.0, 1.0), k[..., None]], axis=-1)
