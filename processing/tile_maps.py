"""Per-tile maps: what tile reconstruction writes and the stitcher reads.

A *tile-maps set* is one folder (documented in ``docs/tile-maps.md``)::

    tilemaps.json            the planned grid: every planned tile id, row, col, stage position
    <tile_id>/tile.json      TileMapsInfo: id, grid row/col, stage positions, pixel size, shape,
                             world position of pixel (0, 0) as reconstructed
    <tile_id>/color_linear.tif   (H, W, 3) linear RGB, uint16 (65535 = 1) or float32 (1 = 1)
    <tile_id>/height_um.exr      (H, W) float32 height, µm (OpenEXR, channel "Z")
    <tile_id>/height_um.tif      (H, W) float32 height, µm (same values, tiled TIFF)
    <tile_id>/gloss.tif          (H, W) float32 corrected gloss (relative)
    <tile_id>/mask_normal.tif    (H, W) uint8, 1 = normal > 10° off the global normal
    <tile_id>/mask_shadow.tif    (H, W) uint8, 1 = in the gloss panel's cast shadow
    <tile_id>/mask_infilled.tif  (H, W) uint8, 1 = the gloss there is infilled (any reason);
                                 optional: sets written before it have none
    <tile_id>/quality.tif        (H, W) float32 confidence in [0, 1]
    <tile_id>/valid.tif          (H, W) uint8, 1 = the pixel was measured

Rows run along +y (down the painting), columns along +x. Pixel (r, c) has its
centre at world ``(origin_x_mm + (c + 0.5) * pixel_mm, origin_y_mm + (r + 0.5) * pixel_mm)``.
A tile listed in ``tilemaps.json`` without a folder is *missing*.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import OpenEXR
import tifffile
import zarr
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError

TILE_FORMAT = "paintscan-tile-maps"
SET_FORMAT = "paintscan-tile-maps-set"
FORMAT_VERSION = 1
SET_INDEX = "tilemaps.json"
TILE_INDEX = "tile.json"
FILES = {
    "color_linear": "color_linear.tif",
    "height_um": "height_um.tif",
    "gloss": "gloss.tif",
    "mask_normal": "mask_normal.tif",
    "mask_shadow": "mask_shadow.tif",
    "quality": "quality.tif",
    "valid": "valid.tif",
}
# Maps a tile may lack (sets written before they existed); readers give None for them.
OPTIONAL_FILES = {
    "mask_infilled": "mask_infilled.tif",
}
ALL_FILES = FILES | OPTIONAL_FILES
HEIGHT_EXR = "height_um.exr"
_TIFF_TILE = 256


class TileMapsError(Exception):
    """A tile-maps folder or set is missing, unreadable or inconsistent; names the file."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TileMapsInfo(_Strict):
    """tile.json of one tile's maps."""

    format: Literal["paintscan-tile-maps"] = "paintscan-tile-maps"
    version: Literal[1] = 1
    tile_id: str = Field(min_length=1)
    row: int = Field(ge=0)
    col: int = Field(ge=0)
    stage_commanded_mm: tuple[float, float] = Field(description="(x, y) of the tile centre")
    stage_reported_mm: tuple[float, float] | None = None
    pixel_mm: float = Field(gt=0)
    shape: tuple[int, int] = Field(description="(rows, cols) of every map")
    origin_mm: tuple[float, float] = Field(
        description="world (x, y) of the top-left corner of pixel (0, 0), as reconstructed"
    )
    color_dtype: Literal["uint16", "float32"] = "uint16"
    simulated: bool = False
    units: dict[str, str] = Field(
        default_factory=lambda: {
            "color_linear": "reflectance (uint16: /65535)",
            "height_um": "um",
            "gloss": "relative",
            "quality": "0-1",
        }
    )


class PlannedTileEntry(_Strict):
    """One planned tile in tilemaps.json."""

    tile_id: str
    row: int = Field(ge=0)
    col: int = Field(ge=0)
    x_mm: float
    y_mm: float


class TileMapsSetInfo(_Strict):
    """tilemaps.json: the planned grid of a tile-maps set."""

    format: Literal["paintscan-tile-maps-set"] = "paintscan-tile-maps-set"
    version: Literal[1] = 1
    painting: str = ""
    pixel_mm: float = Field(gt=0)
    rows: int = Field(ge=1)
    cols: int = Field(ge=1)
    tile_width_mm: float = Field(gt=0)
    tile_height_mm: float = Field(gt=0)
    planned: tuple[PlannedTileEntry, ...] = Field(min_length=1)
    simulated: bool = False


