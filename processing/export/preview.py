"""A preview of the reproduction under a moving light, before anything is printed.

The print package's color, height and gloss print values are read at a
reduced size and shaded with a Lambertian body under a point light orbiting
the painting at a grazing elevation, plus a GGX specular lobe whose roughness
follows the printed gloss (glossy prints shine, matte ones do not). Frames
are written as PNG files and as one animated PNG.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tifffile
import zarr
from numpy.typing import NDArray
from PIL import Image

from processing.export.color_transform import linear_to_srgb8
from processing.export.errors import ExportError
from processing.stitched_maps import read_decimated


@dataclass(frozen=True)
class PreviewMaps:
    """Package maps at preview size.

    Attributes
    ----------
    srgb
        (h, w, 3) float32 sRGB 0-1 (display-referred, as printed).
    height_mm
        (h, w) float32 height, mm.
    gloss
        (h, w) float32 print value 0-1 (1 = highest gloss).
    pixel_mm
        Pixel pitch of these maps, mm.
    """

    srgb: NDArray[np.float32]
    height_mm: NDArray[np.float32]
    gloss: NDArray[np.float32]
    pixel_mm: float


def _read_reduced(path: Path, step: int) -> NDArray[np.generic]:
    """Every ``step``-th pixel of page 0 of a tiled TIFF."""
    try:
        arr = zarr.open_array(tifffile.imread(path, aszarr=True), mode="r")
        return read_decimated(arr, step)
    except (OSError, ValueError, KeyError) as exc:
        raise ExportError(f"{path}: cannot read for the preview ({exc})") from exc


def load_preview_maps(package: Path, *, max_side: int = 720) -> PreviewMaps:
    """Read a print package's maps, reduced so the longer side is at most ``max_side``."""
    import json

    manifest = json.loads((package / "manifest.json").read_text(encoding="utf-8"))
    rows, cols = manifest["resolution"]["shape"]
    step = max(1, int(np.ceil(max(rows, cols) / max_side)))
    color = _read_reduced(package / "color.tif", step)
    if manifest["color"]["space"] != "RGB":
        raise ExportError(
            f"{package}: preview needs RGB color, the package is {manifest['color']['space']}"
        )
    counts = _read_reduced(package / "height.tif", step).astype(np.float32)
    pv = _read_reduced(package / "gloss_print_value.tif", step).astype(np.float32)
    return PreviewMaps(
        srgb=color.astype(np.float32) / 255.0,
        height_mm=counts * float(manifest["height"]["scale_um_per_count"]) / 1000.0,
        gloss=pv / 100.0,
        pixel_mm=float(manifest["resolution"]["pixel_mm"]) * step,
    )


def shade(
    maps: PreviewMaps,
    *,
    azimuth_deg: float,
    elevation_deg: float = 35.0,
    view_dir: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> NDArray[np.uint8]:
    """Render the reproduction lit from one direction.

    Parameters
    ----------
    maps
        Preview-size maps.
    azimuth_deg
        Light azimuth, degrees counter-clockwise from the painting's +x (right).
    elevation_deg
        Light elevation above the painting plane, degrees.
    view_dir
        Unit vector to the viewer, world frame (+z out of the painting).

    Returns
    -------
    (h, w, 3) uint8 sRGB image.
    """
    gy, gx = np.gradient(maps.height_mm, maps.pixel_mm)
    # +y of the arrays runs down the painting; the normal is (-dh/dx, -dh/dy, 1) in that frame.
    n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    light = np.array([np.cos(el) * np.cos(az), -np.cos(el) * np.sin(az), np.sin(el)])
    view = np.asarray(view_dir, dtype=np.float64)
    view /= np.linalg.norm(view)
    half = (light + view) / np.linalg.norm(light + view)
    n_l = np.clip(n @ light, 0.0, 1.0)
    n_h = np.clip(n @ half, 0.0, 1.0)
    # GGX lobe: roughness from printed gloss (alpha 0.05 glossy to 0.6 matte).
    alpha = 0.6 - 0.55 * np.clip(maps.gloss, 0.0, 1.0)
    a2 = alpha**2
    d = a2 / (np.pi * (n_h**2 * (a2 - 1.0) + 1.0) ** 2)
    specular = 0.04 * d * n_l / (4.0 * max(float(view @ np.array([0.0, 0.0, 1.0])), 0.2))
    linear_albedo = np.where(
        maps.srgb <= 0.04045, maps.srgb / 12.92, ((maps.srgb + 0.055) / 1.055) ** 2.4
    )
    ambient = 0.15
    linear = linear_albedo * (ambient + 0.85 * n_l[..., None]) + specular[..., None]
    return linear_to_srgb8(linear)


def write_moving_light_preview(
    package: Path, out: Path, *, frames: int = 24, max_side: int = 720
) -> list[Path]:
    """Write PNG frames of a light orbiting the painting, and ``moving_light.png`` (APNG).

    Returns the paths of the frames, then of the animation.
    """
    maps = load_preview_maps(package, max_side=max_side)
    out.mkdir(parents=True, exist_ok=True)
    images = []
    paths = []
    for k in range(frames):
        image = Image.fromarray(shade(maps, azimuth_deg=360.0 * k / frames), mode="RGB")
        path = out / f"light_{k:03d}.png"
        image.save(path)
        images.append(image)
        paths.append(path)
    anim = out / "moving_light.png"
    images[0].save(anim, save_all=True, append_images=images[1:], duration=120, loop=0)
    paths.append(anim)
    return paths
