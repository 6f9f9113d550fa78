"""What a stitch reports: every pair with its residual, every dropped pair and why, holes."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

PairStatus = Literal["kept", "dropped_score", "dropped_residual"]


@dataclass(frozen=True)
class PairReport:
    """One overlapping pair.

    ``offset_px`` is the measured p_j - p_i (rows, cols); ``residual_px`` its
    disagreement with the solved positions; ``seam_step_um`` the RMS height
    difference left in the overlap after harmonisation; ``seam_gain_mismatch``
    the relative color-mean difference left.
    """

    tile_i: str
    tile_j: str
    expected_px: tuple[float, float]
    offset_px: tuple[float, float]
    score: float
    residual_px: float
    status: PairStatus
    seam_step_um: float | None = None
    seam_gain_mismatch: float | None = None


@dataclass(frozen=True)
class FalseMatchModel:
    """Scores and shifts of correlations between windows that do not overlap."""

    n: int
    score_mean: float
    score_std: float
    score_max: float
    shift_p05_px: float
    score_threshold: float
    residual_threshold_px: float


@dataclass(frozen=True)
class TileReport:
    """One present tile: solved position, its shift from the stage prior, corrections."""

    tile_id: str
    position_px: tuple[float, float]
    shift_from_stage_px: tuple[float, float]
    gain_rgb: tuple[float, float, float]
    gain_gloss: float
    height_plane: tuple[float, float, float]
    constrained: bool


@dataclass(frozen=True)
class StitchReport:
    """The whole report; ``to_json`` gives a JSON-ready dict."""

    canvas_shape: tuple[int, int]
    canvas_origin_mm: tuple[float, float]
    pixel_mm: float
    tiles: list[TileReport]
    pairs: list[PairReport]
    false_match: FalseMatchModel
    missing_tiles: list[str]
    unconstrained_tiles: list[str]
    coverage_fraction: float | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def dropped(self) -> list[PairReport]:
        """Pairs left out of the solve."""
        return [p for p in self.pairs if p.status != "kept"]

    def to_json(self) -> dict[str, Any]:
        """A JSON-serialisable dict of the report."""
        return asdict(self)
