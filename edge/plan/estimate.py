"""Duration and disk estimates of a scan, from the rig's motion limits and the routine.

The model: trapezoidal coordinated moves at ``vmax``/``accel`` plus the settle
time; per exposure the projector latency, the exposure, and the camera's readout
before it can expose again; per gloss angle a polarizer turn at the firmware's
speed; one tile's downloads overlap the next tile (the slowest camera's downloads
bound the cycle from below), except the last tile's.
Disk: each frame is an uncompressed 16-bit TIFF (pixels plus a small header).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

from edge.config import ScanConfig
from processing.archive.tiling import TileGrid
from processing.virtual_rig.routine import FrameSpec

#: TIFF header, tags and ImageDescription JSON of one frame, bytes (measured: ~1.2 kB).
TIFF_OVERHEAD_BYTES = 4096
#: tile.json, logs and journal per tile, bytes.
RECORD_BYTES_PER_TILE = 64 * 1024
#: Host-side time per device request (serial round trip at 250000 baud), s.
REQUEST_S = 0.01


@dataclass(frozen=True)
class Estimate:
    """Estimated tile cycle, total duration (s) and archive size (bytes)."""

    tile_s: float
    move_s: float
    total_s: float
    tile_bytes: int
    total_bytes: int
    light_on_s: dict[str, float]

    def describe(self) -> str:
        """One line for people."""
        return (
            f"{self.total_s / 3600:.2f} h ({self.tile_s:.1f} s per tile), "
            f"{self.total_bytes / 1e9:.2f} GB ({self.tile_bytes / 1e6:.1f} MB per tile)"
        )


def move_time_s(distance_mm: float, vmax_mm_s: float, accel_mm_s2: float) -> float:
    """Time of a trapezoidal (or triangular) move of ``distance_mm``."""
    if distance_mm <= 0:
        return 0.0
    if distance_mm >= vmax_mm_s**2 / accel_mm_s2:
        return distance_mm / vmax_mm_s + vmax_mm_s / accel_mm_s2
    return 2.0 * math.sqrt(distance_mm / accel_mm_s2)


def frame_bytes(shape: tuple[int, ...]) -> int:
    """Bytes of one uint16 frame file."""
    return math.prod(shape) * 2 + TIFF_OVERHEAD_BYTES


def estimate_scan(
    cfg: ScanConfig,
    grid: TileGrid,
    routine: Sequence[FrameSpec],
    shapes: dict[str, tuple[int, ...]],
) -> Estimate:
    """Estimate the scan of ``grid`` with ``routine``."""
    r, cam, proj = cfg.rig, cfg.cameras, cfg.projector
    readout = cam.readout_ms / 1000.0
    stereo = [f for f in routine if f.camera != "gloss"]
    gloss = [f for f in routine if f.camera == "gloss"]
    n_stereo_exposures = math.ceil(len(stereo) / 2)
    fringe_s = sum(f.exposure_s for f in stereo) / 2.0
    capture = n_stereo_exposures * (proj.latency_ms / 1000.0 + readout + REQUEST_S) + fringe_s
    angles = [f.polarizer_deg or 0.0 for f in gloss]
    turn = sum(abs(b - a) for a, b in zip([0.0, *angles], angles, strict=False))
    gloss_s = sum(f.exposure_s + readout for f in gloss) + turn / r.polarizer_deg_s
    tiles = grid.tiles
    dists = [math.hypot(b.x_mm - a.x_mm, b.y_mm - a.y_mm) for a, b in itertools.pairwise(tiles)]
    moves = [move_time_s(d, r.vmax_mm_s, r.accel_mm_s2) + r.settle_ms / 1000.0 for d in dists]
    move_mean = sum(moves) / len(moves) if moves else r.settle_ms / 1000.0
    per_tile = sum(frame_bytes(shapes[f.name]) for f in routine) + RECORD_BYTES_PER_TILE
    # Each camera downloads its frames one after another, overlapping the next tile.
    per_camera = {
        cam_name: sum(frame_bytes(shapes[f.name]) for f in routine if f.camera == cam_name)
        for cam_name in {f.camera for f in routine}
    }
    download_s = max(per_camera.values()) / (cam.download_mb_s * 1e6)
    tile_s = max(move_mean + capture + gloss_s + 3 * REQUEST_S, download_s)
    download_last = per_tile / (cam.download_mb_s * 1e6)
    total_s = tile_s * len(tiles) + download_last
    proj_on = capture
    led_on = sum(f.exposure_s for f in gloss)
    return Estimate(
        tile_s=tile_s,
        move_s=move_mean,
        total_s=total_s,
        tile_bytes=per_tile,
        total_bytes=per_tile * len(tiles) + 1024 * 1024,
        light_on_s={"PROJ": proj_on, "LED": led_on},
    )
