"""Scan plans as plain data: the tile grid, each tile's steps, and the estimates.

Nothing here touches hardware, so ``paintscan plan`` can print and draw a plan
before anything moves, and tests can inspect exactly what a scan will do.
"""

from edge.plan.estimate import Estimate, estimate_scan
from edge.plan.scan_plan import ScanPlan, make_plan
from edge.plan.tile_program import (
    Expose,
    GlossSequence,
    Meter,
    Move,
    ProjectorPower,
    Step,
    tile_steps,
)

__all__ = [
    "Estimate",
    "Expose",
    "GlossSequence",
    "Meter",
    "Move",
    "ProjectorPower",
    "ScanPlan",
    "Step",
    "estimate_scan",
    "make_plan",
    "tile_steps",
]
