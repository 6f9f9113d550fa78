"""Duration and disk estimates of a scan, from the rig's motion limits and the routine.

The model: trapezoidal coordinated moves at ``vmax``/``accel`` plus the settle
time; per exposure the projector latency, the exposure, and the camera's readout
before it can expose again; per gloss angle a polarizer turn at the firmware's
speed; one tile's downloads overlap the next tile (the slowest camera's downloads
bound the cycle from below), except the last tile's.
Disk: each frame is an uncompressed 16-bit TIFF (pixels plus a small header).

With metered fringe exposure the estimate is the worst case and says so: every
tile at ``fringe_s × max_gain`` and bracketed (``bracket_ratio`` × longer); the
fringes wait for the colour frames' readout and download (the gloss sequence
runs meanwhile); the projector is lit for the colour and fringe exposures only.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from edge.config import ScanConfig
from edge.plan.tile_program import bracket_of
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
    """Estimated tile cycle, total duration (s), archive size (bytes) and light-on time (s).

    ``worst_case`` names the assumption of a metered scan (None for fixed exposures);
    ``light_before_meter_s`` is the light-on time of a metered tile up to its ``Meter``
    step (colour frames and gloss sequence; all of ``light_on_s`` when fixed).
    """

    tile_s: float
    move_s: float
    total_s: float
    tile_bytes: int
    total_bytes: int
    light_on_s: dict[str, float]
    worst_case: str | None = None
    light_before_meter_s: dict[str, float] | None = None

    def describe(self) -> str:
        """One line for people."""
        text = (
            f"{self.total_s / 3600:.2f} h ({self.tile_s:.1f} s per tile), "
            f"{self.total_bytes / 1e9:.2f} GB ({self.tile_bytes / 1e6:.1f} MB per tile)"
        )
        return text if self.worst_case is None else f"{text}; worst case: {self.worst_case}"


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


def stereo_light_s(cfg: ScanConfig, exposures_s: Sequence[float]) -> float:
    """Projector-on time of stereo exposures of these lengths, s (the model above)."""
    per_expose = cfg.projector.latency_ms / 1000.0 + cfg.cameras.readout_ms / 1000.0 + REQUEST_S
    return sum(per_expose + e for e in exposures_s)


def worst_case_routine(
    routine: Sequence[FrameSpec], fringe_s: float, max_gain: float
) -> list[FrameSpec]:
    """``routine`` with every fringe frame at the longest exposure metering may give it."""
    return [
        replace(f, exposure_s=fringe_s * max_gain * (bracket_of(f) or 1.0))
        if f.kind == "fringe"
        else f
        for f in routine
    ]


def estimate_scan(
    cfg: ScanConfig,
    grid: TileGrid,
    routine: Sequence[FrameSpec],
    shapes: dict[str, tuple[int, ...]],
) -> Estimate:
    """Estimate the scan of ``grid`` with ``routine`` (the worst case when metered)."""
    r, cam, proj, c = cfg.rig, cfg.cameras, cfg.projector, cfg.capture
    worst = None
    if c.metered:
        routine = worst_case_routine(routine, c.fringe_s, c.max_gain)
        brackets = f", bracketed x{c.bracket_ratio:g}" if c.brackets else ""
        worst = f"every tile at fringe_s x max_gain = {c.fringe_s * c.max_gain:g} s{brackets}"
    readout = cam.readout_ms / 1000.0
    rate = cam.download_mb_s * 1e6
    stereo = [f for f in routine if f.camera != "gloss"]
    gloss = [f for f in routine if f.camera == "gloss"]
    per_expose = proj.latency_ms / 1000.0 + readout + REQUEST_S
    n_stereo_exposures = math.ceil(len(stereo) / 2)
    exposed_s = sum(f.exposure_s for f in stereo) / 2.0
    capture = n_stereo_exposures * per_expose + exposed_s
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
    download_s = max(per_camera.values()) / rate
    lit_gloss = gloss_s
    gap = 0.0
    if c.metered:
        # The fringes wait for the colour frames (readout, then the USB transfer), while
        # the gloss sequence runs; then the camera's USB idles until the first fringe's.
        colour = [f for f in stereo if f.kind == "color"]
        wait = readout + max(frame_bytes(shapes[f.name]) for f in colour) / rate
        lit_gloss = max(gloss_s, wait) + 2 * REQUEST_S
        gap = per_expose + max(f.exposure_s for f in stereo if f.kind == "fringe")
    tile_s = max(move_mean + capture + lit_gloss + 3 * REQUEST_S, download_s + gap)
    download_last = per_tile / rate
    total_s = tile_s * len(tiles) + download_last
    proj_on = capture
    led_on = sum(f.exposure_s for f in gloss)
    colour_on = stereo_light_s(cfg, [f.exposure_s for f in stereo if f.kind == "color"][::2])
    before = {"PROJ": colour_on, "LED": led_on} if c.metered else {"PROJ": proj_on, "LED": led_on}
    return Estimate(
        tile_s=tile_s,
        move_s=move_mean,
        total_s=total_s,
        tile_bytes=per_tile,
        total_bytes=per_tile * len(tiles) + 1024 * 1024,
        light_on_s={"PROJ": proj_on, "LED": led_on},
        worst_case=worst,
        light_before_meter_s=before,
    )
