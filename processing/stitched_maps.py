"""Whole-painting maps on disk: the stitcher writes them, export reads them.

Layout of a stitched folder (documented in ``docs/stitched-maps.md``)::

    maps.json          format, version, painting name, pixel size, shape, units
    color_linear.tif   (H, W, 3) uint16 linear RGB, 0-65535 = reflectance 0-1
    height_um.tif      (H, W) float32 height above the canvas plane, µm
    gloss.tif          (H, W) float32 corrected gloss (relative), NaN = no data
    mask_normal.tif    (H, W) uint8, 1 = normal more than 10° off the global normal
    mask_shadow.tif    (H, W) uint8, 1 = in the gloss panel's cast shadow
    coverage.tif       (H, W) uint8, 1 = covered by at least one tile
    mask_infilled.tif  (H, W) uint8, 1 = gloss infilled (optional: when the tiles have it)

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
# written only when the tiles carry them; maps.json "files" lists what is there
OPTIONAL_MAP_FILES = {"mask_infilled": "mask_infilled.tif"}
MAP_DTYPES = {
    "color_linear": np.dtype(np.uint16),
    "height_um": np.dtype(np.float32),
    "gloss": np.dtype(np.float32),
    "mask_normal": np.dtype(np.uint8),
    "mask_shadow": np.dtype(np.uint8),
    "coverage": np.dtype(np.uint8),
    "mask_infilled": np.dtype(np.uint8),
}
UNITS = {
    "color_linear": "reflectance*65535",
    "height_um": "um",
    "gloss": "relative",
    "mask_normal": "bool",
    "mask_shadow": "bool",
    "coverage": "bool",
    "mask_infilled": "bool",
}
TIFF_TILE = 256
# Uncompressed tiles tifffile holds for its compression threads per batch (its
# default, 512 MiB, makes a writer's memory grow with the map up to that size).
TIFF_WRITE_BUFFER_BYTES = 16 * 2**20


class StitchedMapsError(Exception):
    """A stitched folder is missing, unreadable or inconsistent; the message names the file."""


@dataclass(frozen=True)
class StitchedMaps:
    """Lazy, region-readable whole-painting maps.

    Each map attribute is a read-only zarr array over the TIFF on disk;
    index it (``maps.height_um[r0:r1, :]``) to read a region. ``mask_infilled``
    is None when the folder has none (tiles without it, or written before it).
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
    mask_infilled: Any = None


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
    mask_infilled: NDArray[np.uint8] | None = None,
    extra: dict[str, Any] | None = None,
) -> None:
    """Write in-memory whole-painting maps in the stitched layout (small paintings, tests).

    ``mask_infilled`` (optional) is written only when given.
    """
    arrays: dict[str, NDArray[Any]] = {
        "color_linear": color_linear,
        "height_um": height_um,
        "gloss": gloss,
        "mask_normal": mask_normal,
        "mask_shadow": mask_shadow,
        "coverage": coverage,
    }
    if mask_infilled is not None:
        arrays["mask_infilled"] = mask_infilled
    shape = height_um.shape
    for name, arr in arrays.items():
        if arr.dtype != MAP_DTYPES[name]:
            raise StitchedMapsError(f"{name}: dtype {arr.dtype}, expected {MAP_DTYPES[name]}")
        if arr.shape[:2] != shape:
            raise StitchedMapsError(f"{name}: shape {arr.shape[:2]}, expected {shape}")
    path.mkdir(parents=True, exist_ok=True)
    files = _files(arrays)
    for name, arr in arrays.items():
        write_map_tiff(path / files[name], arr, pixel_mm=pixel_mm, unit=UNITS[name])
    info = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "painting": painting,
        "pixel_mm": pixel_mm,
        "shape": list(shape),
        "units": {k: v for k, v in UNITS.items() if k in files},
        "files": files,
        **(extra or {}),
    }
    (path / "maps.json").write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")


def _files(arrays: dict[str, Any]) -> dict[str, str]:
    """File of every map given: the required ones and the optional ones present."""
    return MAP_FILES | {k: v for k, v in OPTIONAL_MAP_FILES.items() if k in arrays}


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
    listed = info.get("files", {})
    optional = {k: v for k, v in OPTIONAL_MAP_FILES.items() if k in listed}
    for name, filename in (MAP_FILES | optional).items():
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


# --- out-of-core writer: streamed, tiled, pyramidal BigTIFF (and EXR for height) ---

HEIGHT_EXR_FILE = "height_um.exr"


