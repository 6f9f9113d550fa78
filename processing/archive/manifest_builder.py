"""Assembling a Manifest from the scan plan (used by the simulator and the edge)."""

from __future__ import annotations

import platform
import uuid
from collections.abc import Collection, Sequence
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from typing import Any, Literal

import numpy as np
import tifffile

from processing.archive.models import (
    CalibrationRef,
    Capture,
    FrameMeta,
    Grid,
    GridTile,
    Manifest,
    Painting,
    PatternSetRef,
    PlannedFrame,
    RigRef,
    Software,
)
from processing.archive.tiling import TileGrid


def utc_now() -> str:
    """Current time, ISO 8601 UTC with a ``Z``."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def software_versions(
    *, firmware_version: str | None = None, firmware_build: str | None = None
) -> Software:
    """Versions of paintscan, Python, numpy and tifffile in this process."""
    try:
        ours = version("paintscan")
    except PackageNotFoundError:
        ours = "unknown"
    return Software(
        paintscan=ours,
        python=platform.python_version(),
        numpy=np.__version__,
        tifffile=tifffile.__version__,
        firmware_version=firmware_version,
        firmware_build=firmware_build,
    )


def grid_model(grid: TileGrid) -> Grid:
    """The manifest's ``grid`` section from a planned ``TileGrid``."""
    return Grid(
        rows=grid.rows,
        cols=grid.cols,
        tile_width_mm=grid.tile_width_mm,
        tile_height_mm=grid.tile_height_mm,
        overlap=grid.overlap,
        tiles=tuple(
            GridTile(id=t.tile_id, row=t.row, col=t.col, index=t.index, x_mm=t.x_mm, y_mm=t.y_mm)
            for t in grid.tiles
        ),
    )


def planned_frames(
    frames: Sequence[tuple[FrameMeta, tuple[int, ...]]], optional: Collection[str] = ()
) -> tuple[PlannedFrame, ...]:
    """Planned frames from (metadata, array shape) pairs, in capture order.

    ``optional`` names the exposure-bracket frames a tile may leave out.
    """
    return tuple(
        PlannedFrame(meta=m, shape=tuple(int(s) for s in shape), optional=m.name in optional)
        for m, shape in frames
    )


def build_manifest(
    *,
    painting: Painting,
    rig_geometry: dict[str, Any],
    rig_preset: str | None,
    grid: TileGrid,
    frames: Sequence[tuple[FrameMeta, tuple[int, ...]]],
    patterns: PatternSetRef,
    polarizer_deg: Sequence[float],
    led_level: float,
    exposures_s: dict[str, float],
    simulated: bool,
    calibration: CalibrationRef | None = None,
    software: Software | None = None,
    scan_id: str | None = None,
    fringe_exposure: Literal["fixed", "metered"] = "fixed",
    optional_frames: Collection[str] = (),
) -> Manifest:
    """A complete, validated manifest for a new scan (sensor bits from the frames' metadata)."""
    return Manifest(
        scan_id=scan_id or uuid.uuid4().hex,
        created_utc=utc_now(),
        simulated=simulated,
        painting=painting,
        rig=RigRef(preset=rig_preset, geometry=rig_geometry),
        calibration=calibration,
        grid=grid_model(grid),
        capture=Capture(
            patterns=patterns,
            polarizer_deg=tuple(float(a) for a in polarizer_deg),
            led_level=led_level,
            exposures_s=dict(exposures_s),
            sensor_bits=frames[0][0].bits if frames else 0,
            frames=planned_frames(frames, optional_frames),
            fringe_exposure=fringe_exposure,
        ),
        software=software or software_versions(),
    )
