"""Helpers: a small real archive on disk: 2 x 2 tiles of four small frames each (real TIFF files).

The frames hold seeded random codes of the 1/16 rig's sensor (16-bit), not renders: these
tests are about the archive format, and the simulator's end-to-end test covers rendered frames.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from processing.archive.digest import path_digest
from processing.archive.manifest_builder import build_manifest
from processing.archive.models import (
    CalibrationRef,
    FirmwareEvent,
    FrameMeta,
    Manifest,
    Painting,
    PatternSetRef,
    TileCapture,
)
from processing.archive.tiling import plan_tile_grid
from processing.archive.writer import ArchiveWriter

if TYPE_CHECKING:
    from processing.virtual_rig.rig import SensorModel

FRAME_SHAPES: dict[str, tuple[int, ...]] = {
    "left_fringe_h_p16_s0": (12, 16),
    "right_fringe_h_p16_s0": (12, 16),
    "left_color": (12, 16, 3),
    "gloss_pol0": (10, 14, 3),
}


def sensor() -> SensorModel:
    """The sensor of the fixture's rig (1/16: 16-bit quarter-DN codes, clip 65532)."""
    from processing.virtual_rig.rig import nominal_rig  # heavy: only where needed

    return nominal_rig("sixteenth").sensor


def frame_metas() -> list[FrameMeta]:
    """The four planned frames."""
    bits = sensor().bits
    fringe = {"kind": "fringe", "direction": "h", "period_px": 16.0, "step": 0, "n_steps": 6}
    return [
        FrameMeta(
            name="left_fringe_h_p16_s0",
            camera="left",
            projector_on=True,
            led_level=0.0,
            exposure_s=0.04,
            bits=bits,
            simulated=True,
            **fringe,
        ),
        FrameMeta(
            name="right_fringe_h_p16_s0",
            camera="right",
            projector_on=True,
            led_level=0.0,
            exposure_s=0.04,
            bits=bits,
            simulated=True,
            **fringe,
        ),
        FrameMeta(
            name="left_color",
            camera="left",
            kind="color",
            projector_on=True,
            led_level=0.0,
            exposure_s=0.04,
            bits=bits,
            simulated=True,
        ),
        FrameMeta(
            name="gloss_pol0",
            camera="gloss",
            kind="gloss",
            polarizer_deg=0.0,
            projector_on=False,
            led_level=1.0,
            exposure_s=0.1,
            bits=bits,
            simulated=True,
        ),
    ]


def make_manifest(root: Path) -> Manifest:
    """A manifest for a 2 x 2 grid, with a real calibration folder at ``root/calibration``."""
    from processing.virtual_rig.rig import nominal_rig  # heavy (OpenCV): only where needed
    from processing.virtual_rig.rig_file import rig_to_dict

    cal = root / "calibration"
    cal.mkdir(parents=True)
    (cal / "spectralon_left.txt").write_text("stand-in calibration content\n")
    grid = plan_tile_grid(
        x0_mm=0.0,
        y0_mm=0.0,
        width_mm=300.0,
        height_mm=160.0,
        tile_width_mm=180.0,
        tile_height_mm=100.0,
        overlap=0.3,
    )
    return build_manifest(
        painting=Painting(
            name="test", width_mm=300.0, height_mm=160.0, origin_x_mm=0, origin_y_mm=0
        ),
        rig_geometry=rig_to_dict(nominal_rig("sixteenth")),
        rig_preset="sixteenth",
        grid=grid,
        frames=[(m, FRAME_SHAPES[m.name]) for m in frame_metas()],
        patterns=PatternSetRef(name="paper", periods_px=(16.0,), steps=(6,), directions=("h", "v")),
        polarizer_deg=(0.0, 90.0),
        led_level=1.0,
        exposures_s={"fringe": 0.04, "color": 0.04, "gloss": 0.1},
        simulated=True,
        calibration=CalibrationRef(kind="frames", path="calibration", sha256=path_digest(cal)),
    )


def tile_frames(seed: int) -> Iterator[tuple[FrameMeta, npt.NDArray[np.uint16]]]:
    """Seeded frames of the planned shapes, over the sensor's whole range."""
    rng = np.random.default_rng(seed)
    top = sensor().max_dn
    for m in frame_metas():
        yield m, rng.integers(0, top + 1, FRAME_SHAPES[m.name], dtype=np.uint16)


def capture_record(x: float, y: float) -> TileCapture:
    """A tile record with firmware events."""
    return TileCapture(
        stage_commanded_mm=(x, y),
        stage_reported_mm=(x, y),
        capture_start_utc="2026-12-14T01:00:00.000Z",
        capture_end_utc="2026-12-14T01:07:50.000Z",
        events=(
            FirmwareEvent(kind="exposure_start", t_ms=1000.0, frame="left_color"),
            FirmwareEvent(kind="led_on", t_ms=1200.0, value=1.0),
        ),
    )


def write_all_tiles(writer: ArchiveWriter) -> None:
    """Write every tile of the grid."""
    for k, t in enumerate(writer.manifest.grid.tiles):
        writer.write_tile(t.id, tile_frames(k), capture_record(t.x_mm, t.y_mm))