@dataclass(frozen=True)
class TileMaps:
    """One tile's maps in memory.

    Attributes
    ----------
    info : TileMapsInfo
    color_linear : (H, W, 3) uint16 or float32, linear RGB
    height_um : (H, W) float32, µm
    gloss : (H, W) float32
    mask_normal, mask_shadow, valid : (H, W) uint8 in {0, 1}
    quality : (H, W) float32 in [0, 1]
    mask_infilled : (H, W) uint8 in {0, 1}, or None
        1 = the gloss value is infilled, for any reason (it includes
        ``mask_normal`` and ``mask_shadow``); None = not recorded (older sets).
    """

    info: TileMapsInfo
    color_linear: NDArray[Any]
    height_um: NDArray[np.float32]
    gloss: NDArray[np.float32]
    mask_normal: NDArray[np.uint8]
    mask_shadow: NDArray[np.uint8]
    quality: NDArray[np.float32]
    valid: NDArray[np.uint8]
    mask_infilled: NDArray[np.uint8] | None = None


_DTYPES: dict[str, tuple[np.dtype[Any], ...]] = {
    "color_linear": (np.dtype(np.uint16), np.dtype(np.float32)),
    "height_um": (np.dtype(np.float32),),
    "gloss": (np.dtype(np.float32),),
    "mask_normal": (np.dtype(np.uint8),),
    "mask_shadow": (np.dtype(np.uint8),),
    "quality": (np.dtype(np.float32),),
    "valid": (np.dtype(np.uint8),),
    "mask_infilled": (np.dtype(np.uint8),),
}


def _check_maps(maps: TileMaps) -> None:
    shape = tuple(maps.info.shape)
    for name in ALL_FILES:
        arr = getattr(maps, name)
        if arr is None and name in OPTIONAL_FILES:
            continue
        if arr.dtype not in _DTYPES[name]:
            raise TileMapsError(f"tile {maps.info.tile_id}: {name} dtype {arr.dtype} not allowed")
        if tuple(arr.shape[:2]) != shape:
            raise TileMapsError(
                f"tile {maps.info.tile_id}: {name} shape {arr.shape[:2]}, tile.json says {shape}"
            )
    if maps.color_linear.ndim != 3 or maps.color_linear.shape[2] != 3:
        raise TileMapsError(f"tile {maps.info.tile_id}: color_linear must be (H, W, 3)")
    if str(maps.color_linear.dtype) != maps.info.color_dtype:
        raise TileMapsError(
            f"tile {maps.info.tile_id}: color dtype {maps.color_linear.dtype}, "
            f"tile.json says {maps.info.color_dtype}"
        )


def _write_tiff(path: Path, data: NDArray[Any], *, pixel_mm: float, unit: str) -> None:
    per_cm = 10.0 / pixel_mm
    with tifffile.TiffWriter(path, bigtiff=True) as tif:
        tif.write(
            data,
            tile=(_TIFF_TILE, _TIFF_TILE),
            compression="zlib",
            compressionargs={"level": 1},
            predictor=data.dtype.kind in "ui",
            resolution=(per_cm, per_cm),
            resolutionunit="CENTIMETER",
            photometric="rgb" if data.ndim == 3 else "minisblack",
            metadata={"unit": unit, "pixel_mm": pixel_mm},
        )


def write_height_exr(path: Path, height_um: NDArray[np.float32], *, pixel_mm: float) -> None:
    """Write a (H, W) float32 height map (µm) as a ZIP-compressed OpenEXR, channel ``Z``."""
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        "unit": "um",
        "pixel_mm": float(pixel_mm),
    }
    OpenEXR.File(header, {"Z": np.ascontiguousarray(height_um, dtype=np.float32)}).write(str(path))


def read_height_exr(path: Path) -> NDArray[np.float32]:
    """Read the ``Z`` channel of an EXR written by ``write_height_exr``, (H, W) float32."""
    try:
        f = OpenEXR.File(str(path), separate_channels=True)
        z = f.channels()["Z"].pixels
    except Exception as exc:  # the binding raises plain RuntimeError/KeyError on bad files
        raise TileMapsError(f"{path}: unreadable height EXR ({exc})") from exc
    return np.asarray(z, dtype=np.float32)


