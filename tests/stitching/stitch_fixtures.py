"""Helpers of the stitching tests: SIMULATED tiles cut from a known truth at known positions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from processing.stitching.canvas import MemoryCanvas
from processing.stitching.params import StitchParams
from processing.stitching.plan import StitchPlan
from processing.stitching.stitch import stitch_in_memory
from processing.synthetic.paintings import make_painting
from processing.synthetic_tiles import SyntheticScan, painting_shape_for
from processing.virtual_rig.painting import PaintingTruth

PIXEL_MM = 0.1
TILE_PX = (256, 384)
OVERLAP = 0.3
MARGIN = 11  # ceil(stage error) + 8, as cut_tiles needs
PARAMS = StitchParams(max_shift_mm=0.8)


def truth_for(rows: int, cols: int, *, kind: str = "sunflowers", seed: int = 3) -> PaintingTruth:
    """A synthetic painting just big enough for a rows x cols grid."""
    h, w = painting_shape_for(rows, cols, TILE_PX, OVERLAP, MARGIN)
    return make_painting(kind, size_mm=(w * PIXEL_MM, h * PIXEL_MM), pixel_mm=PIXEL_MM, seed=seed)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Stitched:
    """A synthetic scan, its truth and the in-memory stitch of it."""

    truth: PaintingTruth
    scan: SyntheticScan
    canvas: MemoryCanvas
    plan: StitchPlan

    def solved(self) -> dict[str, tuple[float, float]]:
        """Solved canvas position of each tile."""
        return {t.tile_id: t.position_px for t in self.plan.report.tiles}

    def canvas_to_truth_offset(self) -> tuple[float, float]:
        """(row, col) to add to a canvas pixel to get the truth pixel (mean over tiles)."""
        s = self.solved()
        good = [t for t in s if t in self.scan.true_px and t not in self.scan.replaced]
        d = np.array([np.subtract(self.scan.true_px[t], s[t]) for t in good])
        return float(d[:, 0].mean()), float(d[:, 1].mean())


def run_stitch(scan: SyntheticScan, truth: PaintingTruth) -> Stitched:
    """Stitch ``scan`` in memory with the test parameters."""
    canvas, plan = stitch_in_memory(scan.tiles, missing=scan.missing, params=PARAMS)
    return Stitched(truth=truth, scan=scan, canvas=canvas, plan=plan)
