"""The stitched canvas: a chunked zarr group on disk, or numpy arrays in memory.

Windows are aligned to the zarr chunks, so workers write disjoint chunks and
never need a lock. Color is stored as uint16 (``round(clip(v, 0, 1) * 65535)``),
the stitched layout's dtype.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from numpy.typing import NDArray

from processing.stitched_maps import MAP_DTYPES
from processing.stitching.tasks import INFILLED, MASKS, Placement
from processing.stitching.tile_source import TileSource
from processing.stitching.window import WindowResult, blend_window_task

MAP_NAMES = ("color_linear", "height_um", "gloss", "mask_normal", "mask_shadow", "coverage")


def color_to_uint16(color: NDArray[np.float32]) -> NDArray[np.uint16]:
    """Reflectance in [0, 1] to the stitched layout's uint16 (values outside are clipped)."""
    return np.round(np.clip(color, 0.0, 1.0) * 65535.0).astype(np.uint16)


def _dtype(name: str) -> np.dtype[Any]:
    return np.dtype(MAP_DTYPES[name])  # type: ignore[call-overload]


def _fill(name: str) -> Any:
    return float("nan") if _dtype(name).kind == "f" else 0


def create_canvas(
    path: Path, shape: tuple[int, int], *, chunk: int, infilled: bool = False
) -> None:
    """Create an empty zarr canvas of ``shape`` (rows, cols) with square ``chunk``s.

    ``infilled`` adds the optional ``mask_infilled`` map.
    """
    root = zarr.open_group(str(path), mode="w")
    for name in (*MAP_NAMES, INFILLED) if infilled else MAP_NAMES:
        full = (*shape, 3) if name == "color_linear" else shape
        chunks = (chunk, chunk, 3) if name == "color_linear" else (chunk, chunk)
        root.create_array(
            name,
            shape=full,
            chunks=chunks,
            dtype=_dtype(name),
            fill_value=_fill(name),
        )


def open_canvas(path: Path) -> dict[str, Any]:
    """The canvas arrays of a zarr canvas, by map name (read-only)."""
    root = zarr.open_group(str(path), mode="r")
    return {name: root[name] for name in (*MAP_NAMES, INFILLED) if name in root}


def _window_arrays(res: WindowResult) -> dict[str, NDArray[Any]]:
    out: dict[str, NDArray[Any]] = {
        "color_linear": color_to_uint16(res.color),
        "height_um": res.height_um,
        "gloss": res.gloss,
        "coverage": res.coverage,
    }
    for m, name in enumerate(res.mask_names):
        out[name] = np.ascontiguousarray(res.masks[..., m])
    return out


def write_window(path: Path, res: WindowResult) -> None:
    """Write one window's maps into the zarr canvas at ``path``."""
    root = zarr.open_group(str(path), mode="r+")
    r0, r1, c0, c1 = res.window
    for name, arr in _window_arrays(res).items():
        target: Any = root[name]
        target[r0:r1, c0:c1] = arr


def write_window_task(
    source: TileSource,
    placements: list[Placement],
    window: tuple[int, int, int, int],
    *,
    canvas_shape: tuple[int, int],
    sigma_px: float,
    band_px: float,
    store: Path,
    blend_tiles: int = 4,
    mask_names: tuple[str, ...] = MASKS,
) -> int:
    """Stitch one window and write it into the zarr canvas at ``store``; returns covered px."""
    res = blend_window_task(
        source,
        placements,
        window,
        canvas_shape=canvas_shape,
        sigma_px=sigma_px,
        band_px=band_px,
        blend_tiles=blend_tiles,
        mask_names=mask_names,
    )
    write_window(store, res)
    return int(res.coverage.sum())


@dataclass
class MemoryCanvas:
    """Stitched maps held in memory, filled window by window."""

    arrays: dict[str, NDArray[Any]]

    @classmethod
    def empty(cls, shape: tuple[int, int], *, infilled: bool = False) -> MemoryCanvas:
        """A canvas of ``shape`` (rows, cols) filled with NaN / 0 (+ ``mask_infilled``)."""
        arrays: dict[str, NDArray[Any]] = {}
        for name in (*MAP_NAMES, INFILLED) if infilled else MAP_NAMES:
            full = (*shape, 3) if name == "color_linear" else shape
            arrays[name] = np.full(full, _fill(name), dtype=_dtype(name))
        return cls(arrays=arrays)

    def put(self, res: WindowResult) -> None:
        """Insert one window's result."""
        r0, r1, c0, c1 = res.window
        for name, arr in _window_arrays(res).items():
            self.arrays[name][r0:r1, c0:c1] = arr