def write_tile_maps(folder: Path, maps: TileMaps, *, exr: bool = True) -> None:
    """Write one tile's maps into ``folder`` (created), tile.json last.

    Optional maps (``OPTIONAL_FILES``) that are None are not written.

    Parameters
    ----------
    folder
        The tile's folder, normally ``<set>/<tile_id>``.
    maps
        The maps; dtypes and shapes are checked against ``maps.info``.
    exr
        Also write the height as OpenEXR (``height_um.exr``).
    """
    _check_maps(maps)
    folder.mkdir(parents=True, exist_ok=True)
    px = maps.info.pixel_mm
    units = {"height_um": "um", "quality": "0-1", "gloss": "relative"}
    for name, filename in ALL_FILES.items():
        arr = getattr(maps, name)
        if arr is not None:
            _write_tiff(folder / filename, arr, pixel_mm=px, unit=units.get(name, ""))
    if exr:
        write_height_exr(folder / HEIGHT_EXR, maps.height_um, pixel_mm=px)
    (folder / TILE_INDEX).write_text(maps.info.model_dump_json(indent=2) + "\n", encoding="utf-8")


def read_tile_info(folder: Path) -> TileMapsInfo:
    """The tile.json of a tile folder, validated."""
    path = folder / TILE_INDEX
    try:
        return TileMapsInfo.model_validate_json(path.read_bytes())
    except OSError as exc:
        raise TileMapsError(f"{path}: cannot be read ({exc.strerror})") from exc
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise TileMapsError(f"{path}: key {where!r}: {first['msg']}") from exc


def open_tile_map(folder: Path, name: str, info: TileMapsInfo) -> Any:
    """One map of a tile as a lazy, region-readable read-only zarr array.

    Parameters
    ----------
    folder
        The tile's folder.
    name
        A key of ``FILES`` or ``OPTIONAL_FILES`` (check ``has_tile_map`` first for those).
    info
        The tile's tile.json, for the shape and dtype checks.
    """
    file = folder / ALL_FILES[name]
    try:
        store = tifffile.imread(file, aszarr=True, level=0)
        arr = zarr.open_array(store, mode="r")
    except FileNotFoundError as exc:
        raise TileMapsError(f"tile {info.tile_id}: {file} missing") from exc
    except Exception as exc:  # tifffile raises many kinds on a corrupt file
        raise TileMapsError(f"tile {info.tile_id}: {file} unreadable ({exc})") from exc
    if tuple(arr.shape[:2]) != tuple(info.shape):
        raise TileMapsError(
            f"tile {info.tile_id}: {file} shape {tuple(arr.shape[:2])}, tile.json says {info.shape}"
        )
    if np.dtype(arr.dtype) not in _DTYPES[name]:
        raise TileMapsError(f"tile {info.tile_id}: {file} dtype {arr.dtype} not allowed")
    return arr


def has_tile_map(folder: Path, name: str) -> bool:
    """Whether the tile in ``folder`` has map ``name`` (True for every required map)."""
    return name in FILES or (folder / OPTIONAL_FILES[name]).is_file()


def read_tile_maps(folder: Path) -> TileMaps:
    """Read one tile's maps whole (``open_tile_map`` reads regions); absent optional maps: None."""
    info = read_tile_info(folder)
    arrays = {
        name: np.asarray(open_tile_map(folder, name, info)[...])
        for name in ALL_FILES
        if has_tile_map(folder, name)
    }
    maps = TileMaps(info=info, **arrays)
    _check_maps(maps)
    return maps


def write_tile_maps_set_info(root: Path, info: TileMapsSetInfo) -> None:
    """Write ``tilemaps.json`` of a tile-maps set (folder created)."""
    root.mkdir(parents=True, exist_ok=True)
    (root / SET_INDEX).write_text(info.model_dump_json(indent=2) + "\n", encoding="utf-8")


def read_tile_maps_set_info(root: Path) -> TileMapsSetInfo:
    """The tilemaps.json of a tile-maps set, validated."""
    path = root / SET_INDEX
    try:
        return TileMapsSetInfo.model_validate_json(path.read_bytes())
    except FileNotFoundError as exc:
        raise TileMapsError(f"{root}: not a tile-maps set (no {SET_INDEX})") from exc
    except OSError as exc:
        raise TileMapsError(f"{path}: cannot be read ({exc.strerror})") from exc
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise TileMapsError(f"{path}: key {where!r}: {first['msg']}") from exc


def present_tiles(root: Path, info: TileMapsSetInfo) -> tuple[list[str], list[str]]:
    """(present, missing) planned tile ids: present ones have a complete tile.json."""
    present: list[str] = []
    missing: list[str] = []
    for t in info.planned:
        (present if (root / t.tile_id / TILE_INDEX).is_file() else missing).append(t.tile_id)
    return present, missing
