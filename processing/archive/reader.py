"""Reading a scan archive: typed manifest and tile records, frames memory-mapped on demand."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from pydantic import ValidationError

from processing.archive.errors import FrameError, TileError
from processing.archive.frames import open_frame
from processing.archive.models import FrameEntry, Manifest, TileRecord
from processing.archive.writer import TILE_RECORD_NAME, TILES_DIR, load_manifest

if TYPE_CHECKING:
    from processing.virtual_rig.rig import Rig


@dataclass(frozen=True)
class TileView:
    """One complete tile on disk. Frames are opened only when asked for."""

    path: Path
    record: TileRecord

    @property
    def tile_id(self) -> str:
        """The tile's id, e.g. ``r00_c01``."""
        return self.record.tile_id

    def entry(self, name: str) -> FrameEntry:
        """The tile.json entry of frame ``name``."""
        for e in self.record.frames:
            if e.meta.name == name:
                return e
        raise FrameError(f"tile {self.tile_id}: no frame {name!r}")

    def frame(self, name: str) -> npt.NDArray[np.uint16]:
        """Frame ``name`` as a read-only (memory-mapped) uint16 array, (H, W) or (H, W, 3)."""
        e = self.entry(name)
        arr = open_frame(self.path / e.file)
        if tuple(arr.shape) != e.shape:
            raise FrameError(
                f"tile {self.tile_id}, {e.file}: shape {arr.shape}, recorded {e.shape}"
            )
        return arr

    def frames(self) -> Iterator[tuple[FrameEntry, npt.NDArray[np.uint16]]]:
        """Every frame in recorded order, opened lazily one at a time."""
        for e in self.record.frames:
            yield e, self.frame(e.meta.name)


@dataclass(frozen=True)
class Archive:
    """An open scan archive. Ground truth is never reachable from here."""

    root: Path
    manifest: Manifest

    @property
    def tiles_dir(self) -> Path:
        """``<archive>/tiles``."""
        return self.root / TILES_DIR

    def tile_ids(self) -> list[str]:
        """Ids of the grid's tiles present on disk, in capture order."""
        return [t.id for t in self.manifest.grid.tiles if (self.tiles_dir / t.id).is_dir()]

    def tile(self, tile_id: str) -> TileView:
        """Tile ``tile_id``; ``TileError`` if it is absent or its tile.json is unreadable."""
        folder = self.tiles_dir / tile_id
        path = folder / TILE_RECORD_NAME
        try:
            record = TileRecord.model_validate_json(path.read_bytes())
        except OSError as exc:
            raise TileError(f"tile {tile_id}: {path} cannot be read ({exc.strerror})") from exc
        except ValidationError as exc:
            raise TileError(f"tile {tile_id}: {path} is not a valid tile record") from exc
        return TileView(path=folder, record=record)

    def tiles(self) -> Iterator[TileView]:
        """Every present tile in capture order."""
        for tid in self.tile_ids():
            yield self.tile(tid)

    def nominal_rig(self) -> Rig:
        """The design rig the manifest carries (poses are to be solved from calibration)."""
        from processing.virtual_rig.rig_file import rig_from_dict  # OpenCV: import when used

        source = f"{self.root / 'manifest.json'}: rig"
        return rig_from_dict(self.manifest.rig.geometry, source=source)

    def calibration_path(self) -> Path | None:
        """The calibration file or folder the manifest refers to, resolved."""
        ref = self.manifest.calibration
        if ref is None:
            return None
        p = Path(ref.path)
        return p if p.is_absolute() else self.root / p


def open_archive(path: Path | str) -> Archive:
    """Open the archive at ``path`` (raises ``NotAnArchiveError`` / ``ManifestError``)."""
    root = Path(path)
    return Archive(root=root, manifest=load_manifest(root))
