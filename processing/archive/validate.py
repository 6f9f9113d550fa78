"""``check_archive``: every way an archive can be broken, each named with its location."""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterator
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any, Literal

import jsonschema
import numpy as np
from pydantic import ValidationError

from processing.archive.digest import file_sha256, path_digest
from processing.archive.errors import FrameError, NotAnArchiveError
from processing.archive.frames import read_frame_meta, read_frame_pixels
from processing.archive.models import Manifest, TileRecord
from processing.archive.tiling import parse_tile_id
from processing.archive.writer import MANIFEST_NAME, PARTIAL_DIR, TILE_RECORD_NAME, TILES_DIR

Severity = Literal["error", "warning"]

#: Reported stage position further than this from the commanded one is suspicious.
STAGE_TOLERANCE_MM = 0.5


@dataclass(frozen=True)
class Problem:
    """One thing wrong with an archive.

    ``code`` is a stable kebab-case identifier (listed in docs/scan-archive.md),
    ``where`` the file (relative to the archive) and key or frame, ``message``
    a sentence for a person.
    """

    code: str
    where: str
    message: str
    severity: Severity = "error"

    def __str__(self) -> str:
        return f"{self.severity}: {self.where}: {self.message} [{self.code}]"


def manifest_schema() -> dict[str, Any]:
    """The JSON Schema shipped with the package (``manifest.schema.json``)."""
    text = files("processing.archive").joinpath("manifest.schema.json").read_text()
    schema: dict[str, Any] = json.loads(text)
    return schema


def _json_path(parts: Any) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


def _schema_problems(data: Any) -> Iterator[Problem]:
    validator = jsonschema.Draft202012Validator(manifest_schema())
    for err in sorted(validator.iter_errors(data), key=lambda e: list(map(str, e.absolute_path))):
        where = f"{MANIFEST_NAME}: {_json_path(err.absolute_path)}"
        if err.validator == "additionalProperties":
            known = set(err.schema.get("properties", {}))
            extra = sorted(set(err.instance) - known) if isinstance(err.instance, dict) else []
            for key in extra:
                path = _json_path([*err.absolute_path, key])
                yield Problem(
                    "manifest-unknown-key", f"{MANIFEST_NAME}: {path}", f"unknown key {key!r}"
                )
            continue
        if err.validator == "required":
            yield Problem("manifest-missing-key", where, err.message)
            continue
        yield Problem("manifest-invalid", where, err.message)


def _grid_problems(m: Manifest) -> Iterator[Problem]:
    g = m.grid
    where = f"{MANIFEST_NAME}: grid.tiles"
    seen: dict[str, int] = {}
    cells: set[tuple[int, int]] = set()
    for k, t in enumerate(g.tiles):
        if t.id in seen:
            yield Problem("grid-duplicate-tile", f"{where}[{k}]", f"tile {t.id} listed twice")
        seen[t.id] = k
        if t.row >= g.rows or t.col >= g.cols:
            yield Problem(
                "grid-tile-outside",
                f"{where}[{k}]",
                f"tile {t.id} at row {t.row}, col {t.col} is outside the {g.rows} x {g.cols} grid",
            )
        if parse_tile_id(t.id) != (t.row, t.col):
            yield Problem(
                "grid-tile-id",
                f"{where}[{k}]",
                f"id {t.id} does not match row {t.row}, col {t.col}",
            )
        cells.add((t.row, t.col))
    if len(cells) != g.rows * g.cols:
        yield Problem(
            "grid-incomplete",
            where,
            f"{len(cells)} distinct tiles listed for a {g.rows} x {g.cols} grid",
        )


def _calibration_problems(root: Path, m: Manifest) -> Iterator[Problem]:
    ref = m.calibration
    if ref is None:
        yield Problem(
            "calibration-none",
            f"{MANIFEST_NAME}: calibration",
            "no calibration referenced",
            "warning",
        )
        return
    path = Path(ref.path) if Path(ref.path).is_absolute() else root / ref.path
    where = f"{MANIFEST_NAME}: calibration.path"
    if not path.exists():
        yield Problem("calibration-missing", where, f"{ref.path} does not exist")
        return
    if (ref.kind == "frames") != path.is_dir():
        yield Problem(
            "calibration-kind",
            where,
            f"{ref.path} is not a {'folder' if ref.kind == 'frames' else 'file'}",
        )
        return
    if path_digest(path) != ref.sha256:
        yield Problem(
            "calibration-checksum", where, f"{ref.path} does not match calibration.sha256"
        )