def _downsample2(block: NDArray[Any], name: str) -> NDArray[Any]:
    """Halve a (h, w[, 3]) block: NaN-aware mean for float maps, mean for color, max for masks."""
    h, w = block.shape[:2]
    if h % 2 or w % 2:
        pad = [(0, h % 2), (0, w % 2)] + [(0, 0)] * (block.ndim - 2)
        block = np.pad(block, pad, mode="edge")
    h2, w2 = block.shape[0] // 2, block.shape[1] // 2
    q = block.reshape(h2, 2, w2, 2, *block.shape[2:])
    if block.dtype.kind == "f":
        finite = np.isfinite(q)
        total = np.where(finite, q, 0.0).sum(axis=(1, 3))
        count = finite.sum(axis=(1, 3))
        return np.where(count > 0, total / np.maximum(count, 1), np.nan).astype(block.dtype)
    if name == "color_linear":
        return np.round(q.astype(np.float32).mean(axis=(1, 3))).astype(block.dtype)
    return q.max(axis=(1, 3)).astype(block.dtype)


def _tiles(arr: Any, *, strip_rows: int = TIFF_TILE) -> Any:
    """Row-major TIFF tiles of a region-readable (H, W[, C]) array, read strip by strip."""
    h, w = int(arr.shape[0]), int(arr.shape[1])
    for r in range(0, h, strip_rows):
        strip = np.asarray(arr[r : r + strip_rows])
        for c in range(0, w, TIFF_TILE):
            part = strip[:, c : c + TIFF_TILE]
            block = np.zeros((TIFF_TILE, TIFF_TILE, *strip.shape[2:]), dtype=strip.dtype)
            block[: part.shape[0], : part.shape[1]] = part
            yield block


def pyramid_levels(shape: tuple[int, int], *, smallest: int = 2 * TIFF_TILE) -> int:
    """How many reduced levels a map of ``shape`` gets (each half the previous)."""
    n, size = 0, max(shape)
    while size > smallest:
        size = (size + 1) // 2
        n += 1
    return n


