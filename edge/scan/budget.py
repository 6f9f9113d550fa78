"""The light budget (``light.budget_lux_h``): checked before each tile, and again before
a metered tile's fringes, once the meter knows how long they will light the painting.

Before a tile the prediction is the light it may take up to its ``Meter`` step
(colour frames and gloss sequence; with fixed exposure, the whole tile: the
larger of the estimate and the most any attempt took), times ``BUDGET_MARGIN``.
Before the fringes it is their projector time at the metered exposures (the
estimate's per-exposure model), times the margin. A tile that would take any
area of the painting above the budget is not lit: the scan pauses.
"""

from __future__ import annotations

from edge.journal import Journal
from edge.plan.estimate import stereo_light_s
from edge.plan.scan_plan import ScanPlan
from edge.scan.dose import DoseMap, dose_from_lights
from edge.scan.errors import ScanPaused
from edge.scan.metering import TileMetering
from processing.archive.tiling import PlannedTile

#: Margin on the estimated light-on time of a tile when checking the budget.
BUDGET_MARGIN = 1.2


def dose_now(plan: ScanPlan, journal: Journal) -> DoseMap:
    """The dose of every light interval journaled so far."""
    cfg = plan.config
    return dose_from_lights(journal.lights(), cfg.painting, cfg.light)


def tile_light_s(plan: ScanPlan, journal: Journal) -> dict[str, float]:
    """Light-on time one tile may take before its metering (all of it when fixed)."""
    est = plan.estimate
    if plan.policy is not None and est.light_before_meter_s is not None:
        return dict(est.light_before_meter_s)  # the fringes are checked once metered
    most = dict(est.light_on_s)
    per: dict[tuple[str | None, str], float] = {}
    for r in journal.lights():
        if r.off_us is not None and r.tile_id is not None:
            key = (f"{r.tile_id}#{r.boot}", r.src)
            per[key] = per.get(key, 0.0) + (r.off_us - r.on_us) / 1e6
    for (_, src), seconds in per.items():
        most[src] = max(most.get(src, 0.0), seconds)
    return most


def check_before_tile(plan: ScanPlan, journal: Journal, tile: PlannedTile) -> None:
    """Pause (``ScanPaused``) if ``tile`` may take an area above the budget."""
    cfg = plan.config
    budget = cfg.light.budget_lux_h
    if budget is None:
        return
    on = {k: v * BUDGET_MARGIN for k, v in tile_light_s(plan, journal).items()}
    predicted = dose_now(plan, journal).predicted_max(
        tile.x_mm, tile.y_mm, on, cfg.capture.led_level / 255.0
    )
    if predicted > budget:
        raise ScanPaused(
            f"light budget: tile {tile.tile_id} would bring the most-exposed area to "
            f"{predicted:.3f} lux·h, above light.budget_lux_h = {budget:g}"
        )


def check_before_fringes(
    plan: ScanPlan, journal: Journal, tile: PlannedTile, metering: TileMetering
) -> None:
    """Pause (``ScanPaused``) if ``tile``'s metered fringes would take an area above it."""
    cfg = plan.config
    budget = cfg.light.budget_lux_h
    if budget is None:
        return
    fe = metering.exposure
    n = sum(1 for s in plan.routine if s.camera == "left" and s.kind == "fringe")
    n_base = n // (1 + len(cfg.capture.brackets))
    times = [fe.base_s] * n_base + [fe.base_s * m for m in fe.brackets for _ in range(n_base)]
    on = {"PROJ": stereo_light_s(cfg, times) * BUDGET_MARGIN}
    predicted = dose_now(plan, journal).predicted_max(tile.x_mm, tile.y_mm, on, 1.0)
    if predicted > budget:
        raise ScanPaused(
            f"light budget: the fringes of tile {tile.tile_id} (metered {fe.base_s:g} s"
            f"{', bracketed' if fe.brackets else ''}) would bring the most-exposed area to "
            f"{predicted:.3f} lux·h, above light.budget_lux_h = {budget:g}"
        )
