"""Fixtures of the stitching tests (helpers live in stitch_fixtures.py)."""

from __future__ import annotations

import pytest
from stitch_fixtures import OVERLAP, TILE_PX, Stitched, run_stitch, truth_for

from processing.synthetic_tiles import cut_tiles
from processing.virtual_rig.painting import PaintingTruth


@pytest.fixture(scope="session")
def truth_3x3() -> PaintingTruth:
    """Sunflowers-like truth for a 3 x 3 grid."""
    return truth_for(3, 3)


@pytest.fixture(scope="session")
def clean_3x3(truth_3x3: PaintingTruth) -> Stitched:
    """3 x 3 tiles with sub-pixel stage errors, gains, height offsets/tilts and noise."""
    scan = cut_tiles(truth_3x3, rows=3, cols=3, tile_px=TILE_PX, overlap=OVERLAP, seed=1)
    return run_stitch(scan, truth_3x3)


@pytest.fixture(scope="session")
def faulty_3x3(truth_3x3: PaintingTruth) -> Stitched:
    """3 x 3 tiles where r01_c02's content was replaced and r02_c00 is missing."""
    scan = cut_tiles(
        truth_3x3,
        rows=3,
        cols=3,
        tile_px=TILE_PX,
        overlap=OVERLAP,
        seed=2,
        replaced=("r01_c02",),
        missing=("r02_c00",),
    )
    return run_stitch(scan, truth_3x3)
