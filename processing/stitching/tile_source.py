"""Where tile maps come from: a tile-maps folder on disk (lazy regions) or memory.

Both give each map as an array-like that is sliced for regions, so the same
task code runs in-memory and out-of-core. Folder sources are small and
picklable, for Dask workers.
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import tifffile
from numpy.typing import NDArray

from processing.tile_maps import (
    ALL_FILES,
    TileMaps,
    TileMapsInfo,
    has_tile_map,
    open_tile_map,
    read_tile_info,
)


class TileSource(Protocol):
    """Array-likes of each tile's maps, addressed by layout index and map name."""

    def info(self, k: int) -> TileMapsInfo:
        """tile.json of tile ``k``."""
        ...

    def array(self, k: int, name: str) -> Any:
        """Map ``name`` (a key of ``processing.tile_maps.FILES``) of tile ``k``."""
        ...

    def has(self, k: int, name: str) -> bool:
        """Whether tile ``k`` has map ``name`` (an optional map may be absent)."""
        ...


def _span(key: Any, n: int) -> tuple[int, int]:
    if key is Ellipsis:
        return 0, n
    if isinstance(key, slice):
        start, stop, step = key.indices(n)
        if step != 1:
            raise IndexError("TiffRegions reads contiguous regions only (step 1)")
        return start, max(stop, start)
    raise IndexError(f"TiffRegions takes slices, not {key!r}")


class DecodedTiles:
    """A small LRU of decoded TIFF tiles shared by the readers of one source copy.

    Neighbouring sample windows of one overlap fall in the same 256-px TIFF
    tiles; keeping the last ``max_tiles`` decoded saves decoding them again,
    and the bound keeps the memory at a few MiB whatever the tile count.
    """

    def __init__(self, max_tiles: int = 64) -> None:
        self.max_tiles = max_tiles
        self._tiles: OrderedDict[tuple[Any, int], NDArray[Any]] = OrderedDict()

    def get(self, key: tuple[Any, int]) -> NDArray[Any] | None:
        """The decoded tile under ``key`` (marked recently used), or None."""
        got = self._tiles.get(key)
        if got is not None:
            self._tiles.move_to_end(key)
        return got

    def put(self, key: tuple[Any, int], tile: NDArray[Any]) -> None:
        """Keep ``tile``, dropping the least recently used beyond ``max_tiles``."""
        self._tiles[key] = tile
        while len(self._tiles) > self.max_tiles:
            self._tiles.popitem(last=False)


