"""Whole-painting maps on disk: the stitcher writes them, export reads them.

Layout of a stitched folder (documented in ``docs/stitched-maps.md``)::

    maps.json          format, version, painting name, pixel size, shape, units
    color_linear.tif   (H, W, 3) uint16 linear RGB, 0-65535 = reflectance 0-1
    height_um.tif      (H, W) float32 height above the canvas plane, µm
    gloss.tif          (H, W) float32 corrected gloss (relative), NaN = no data
    mask_normal.tif    (H, W) uint8, 1 = normal more than 10° off the global normal
    mask_shadow.tif    (H, W) uint8, 1 = in the gloss panel's cast shadow
    coverage.tif       (H, W) uint8, 1 = covered by at least one tile

Every TIFF is tiled BigTIFF with its resolution in the tags, so ordinary
viewers open it, and readers take regions without loading whole maps.
Rows run down the painting (+y), columns to its right (+x).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tifffile
import zarr
from numpy.typing import NDArray

FORMAT_NAME = "paintscan-stitched"
FORMAT_VERSION = 1
MAP_FILES = {
    "color_linear": "color_linear.tif",
    "height_um": "height_um.tif",
    "gloss": "gloss.tif",
    "mask_normal": "mask_normal.tif",
    "mask_shadow": "mask_shadow.tif",
    "coverage": "coverage.tif",
}
MAP_DTYPES = {
    "color_linear": np.dtype(np.uint16),
    "height_um": np.dtype(np.float32),
    "gloss": np.dtype(np.float32),
    "mask_normal": np.dtype(np.uint8),
    "mask_shadow": np.dtype(np.uint8),
    "coverage": np.dtype(np.uint8),
}
TIFF_TILE = 256


class StitchedMapsError(Exception):
    """A stitched folder is missing, unreadable or inconsistent; the message names the file."""


@dataclass(frozen=True)
class StitchedMaps:
    """Lazy, region-readable whole-painting maps.

    Each map attribute is a read-only zarr array over the TIFF on disk;
    index it (``maps.height_um[r0:r1, :]``) to read a region.
    """

    path: Path
    painting: str
    pixel_mm: float
    shape: tuple[int, int]
    color_linear: Any
    height_um: Any
    gloss: Any
    mask_normal: Any
    mask_shadow: Any
    coverage: Any
    info: dict[str, Any]


def write_map_tiff(path: Path, data: NDArray[Any], *, pixel_mm: float, unit: str) -> None:
    """Write one map as tiled, compressed BigTIFF with its resolution and unit.

    Parameters
    ----------
    path
        Output file.
    data
        (H, W) or (H, W, 3) array of one of the dtypes in ``MAP_DTYPES``.
    pixel_mm
        Pixel pitch, mm; written as the TIFF resolution in pixels per centimetre.
    unit
        Unit of the values (for example ``"um"``), kept in the image description.
    """
    per_cm = 10.0 / pixel_mm
    with tifffile.TiffWriter(path, bigtiff=True) as tif:
        tif.write(
            data,
            tile=(TIFF_TILE, TIFF_TILE),
            compression="zlib",
            compressionargs={"level": 3},
            resolution=(per_cm, per_cm),
            resolutionunit="CENTIMETER",
            photometric="rgb" if data.ndim == 3 else "minisblack",
            metadata={"unit": unit, "pixel_mm": pixel_mm},
        )


def write_stitched_maps(
    path: Path,
    *,
    painting: str,
    pixel_mm: float,
    color_linear: NDArray[np.uint16],
    height_um: NDArray[np.float32],
    gloss: NDArray[np.float32],
    mask_normal: NDArray[np.uint8],
    mask_shadow: NDArray[np.uint8],
    coverage: NDArray[np.uint8],
    extra: dict[str, Any] | None = None,
) -> None:
    """Write in-memory whole-painting maps in the stitched layout (small paintings, tests)."""
    arrays: dict[str, NDArray[Any]] = {
        "color_linear": color_linear,
        "height_um": height_um,
        "gloss": gloss,
        "mask_normal": mask_normal,
        "mask_shadow": mask_shadow,
        "coverage": coverage,
    }
    shape = height_um.shape
    for name, arr in arrays.items():
        if arr.dtype != MAP_DTYPES[name]:
            raise StitchedMapsError(f"{name}: dtype {arr.dtype}, expected {MAP_DTYPES[name]}")
        if arr.shape[:2] != shape:
            raise StitchedMapsError(f"{name}: shape {arr.shape[:2]}, expected {shape}")
    path.mkdir(parents=True, exist_ok=True)
    units = {
        "color_linear": "reflectance*65535",
        "height_um": "um",
        "gloss": "relative",
        "mask_normal": "bool",
        "mask_shadow": "bool",
        "coverage": "bool",
    }
    for name, arr in arrays.items():
        write_map_tiff(path / MAP_FILES[name], arr, pixel_mm=pixel_mm, unit=units[name])
    info = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "painting": painting,
        "pixel_mm": pixel_mm,
        "shape": list(shape),
        "units": units,
        "files": MAP_FILES,
        **(extra or {}),
    }
    (path / "maps.json").write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")


def open_stitched_maps(path: Path) -> StitchedMaps:
    """Open a stitched folder for region reads, checking that it is complete.

    Raises
    ------
    StitchedMapsError
        Naming the folder and the file that is missing, unreadable or inconsistent.
    """
    info_path = path / "maps.json"
    try:
        info = json.loads(info_path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise StitchedMapsError(f"{path}: not a stitched folder (no maps.json)") from exc
    except (OSError, json.JSONDecodeError) as exc:
        raise StitchedMapsError(f"{info_path}: unreadable ({exc})") from exc
    if info.get("format") != FORMAT_NAME or info.get("version") != FORMAT_VERSION:
        raise StitchedMapsError(
            f"{info_path}: format {info.get('format')!r} version {info.get('version')!r}, "
            f"expected {FORMAT_NAME!r} version {FORMAT_VERSION}"
        )
    try:
        shape = (int(info["shape"][0]), int(info["shape"][1]))
        pixel_mm = float(info["pixel_mm"])
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise StitchedMapsError(f"{info_path}: missing or bad 'shape'/'pixel_mm'") from exc
    arrays: dict[str, Any] = {}
    for name, filename in MAP_FILES.items():
        file = path / filename
        if not file.is_file():
            raise StitchedMapsError(f"{file}: missing")
        try:
            store = tifffile.imread(file, aszarr=True, level=0)
            arr = zarr.open_array(store, mode="r")
        except Exception as exc:  # tifffile raises many kinds on a corrupt file
            raise StitchedMapsError(f"{file}: unreadable TIFF ({exc})") from exc
        if tuple(arr.shape[:2]) != shape:
            raise StitchedMapsError(f"{file}: shape {tuple(arr.shape[:2])}, maps.json says {shape}")
        if np.dtype(arr.dtype) != MAP_DTYPES[name]:
            raise StitchedMapsError(f"{file}: dtype {arr.dtype}, expected {MAP_DTYPES[name]}")
        arrays[name] = arr
    return StitchedMaps(
        path=path,
        painting=str(info.get("painting", "")),
        pixel_mm=pixel_mm,
        shape=shape,
        info=info,
        **arrays,
    )