def _build_pyramid(scratch: Path, name: str, base: Any, n_levels: int) -> list[Any]:
    """Reduced levels of one map in a scratch zarr, each built strip by strip from the last."""
    levels = [base]
    for k in range(1, n_levels + 1):
        prev = levels[-1]
        h, w = int(prev.shape[0]), int(prev.shape[1])
        shape = ((h + 1) // 2, (w + 1) // 2, *prev.shape[2:])
        chunks = (TIFF_TILE, TIFF_TILE, *prev.shape[2:])
        arr = zarr.create_array(
            str(scratch / f"{name}_{k}"), shape=shape, chunks=chunks, dtype=prev.dtype
        )
        step = 2 * TIFF_TILE
        for r in range(0, h, step):
            arr[r // 2 : (r + step + 1) // 2] = _downsample2(np.asarray(prev[r : r + step]), name)
        levels.append(arr)
    return levels


def zlib_level(dtype: Any) -> int:
    """zlib level of a map's TIFF tiles: 3 for the uint8 masks, 1 for the rest.

    Color, height and gloss are dominated by measurement noise: level 1 is
    within 1 % of level 3's size and takes 14-42 % less CPU (bench/stitch_zlib.py);
    the masks are mostly runs, where level 3 is 21 % smaller and cheap anyway.
    """
    return 3 if np.dtype(dtype) == np.uint8 else 1


def write_pyramidal_tiff(
    path: Path,
    levels: list[Any],
    *,
    pixel_mm: float,
    unit: str,
    name: str,
    compress_threads: int = 2,
    level: int | None = None,
) -> None:
    """Write level 0 and its reduced levels (as SubIFDs) as tiled, compressed BigTIFF.

    Each level is read strip by strip (``TIFF_TILE`` rows), so memory stays at one
    strip whatever the map's size. Viewers that know pyramids (QuPath, napari,
    tifffile) use the SubIFDs; the rest show level 0. ``compress_threads`` TIFF
    tiles are zlib-compressed at once (tifffile's default is half the cores: 1 here).
    ``level``: zlib level of every level's tiles (default ``zlib_level`` of the dtype).
    """
    per_cm = 10.0 / pixel_mm
    with tifffile.TiffWriter(path, bigtiff=True) as tif:
        for k, arr in enumerate(levels):
            scale = 2**k
            tif.write(
                _tiles(arr),
                shape=tuple(arr.shape),
                dtype=arr.dtype,
                tile=(TIFF_TILE, TIFF_TILE),
                compression="zlib",
                compressionargs={"level": zlib_level(arr.dtype) if level is None else level},
                maxworkers=compress_threads,
                buffersize=TIFF_WRITE_BUFFER_BYTES,
                resolution=(per_cm / scale, per_cm / scale),
                resolutionunit="CENTIMETER",
                photometric="rgb" if len(arr.shape) == 3 else "minisblack",
                subifds=len(levels) - 1 if k == 0 else None,
                subfiletype=1 if k else 0,
                # plain JSON description: tifffile's "shaped" series does not span SubIFDs
                description=json.dumps(
                    {"unit": unit, "pixel_mm": pixel_mm, "map": name, "level": k}
                ),
                metadata=None,
            )


def write_height_exr_streamed(path: Path, height: Any, *, scratch: Path, pixel_mm: float) -> None:
    """Write a (H, W) float32 height map as EXR through a file-backed memory map.

    The rows are copied strip by strip into a raw file and the EXR encoder reads
    that map, so the height never has to fit in RAM (only in the page cache).
    """
    import OpenEXR

    h, w = int(height.shape[0]), int(height.shape[1])
    raw = scratch / "height.raw"
    mm = np.memmap(raw, dtype=np.float32, mode="w+", shape=(h, w))
    for r in range(0, h, 4 * TIFF_TILE):
        mm[r : r + 4 * TIFF_TILE] = np.asarray(height[r : r + 4 * TIFF_TILE], dtype=np.float32)
    mm.flush()
    del mm
    ro = np.memmap(raw, dtype=np.float32, mode="r", shape=(h, w))
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        "unit": "um",
        "pixel_mm": float(pixel_mm),
    }
    OpenEXR.File(header, {"Z": ro}).write(str(path))
    del ro
    raw.unlink()


def write_stitched_maps_streamed(
    path: Path,
    *,
    painting: str,
    pixel_mm: float,
    arrays: dict[str, Any],
    extra: dict[str, Any] | None = None,
    exr_height: bool = True,
    threads: int = 2,
    zlib: int | None = None,
) -> None:
    """Write whole-painting maps given as region-readable arrays (zarr), never whole in RAM.

    Same layout as ``write_stitched_maps`` (``open_stitched_maps`` reads it), but
    every TIFF is pyramidal (SubIFDs halving down to <= 512 px) and the height is
    also written as ``height_um.exr``.

    Parameters
    ----------
    path
        Output folder (created).
    arrays
        One region-readable array per key of ``MAP_FILES``, dtypes of ``MAP_DTYPES``;
        optionally also per key of ``OPTIONAL_MAP_FILES`` (written when given).
    threads
        Maps written at once (each file by one thread; zarr, zlib and numpy's
        reductions release the GIL, so this uses the cores a single map leaves idle).
    zlib
        One zlib level for every map (default: ``zlib_level`` per map), for benchmarks.
    """
    import shutil
    from concurrent.futures import ThreadPoolExecutor

    shape = tuple(int(s) for s in arrays["height_um"].shape[:2])
    files = _files(arrays)
    for name in files:
        arr = arrays[name]
        if np.dtype(arr.dtype) != MAP_DTYPES[name]:
            raise StitchedMapsError(f"{name}: dtype {arr.dtype}, expected {MAP_DTYPES[name]}")
        if tuple(arr.shape[:2]) != shape:
            raise StitchedMapsError(f"{name}: shape {arr.shape[:2]}, expected {shape}")
    path.mkdir(parents=True, exist_ok=True)
    scratch = path / ".pyramid-scratch"
    scratch.mkdir(exist_ok=True)
    try:
        n_levels = pyramid_levels((shape[0], shape[1]))

        def one_map(name: str) -> None:
            levels = _build_pyramid(scratch, name, arrays[name], n_levels)
            write_pyramidal_tiff(
                path / files[name],
                levels,
                pixel_mm=pixel_mm,
                unit=UNITS[name],
                name=name,
                level=zlib,
            )

        def exr() -> None:
            write_height_exr_streamed(
                path / HEIGHT_EXR_FILE, arrays["height_um"], scratch=scratch, pixel_mm=pixel_mm
            )

        with ThreadPoolExecutor(max(threads, 1)) as pool:
            # the float and color maps and the EXR first, so the last jobs are small masks
            big = ["color_linear", "height_um", "gloss"]
            jobs = [pool.submit(one_map, name) for name in big]
            if exr_height:
                jobs.append(pool.submit(exr))
            jobs += [pool.submit(one_map, name) for name in files if name not in big]
            for job in jobs:
                job.result()  # re-raises a job's error here
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    info = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "painting": painting,
        "pixel_mm": pixel_mm,
        "shape": list(shape),
        "units": {k: v for k, v in UNITS.items() if k in files},
        "files": files,
        "pyramid_levels": n_levels,
        **({"height_exr": HEIGHT_EXR_FILE} if exr_height else {}),
        **(extra or {}),
    }
    (path / "maps.json").write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")


def read_decimated(arr: Any, step: int, *, block_rows: int = 1024) -> NDArray[Any]:
    """Every ``step``-th row and column of a lazy 2-D or (H, W, C) array.

    Reads ``block_rows`` rows at a time, so a preview of a map of any size
    never holds more than one block of full-resolution rows.
    """
    blocks = []
    for r0 in range(0, arr.shape[0], block_rows):
        block = np.asarray(arr[r0 : r0 + block_rows])
        blocks.append(block[(-r0) % step :: step, ::step])
    return np.concatenate(blocks, axis=0)
