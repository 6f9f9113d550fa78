"""The scan plan: tile grid, tile routine, frame shapes and estimates, from the config."""

from __future__ import annotations

import math
from dataclasses import dataclass

from edge.config import PRESET_SCALES, CaptureSection, ScanConfig
from edge.plan.estimate import Estimate, estimate_scan
from edge.plan.tile_program import Step, tile_steps
from processing.archive.errors import TilingError
from processing.archive.tiling import PlannedTile, TileGrid, plan_tile_grid
from processing.exposure import ExposurePolicy
from processing.meter_mask import NoPaintingInViewError, PaintingRect, check_views_hold_painting
from processing.virtual_rig.rig import Preset, Rig, nominal_rig
from processing.virtual_rig.routine import Exposures, FrameSpec, PatternSet, tile_routine


class PlanError(Exception):
    """The config describes a scan that cannot be planned (e.g. a tile outside the frame)."""


@dataclass(frozen=True)
class ScanPlan:
    """Everything the runner will do, known before anything moves.

    ``shapes`` maps each frame name to its array shape (rows, cols) or (rows, cols, 3).
    ``routine`` holds every frame a tile may take (with metering: the bracket sets
    too, at the nominal exposure; the ``Meter`` step decides each tile's). ``policy``
    is the metering policy, None for ``capture.fringe_exposure = "fixed"``.
    """

    config: ScanConfig
    preset: Preset
    rig: Rig
    grid: TileGrid
    routine: tuple[FrameSpec, ...]
    patterns: PatternSet
    shapes: dict[str, tuple[int, ...]]
    estimate: Estimate
    policy: ExposurePolicy | None = None

    def steps(self, tile: PlannedTile) -> tuple[Step, ...]:
        """The steps of ``tile``."""
        return tile_steps(
            self.routine,
            x_um=round(tile.x_mm * 1000),
            y_um=round(tile.y_mm * 1000),
            led_level=self.config.capture.led_level,
            exposure=self.config.capture.fringe_exposure,
        )


#: Pixels the meter samples per colour frame, at least: every k-th row and column with
#: k = floor(sqrt(pixels / this)); a full D800E frame is metered on every 8th (571 k
#: pixels: 58 ms of CPU for both frames, against 213 ms on every 4th; same base to 1e-3).
METER_SAMPLES = 1 << 19


def exposure_policy(c: CaptureSection, frame_shape: tuple[int, ...]) -> ExposurePolicy | None:
    """The metering policy of ``capture`` for colour frames of ``frame_shape`` (None when
    the fringe exposure is fixed)."""
    if not c.metered:
        return None
    pixels = frame_shape[0] * frame_shape[1]
    return ExposurePolicy(
        target_fraction=c.target_fraction,
        percentile=c.percentile,
        max_gain=c.max_gain,
        min_gain=c.min_gain,
        bracket_ratio=c.bracket_ratio,
        bracket_dark_fraction=c.bracket_dark_fraction,
        sample_step=max(1, math.isqrt(pixels // METER_SAMPLES)),
        painting_margin_mm=c.meter_margin_mm if c.meter_painting_only else None,
    )


def painting_rect(cfg: ScanConfig) -> PaintingRect:
    """The ``[painting]`` rectangle on the painting plane, gantry mm."""
    p = cfg.painting
    return PaintingRect(p.origin_x_mm, p.origin_y_mm, p.width_mm, p.height_mm)


def frame_shape(spec: FrameSpec, rig: Rig) -> tuple[int, ...]:
    """(H, W) for fringe frames and 3D-camera darks, (H, W, 3) otherwise (docs/scan-archive.md)."""
    cam = rig.camera(spec.camera)
    mono = spec.kind == "fringe" or (spec.kind == "dark" and spec.camera != "gloss")
    return (cam.height, cam.width) if mono else (cam.height, cam.width, 3)


def make_plan(cfg: ScanConfig) -> ScanPlan:
    """Plan the scan described by ``cfg``.

    Raises
    ------
    PlanError
        A tile would leave the gantry's frame, or the grid cannot be made.
    """
    p = cfg.painting
    try:
        grid = plan_tile_grid(
            x0_mm=p.origin_x_mm,
            y0_mm=p.origin_y_mm,
            width_mm=p.width_mm,
            height_mm=p.height_mm,
            tile_width_mm=cfg.rig.tile_width_mm,
            tile_height_mm=cfg.rig.tile_height_mm,
            overlap=cfg.overlap,
        )
    except TilingError as exc:
        raise PlanError(str(exc)) from None
    for t in grid.tiles:
        if not (0 <= t.x_mm <= cfg.rig.frame_width_mm and 0 <= t.y_mm <= cfg.rig.frame_height_mm):
            raise PlanError(
                f"tile {t.tile_id} centre ({t.x_mm:.1f}, {t.y_mm:.1f}) mm is outside the "
                f"{cfg.rig.frame_width_mm} x {cfg.rig.frame_height_mm} mm frame"
            )
    c = cfg.capture
    patterns = PatternSet.paper() if c.patterns == "paper" else PatternSet.multi_frequency()
    routine = tile_routine(
        patterns,
        polarizer_angles=c.polarizer_deg,
        exposures=Exposures(
            fringe_s=c.fringe_s, color_s=c.color_s, gloss_s=c.gloss_s, fringe_brackets=c.brackets
        ),
    )
    # Frame metadata records the LED level the firmware is given (0..1 of full).
    routine = tuple(_with_led(s, c.led_level / 255.0) if s.kind == "gloss" else s for s in routine)
    preset = Preset(cfg.rig.preset, PRESET_SCALES[cfg.rig.preset])
    rig = nominal_rig(preset)
    shapes = {s.name: frame_shape(s, rig) for s in routine}
    est = estimate_scan(cfg, grid, routine, shapes)
    policy = exposure_policy(c, shapes[next(s.name for s in routine if s.kind == "color")])
    if policy is not None and policy.painting_margin_mm is not None:
        try:  # every tile must meter some painting (docs/edge.md)
            check_views_hold_painting(
                rig,
                ((t.tile_id, (t.x_mm, t.y_mm)) for t in grid.tiles),
                painting_rect(cfg),
                margin_mm=policy.painting_margin_mm,
            )
        except NoPaintingInViewError as exc:
            raise PlanError(f"capture.meter_margin_mm: {exc}") from None
    return ScanPlan(cfg, preset, rig, grid, routine, patterns, shapes, est, policy)


def _with_led(spec: FrameSpec, level: float) -> FrameSpec:
    from dataclasses import replace

    return replace(spec, led_level=level)