def _frame_problems(folder: Path, rel: str, m: Manifest, record: TileRecord) -> Iterator[Problem]:
    listed: dict[str, int] = {}
    for entry in record.frames:
        name = entry.meta.name
        where = f"{rel}/{entry.file}"
        if name in listed:
            yield Problem(
                "frame-duplicate", f"{rel}/{TILE_RECORD_NAME}", f"frame {name} listed twice"
            )
            continue
        listed[name] = 1
        planned = m.planned_frame(name)
        if planned is None:
            yield Problem(
                "frame-unplanned", where, f"frame {name} is not in the manifest's capture plan"
            )
        elif not m.capture.fits_plan(entry.meta, planned):
            yield Problem(
                "frame-metadata",
                where,
                f"tile.json metadata of {name} differs from the capture plan",
            )
        if planned is not None and (entry.shape != planned.shape or entry.dtype != planned.dtype):
            yield Problem(
                "frame-layout",
                where,
                f"recorded {entry.dtype}{entry.shape}, planned {planned.dtype}{planned.shape}",
            )
        path = folder / entry.file
        if not path.is_file():
            yield Problem("frame-missing", where, f"frame {name} is listed but its file is missing")
            continue
        size = path.stat().st_size
        if size != entry.bytes:
            yield Problem("frame-truncated", where, f"{size} bytes on disk, {entry.bytes} recorded")
            continue
        if file_sha256(path) != entry.sha256:
            yield Problem("frame-checksum", where, "SHA-256 does not match tile.json")
            continue
        try:
            arr = read_frame_pixels(path)
        except FrameError as exc:
            yield Problem("frame-unreadable", where, str(exc))
            continue
        try:
            meta = read_frame_meta(path)
        except FrameError as exc:
            yield Problem("frame-metadata-missing", where, str(exc))
            continue
        if tuple(arr.shape) != entry.shape or str(arr.dtype) != entry.dtype:
            yield Problem(
                "frame-layout",
                where,
                f"TIFF holds {arr.dtype}{arr.shape}, recorded {entry.dtype}{entry.shape}",
            )
        if meta != entry.meta:
            yield Problem(
                "frame-metadata", where, "TIFF ImageDescription metadata differs from tile.json"
            )
        elif arr.dtype == np.uint16 and arr.size:
            top = int(arr.max())
            if top > (1 << meta.bits) - 1:
                yield Problem(
                    "frame-range", where, f"value {top} exceeds the sensor's {meta.bits} bits"
                )
            elif top > (limit := m.rig.sensor_max_dn(meta.bits)):
                yield Problem(
                    "frame-range",
                    where,
                    f"value {top} exceeds the sensor's saturation code {limit} "
                    "(manifest.json rig.geometry.sensor.max_dn)",
                )
    problem = m.capture.exposure_problem(
        [e.meta for e in record.frames], record.capture.fringe_exposure
    )
    if problem:
        yield Problem("frame-exposure", f"{rel}/{TILE_RECORD_NAME}", problem)
    for planned in m.capture.frames:
        if planned.meta.name not in listed and not planned.optional:
            yield Problem(
                "frame-missing",
                f"{rel}/{TILE_RECORD_NAME}",
                f"planned frame {planned.meta.name} is not in the tile",
            )
    recorded_files = {e.file for e in record.frames}
    for p in sorted(folder.iterdir()):
        if p.name != TILE_RECORD_NAME and p.name not in recorded_files:
            yield Problem("tile-stray-file", f"{rel}/{p.name}", "file not listed in tile.json")


