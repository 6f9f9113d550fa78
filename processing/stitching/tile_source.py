"""Where tile maps come from: a tile-maps folder on disk (lazy regions) or memory.

Both give each map as an array-like that is sliced for regions, so the same
task code runs in-memory and out-of-core. Folder sources are small and
picklable, for Dask workers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from processing.tile_maps import TileMaps, TileMapsInfo, open_tile_map, read_tile_info


class TileSource(Protocol):
    """Array-likes of each tile's maps, addressed by layout index and map name."""

    def info(self, k: int) -> TileMapsInfo:
        """tile.json of tile ``k``."""
        ...

    def array(self, k: int, name: str) -> Any:
        """Map ``name`` (a key of ``processing.tile_maps.FILES``) of tile ``k``."""
        ...


@dataclass(frozen=True)
class FolderTileSource:
    """Tiles in a tile-maps set folder; maps opened lazily as zarr over the TIFFs."""

    root: Path
    infos: tuple[TileMapsInfo, ...]

    @classmethod
    def open(cls, root: Path, tile_ids: list[str]) -> FolderTileSource:
        """Read the tile.json of every listed tile once."""
        return cls(root, tuple(read_tile_info(root / t) for t in tile_ids))

    def info(self, k: int) -> TileMapsInfo:
        """tile.json of tile ``k``."""
        return self.infos[k]

    def array(self, k: int, name: str) -> Any:
        """Lazy zarr array of map ``name`` of tile ``k``."""
        info = self.infos[k]
        return open_tile_map(self.root / info.tile_id, name, info)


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
