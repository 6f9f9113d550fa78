"""Writing a scan archive: the manifest once, then each tile atomically.

A tile is assembled in ``tiles/.partial/<tile>.<random>/`` (frames first, then
tile.json), every file and the folder are fsynced, and the folder is renamed to
``tiles/<tile>/`` in one step. A crash at any moment leaves either no tile or a
complete one; leftovers in ``.partial`` are removed when the archive is reopened.
"""

from __future__ import annotations

import json
import shutil
import uuid
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import numpy.typing as npt
from pydantic import ValidationError

from processing.archive.digest import file_sha256, fsync_dir, write_atomic, write_durable
from processing.archive.errors import (
    ArchiveError,
    FrameError,
    ManifestError,
    NotAnArchiveError,
    TileError,
    TileExistsError,
)
from processing.archive.frames import frame_file_name, write_frame_tiff
from processing.archive.models import FrameEntry, FrameMeta, Manifest, TileCapture, TileRecord

MANIFEST_NAME = "manifest.json"
TILES_DIR = "tiles"
PARTIAL_DIR = ".partial"
TILE_RECORD_NAME = "tile.json"


def software_tag() -> str:
    """The TIFF Software tag: ``paintscan <version>``."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"paintscan {version('paintscan')}"
    except PackageNotFoundError:
        return "paintscan (unknown version)"


def load_manifest(root: Path) -> Manifest:
    """Read and validate ``root/manifest.json``."""
    path = root / MANIFEST_NAME
    if not root.is_dir() or not path.is_file():
        raise NotAnArchiveError(f"{root}: not a scan archive (no {MANIFEST_NAME})")
    try:
        return Manifest.model_validate_json(path.read_bytes())
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ManifestError(f"{path}: {where}: {first['msg']}") from exc


def manifest_bytes(manifest: Manifest) -> bytes:
    """manifest.json as written: indented, keys in model order, trailing newline."""
    return (manifest.model_dump_json(indent=2) + "\n").encode()


def tile_record_bytes(record: TileRecord) -> bytes:
    """tile.json as written."""
    return (record.model_dump_json(indent=2) + "\n").encode()


class ArchiveWriter:
    """Writes tiles into an archive whose manifest already exists.

    Make one with ``ArchiveWriter.create`` (new archive) or ``ArchiveWriter.open``
    (resume). Only one writer per archive at a time.
    """

    def __init__(self, root: Path, manifest: Manifest) -> None:
        self.root = root
        self.manifest = manifest
        self._planned = {f.meta.name: f for f in manifest.capture.frames}
        self._grid_ids = {t.id for t in manifest.grid.tiles}
        self._software = software_tag()

    @classmethod
    def create(cls, path: Path, manifest: Manifest) -> ArchiveWriter:
        """Make a new archive at ``path`` holding ``manifest``.

        ``path`` may already exist (e.g. holding the ``calibration/`` folder the
        manifest refers to) but must not hold a manifest or tiles yet.
        """
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise ArchiveError(f"{path}: exists and is not a folder")
        tiles = path / TILES_DIR
        if (path / MANIFEST_NAME).exists() or (tiles.is_dir() and any(tiles.iterdir())):
            raise ArchiveError(f"{path}: already holds an archive")
        (path / TILES_DIR / PARTIAL_DIR).mkdir(parents=True, exist_ok=True)
        write_atomic(path / MANIFEST_NAME, manifest_bytes(manifest))
        fsync_dir(path / TILES_DIR)
        fsync_dir(path)
        if path.parent.exists():
            fsync_dir(path.parent)
        return cls(path, manifest)

    @classmethod
    def open(cls, path: Path) -> ArchiveWriter:
        """Reopen an archive to add tiles; removes half-written tiles left by a crash."""
        path = Path(path)
        writer = cls(path, load_manifest(path))
        writer.discard_partial()
        return writer

    @property
    def tiles_dir(self) -> Path:
        """``<archive>/tiles``."""
        return self.root / TILES_DIR

    def discard_partial(self) -> list[str]:
        """Delete unfinished tile folders; return their names."""
        partial = self.tiles_dir / PARTIAL_DIR
        partial.mkdir(parents=True, exist_ok=True)
        gone = []
        for p in sorted(partial.iterdir()):
            if p.is_dir():
                shutil.rmtree(p)
            else:
                p.unlink()
            gone.append(p.name)
        if gone:
            fsync_dir(partial)
        return gone

    def tile_done(self, tile_id: str, *, verify_checksums: bool = True) -> bool:
        """True when the tile is present and complete: all planned frames, sizes and checksums."""
        folder = self.tiles_dir / tile_id
        try:
            record = TileRecord.model_validate_json((folder / TILE_RECORD_NAME).read_bytes())
        except (OSError, ValidationError):
            return False
        names = {f.meta.name for f in record.frames}
        required = {n for n, f in self._planned.items() if not f.optional}
        if record.tile_id != tile_id or not required <= names <= set(self._planned):
            return False
        for entry in record.frames:
            path = folder / entry.file
            try:
                if path.stat().st_size != entry.bytes:
                    return False
            except OSError:
                return False
            if verify_checksums and file_sha256(path) != entry.sha256:
                return False
        return True

    def done_tiles(self, *, verify_checksums: bool = False) -> list[str]:
        """Ids of complete tiles, in capture order."""
        return [
            t.id
            for t in self.manifest.grid.tiles
            if self.tile_done(t.id, verify_checksums=verify_checksums)
        ]

    def begin_tile(self, tile_id: str) -> TileWrite:
        """Start writing ``tile_id``: its frames go one at a time into a temporary folder.

        Raises
        ------
        TileError
            The tile is not in the grid.
        TileExistsError
            The tile is already complete.
        """
        if tile_id not in self._grid_ids:
            raise TileError(f"tile {tile_id!r} is not in the archive's grid")
        final = self.tiles_dir / tile_id
        if final.exists():
            if self.tile_done(tile_id):
                raise TileExistsError(f"tile {tile_id} is already complete in {self.root}")
            # An incomplete folder can only come from outside this writer; keep it aside.
            final.rename(self.tiles_dir / PARTIAL_DIR / f"{tile_id}.stale-{uuid.uuid4().hex[:8]}")
        tmp = self.tiles_dir / PARTIAL_DIR / f"{tile_id}.{uuid.uuid4().hex[:12]}"
        tmp.mkdir(parents=True)
        grid_tile = next(t for t in self.manifest.grid.tiles if t.id == tile_id)
        return TileWrite(self, grid_tile.id, grid_tile.row, grid_tile.col, tmp)

    def write_tile(
        self,
        tile_id: str,
        frames: Iterable[tuple[FrameMeta, npt.NDArray[np.uint16]]],
        record: TileCapture,
    ) -> TileRecord:
        """Write a whole tile atomically and return its record.

        Parameters
        ----------
        tile_id : str
            A tile of the manifest's grid that is not yet complete.
        frames : iterable of (FrameMeta, (H, W) or (H, W, 3) uint16)
            Consumed one at a time, so frames can arrive while earlier ones are written.
            Together they must be exactly the manifest's planned frames, with its shapes.
        record : TileCapture
            Stage positions, capture times and firmware events.

        Raises
        ------
        TileExistsError
            The tile is already complete.
        FrameError
            A frame is missing, unplanned, repeated, or of the wrong shape/dtype;
            nothing becomes visible.
        """
        with self.begin_tile(tile_id) as tile:
            for meta, image in frames:
                tile.add(meta, image)
            return tile.commit(record)

    def check_frame(self, meta: FrameMeta, image: npt.NDArray[np.uint16]) -> None:
        """Refuse a frame the manifest does not plan, or of another shape/dtype (``FrameError``)."""
        planned = self._planned.get(meta.name)
        if planned is None:
            raise FrameError(f"frame {meta.name!r} is not in the manifest's capture plan")
        if not self.manifest.capture.fits_plan(meta, planned):
            raise FrameError(f"frame {meta.name!r}: metadata differs from the capture plan")
        if tuple(image.shape) != planned.shape or image.dtype != np.dtype(planned.dtype):
            raise FrameError(
                f"frame {meta.name!r}: got {image.dtype}{tuple(image.shape)}, "
                f"planned {planned.dtype}{planned.shape}"
            )

    def write_json(self, relative: str, payload: object) -> Path:
        """Write an extra JSON file (e.g. ``logs/dose.json``) atomically inside the archive."""
        path = self.root / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, (json.dumps(payload, indent=2, sort_keys=True) + "\n").encode())
        return path


class TileWrite:
    """One tile being written into ``tiles/.partial/<tile>.<random>/`` (from ``begin_tile``).

    ``add`` writes each frame as it comes (fsynced, its SHA-256 computed while
    writing), so only the frame in hand is in memory; ``commit`` writes
    tile.json and renames the folder to ``tiles/<tile>`` once every planned
    frame is there. Used as a context manager, leaving without ``commit``
    (an error, a cancelled capture) deletes the folder; a crash leaves it in
    ``.partial``, where ``ArchiveWriter.open`` deletes it. Not thread-safe: one
    caller at a time.
    """

    def __init__(self, writer: ArchiveWriter, tile_id: str, row: int, col: int, folder: Path):
        self._writer = writer
        self.tile_id, self._row, self._col = tile_id, row, col
        self.folder = folder
        self._entries: dict[str, FrameEntry] = {}
        self._finished = False

    def __enter__(self) -> TileWrite:
        return self

    def __exit__(self, *exc: object) -> None:
        self.abort()

    @property
    def missing(self) -> list[str]:
        """Planned frames not written yet, in plan order (optional bracket frames left out)."""
        return [
            n for n, f in self._writer._planned.items() if n not in self._entries and not f.optional
        ]

    def add(self, meta: FrameMeta, image: npt.NDArray[np.uint16]) -> FrameEntry:
        """Write one planned frame; ``FrameError`` (tile aborted) if it does not fit the plan.

        Parameters
        ----------
        meta : FrameMeta
            Must equal the manifest's plan for ``meta.name``.
        image : (H, W) or (H, W, 3) uint16
            Raw DN with the planned shape, values within ``meta.bits``.
        """
        if self._finished:
            raise TileError(f"tile {self.tile_id}: already committed or aborted")
        try:
            self._writer.check_frame(meta, image)
            if meta.name in self._entries:
                raise FrameError(f"frame {meta.name!r} given twice")
            path = self.folder / frame_file_name(meta.name)
            written = write_frame_tiff(
                path,
                image,
                meta,
                software=self._writer._software,
                max_dn=self._writer.manifest.rig.sensor_max_dn(meta.bits),
            )
        except BaseException:
            self.abort()
            raise
        entry = FrameEntry(
            file=path.name,
            sha256=written.sha256,
            bytes=written.bytes,
            shape=tuple(int(s) for s in image.shape),
            dtype=str(image.dtype),
            meta=meta,
        )
        self._entries[meta.name] = entry
        return entry

    def commit(self, record: TileCapture) -> TileRecord:
        """Write tile.json (frames in plan order) and make the tile appear in one rename.

        Raises
        ------
        FrameError
            A planned frame was never added; the tile is aborted.
        """
        if self._finished:
            raise TileError(f"tile {self.tile_id}: already committed or aborted")
        try:
            missing = self.missing
            if missing:
                raise FrameError(
                    f"{len(missing)} planned frame(s) not given: {', '.join(missing[:5])}"
                )
            problem = self._writer.manifest.capture.exposure_problem(
                [e.meta for e in self._entries.values()], record.fringe_exposure
            )
            if problem:
                raise FrameError(f"tile {self.tile_id}: {problem}")
            tile_record = TileRecord(
                tile_id=self.tile_id,
                row=self._row,
                col=self._col,
                capture=record,
                frames=tuple(self._entries[n] for n in self._writer._planned if n in self._entries),
            )
            write_durable(self.folder / TILE_RECORD_NAME, tile_record_bytes(tile_record))
            fsync_dir(self.folder)
            tiles = self._writer.tiles_dir
            self.folder.rename(tiles / self.tile_id)
            self._finished = True
            fsync_dir(tiles)
            fsync_dir(tiles / PARTIAL_DIR)
        except BaseException:
            self.abort()
            raise
        return tile_record

    def abort(self) -> None:
        """Delete the unfinished folder (nothing once committed)."""
        if not self._finished:
            self._finished = True
            shutil.rmtree(self.folder, ignore_errors=True)