def _tile_problems(root: Path, m: Manifest) -> Iterator[Problem]:
    tiles_dir = root / TILES_DIR
    grid = {t.id: t for t in m.grid.tiles}
    if not tiles_dir.is_dir():
        yield Problem("tiles-folder-missing", TILES_DIR, "no tiles/ folder")
        return
    claimed: dict[str, str] = {}
    present: set[str] = set()
    for folder in sorted(tiles_dir.iterdir()):
        rel = f"{TILES_DIR}/{folder.name}"
        if folder.name == PARTIAL_DIR:
            for p in sorted(folder.iterdir()):
                yield Problem(
                    "tile-partial",
                    f"{rel}/{p.name}",
                    "unfinished tile left by an interrupted write",
                    "warning",
                )
            continue
        if not folder.is_dir():
            yield Problem("tile-stray-file", rel, "file in tiles/ that is not a tile folder")
            continue
        rc = parse_tile_id(folder.name)
        if rc is None:
            yield Problem(
                "tile-unknown", rel, f"folder name {folder.name!r} is not a tile id (rRR_cCC)"
            )
            continue
        if folder.name not in grid:
            g = m.grid
            if rc[0] >= g.rows or rc[1] >= g.cols:
                yield Problem(
                    "tile-outside-grid",
                    rel,
                    f"row {rc[0]}, col {rc[1]} is outside the {g.rows} x {g.cols} grid",
                )
            else:
                yield Problem(
                    "tile-not-in-manifest", rel, f"tile {folder.name} is not in the manifest's grid"
                )
            continue
        rec_path = folder / TILE_RECORD_NAME
        if not rec_path.is_file():
            yield Problem("tile-record-missing", f"{rel}/{TILE_RECORD_NAME}", "no tile.json")
            continue
        try:
            record = TileRecord.model_validate_json(rec_path.read_bytes())
        except ValidationError as exc:
            first = exc.errors()[0]
            key = ".".join(str(p) for p in first["loc"]) or "(top level)"
            yield Problem("tile-record-invalid", f"{rel}/{TILE_RECORD_NAME}: {key}", first["msg"])
            continue
        if record.tile_id in claimed:
            yield Problem(
                "tile-duplicate",
                rel,
                f"also claims to be tile {record.tile_id}, like {claimed[record.tile_id]}",
            )
            continue
        claimed[record.tile_id] = rel
        if record.tile_id != folder.name or (record.row, record.col) != rc:
            yield Problem(
                "tile-id-mismatch", f"{rel}/{TILE_RECORD_NAME}", f"record says {record.tile_id}"
            )
            continue
        present.add(folder.name)
        cmd = record.capture.stage_commanded_mm
        rep = record.capture.stage_reported_mm
        if rep is not None and max(abs(cmd[0] - rep[0]), abs(cmd[1] - rep[1])) > STAGE_TOLERANCE_MM:
            yield Problem(
                "stage-position",
                f"{rel}/{TILE_RECORD_NAME}: capture.stage_reported_mm",
                f"reported {rep} is more than {STAGE_TOLERANCE_MM} mm from commanded {cmd}",
                "warning",
            )
        times = [e.t_ms for e in record.capture.events]
        if any(b < a for a, b in itertools.pairwise(times)):
            yield Problem(
                "events-order",
                f"{rel}/{TILE_RECORD_NAME}: capture.events",
                "firmware timestamps go backwards (controller reset mid-tile?)",
                "warning",
            )
        yield from _frame_problems(folder, rel, m, record)
    for t in m.grid.tiles:
        if t.id not in present and t.id not in claimed:
            yield Problem(
                "tile-missing",
                f"{TILES_DIR}/{t.id}",
                f"tile {t.id} (capture #{t.index}) is not in the archive",
            )


def check_archive(path: Path | str) -> list[Problem]:
    """Every problem found in the archive at ``path`` (empty when it is sound).

    Raises
    ------
    NotAnArchiveError
        ``path`` is not a folder holding manifest.json.
    """
    root = Path(path)
    man_path = root / MANIFEST_NAME
    if not root.is_dir() or not man_path.is_file():
        raise NotAnArchiveError(f"{root}: not a scan archive (no {MANIFEST_NAME})")
    try:
        data = json.loads(man_path.read_bytes())
    except (ValueError, UnicodeDecodeError) as exc:
        return [Problem("manifest-unreadable", MANIFEST_NAME, f"not valid JSON ({exc})")]
    problems = list(_schema_problems(data))
    if problems:
        return problems
    try:
        manifest = Manifest.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        key = ".".join(str(p) for p in first["loc"]) or "(top level)"
        return [Problem("manifest-invalid", f"{MANIFEST_NAME}: {key}", first["msg"])]
    problems.extend(_grid_problems(manifest))
    problems.extend(_calibration_problems(root, manifest))
    problems.extend(_tile_problems(root, manifest))
    return problems


def is_clean(problems: list[Problem]) -> bool:
    """True when no problem is an error (warnings allowed)."""
    return all(p.severity != "error" for p in problems)