class TiffRegions:
    """Region reads of a tiled TIFF: decodes only the TIFF tiles a region touches.

    Synchronous and without per-read set-up (the file and its tile index are
    opened once), which matters when a task reads hundreds of small blocks:
    through zarr each read cost ~10 ms of latency on a loaded machine.

    Parameters
    ----------
    path
        A TIFF whose first page is tiled (as every tile map is).
    cache
        Decoded tiles shared with other readers (keyed by ``path`` and tile index).

    Attributes
    ----------
    shape : (H, W) or (H, W, C) of the first page
    dtype : its dtype
    """

    def __init__(self, path: Path, cache: DecodedTiles | None = None) -> None:
        self._path = path
        self._cache = cache
        self._tif = tifffile.TiffFile(path)
        page = self._tif.pages.first
        if not page.is_tiled:
            self._tif.close()
            raise ValueError(f"{path}: not a tiled TIFF")
        self._page = page
        self.shape: tuple[int, ...] = tuple(int(s) for s in page.shape)
        self.dtype = np.dtype(page.dtype)
        self._th, self._tw = int(page.tilelength), int(page.tilewidth)
        self._ntx = math.ceil(int(page.imagewidth) / self._tw)

    def __getitem__(self, key: Any) -> NDArray[Any]:
        """The (rows, cols[, C]) region ``key`` (``...``, or one or two unit-step slices)."""
        keys = key if isinstance(key, tuple) else (key,)
        if len(keys) == 1:
            keys = (keys[0], slice(None))
        if len(keys) != 2:
            raise IndexError(f"TiffRegions takes (rows, cols) slices, not {key!r}")
        r0, r1 = _span(keys[0], self.shape[0])
        c0, c1 = _span(keys[1], self.shape[1])
        out = np.zeros((r1 - r0, c1 - c0, *self.shape[2:]), dtype=self.dtype)
        if r1 <= r0 or c1 <= c0:
            return out
        page, fh = self._page, self._tif.filehandle
        for ty in range(r0 // self._th, (r1 - 1) // self._th + 1):
            for tx in range(c0 // self._tw, (c1 - 1) // self._tw + 1):
                idx = ty * self._ntx + tx
                seg = None if self._cache is None else self._cache.get((self._path, idx))
                if seg is None:
                    fh.seek(page.dataoffsets[idx])
                    seg, _, _ = page.decode(fh.read(page.databytecounts[idx]), idx)
                    if seg is None:  # an empty tile reads as zeros, as in tifffile
                        continue
                    if self._cache is not None:
                        self._cache.put((self._path, idx), seg)
                y0, x0 = ty * self._th, tx * self._tw
                a0, a1 = max(r0, y0), min(r1, y0 + self._th)
                b0, b1 = max(c0, x0), min(c1, x0 + self._tw)
                block = seg[0, a0 - y0 : a1 - y0, b0 - x0 : b1 - x0]
                out[a0 - r0 : a1 - r0, b0 - c0 : b1 - c0] = block.reshape(
                    a1 - a0, b1 - b0, *self.shape[2:]
                )
        return out

    def close(self) -> None:
        """Close the file."""
        self._tif.close()


@dataclass(frozen=True)
class FolderTileSource:
    """Tiles in a tile-maps set folder; maps read region by region from the TIFFs.

    Each map is checked (``open_tile_map``: present, shape, dtype) and opened
    once per thread of each process copy of the source (a file handle and the
    decoded-tile cache are not shared between threads); pickling drops them,
    so a Dask task in a worker process opens what it reads.
    """

    root: Path
    infos: tuple[TileMapsInfo, ...]
    _local: threading.local = field(
        default_factory=threading.local, init=False, repr=False, compare=False, hash=False
    )

    @classmethod
    def open(cls, root: Path, tile_ids: list[str]) -> FolderTileSource:
        """Read the tile.json of every listed tile once."""
        return cls(root, tuple(read_tile_info(root / t) for t in tile_ids))

    def __reduce__(self) -> tuple[Any, ...]:
        return (FolderTileSource, (self.root, self.infos))

    def info(self, k: int) -> TileMapsInfo:
        """tile.json of tile ``k``."""
        return self.infos[k]

    def opened(self) -> dict[tuple[int, str], Any]:
        """The maps this thread has opened, by (tile, map name)."""
        local = self._local.__dict__
        if "open" not in local:
            local["open"] = {}
            local["decoded"] = DecodedTiles()
        opened: dict[tuple[int, str], Any] = local["open"]
        return opened

    def array(self, k: int, name: str) -> Any:
        """Region-readable array of map ``name`` of tile ``k`` (opened once per thread)."""
        opened = self.opened()
        got = opened.get((k, name))
        if got is None:
            info = self.infos[k]
            folder = self.root / info.tile_id
            got = open_tile_map(folder, name, info)  # the checks, with their messages
            with contextlib.suppress(ValueError):  # an untiled TIFF stays with zarr
                got = TiffRegions(folder / ALL_FILES[name], self._local.__dict__["decoded"])
            opened[(k, name)] = got
        return got

    def has(self, k: int, name: str) -> bool:
        """Whether tile ``k`` has map ``name`` (an optional map may be absent)."""
        return has_tile_map(self.root / self.infos[k].tile_id, name)


@dataclass(frozen=True)
class MemoryTileSource:
    """Tiles held in memory (tests, small paintings)."""

    tiles: tuple[TileMaps, ...]

    def info(self, k: int) -> TileMapsInfo:
        """tile.json of tile ``k``."""
        return self.tiles[k].info

    def array(self, k: int, name: str) -> Any:
        """The in-memory array of map ``name`` of tile ``k``."""
        return getattr(self.tiles[k], name)

    def has(self, k: int, name: str) -> bool:
        """Whether tile ``k`` has map ``name`` (an optional map may be None)."""
        return getattr(self.tiles[k], name) is not None
