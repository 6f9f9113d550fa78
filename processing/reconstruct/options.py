"""Settings of tile reconstruction, checked at start-up (unknown keys are refused)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from processing.reconstruct.height import QUALITY_SIGMA_UM
from processing.reconstruct.masks import CUT_LOBE_RADIUS_MM, CUT_LOBE_RATIO


class ProcessOptions(BaseModel):
    """Settings of tile reconstruction (unknown keys are refused)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    unwrap: Literal["auto", "temporal", "spatial"] = "auto"
    gloss_correction: Literal["none", "paper", "full"] = "full"
    infill: Literal["local_max", "poisson"] = "local_max"
    infill_radius_full_px: float = Field(
        default=40.0, gt=0, description="the paper's 40 px at 25 µm"
    )
    normal_threshold_deg: float = Field(default=10.0, gt=0, lt=90)
    normal_smoothing_mm: float = Field(
        default=0.25, ge=0, description="σ of the height smoothing, mm"
    )
    phase_smoothing_full_px: float = Field(
        default=1.5,
        ge=0,
        description="σ of phase smoothing at full resolution (scaled by the preset)",
    )
    shadow_smoothing_mm: float = Field(
        default=0.1,
        ge=0,
        description="σ of the height smoothing before the horizon (shadow) test and the "
        "gloss camera's sampling points, mm",
    )
    height_denoise_above_um: float | None = Field(
        default=QUALITY_SIGMA_UM,
        ge=0,
        description="edge-preserving 3 × 3 denoise of the height map's pixels with σ above "
        "this, µm (None: off; docs/reconstruction.md)",
    )
    roughness_alpha: float = Field(default=0.05, gt=0, le=1, description="nominal GGX α of varnish")
    cut_lobe_ratio: float = Field(
        default=CUT_LOBE_RATIO,
        ge=0,
        lt=1,
        description="gloss below this share of its local maximum is a mirror lobe cut by a "
        "normal the heights do not resolve: not measured (0: off)",
    )
    cut_lobe_radius_mm: float = Field(
        default=CUT_LOBE_RADIUS_MM, gt=0, description="reach of that local maximum, mm"
    )
    gloss_denoise_mm: float | None = Field(
        default=0.25,
        gt=0,
        description="σ of the edge-preserving, uncertainty-weighted (Lee) denoise of the "
        "corrected gloss, mm: the correction normals' resolution (gloss_denoise.py; None: off)",
    )
    photometric_normals: bool = Field(
        default=True,
        description="fine x-slopes of the gloss correction's normals from the shading ratio "
        "of the 90° gloss frame and the left colour frame (photometric_normals.py); "
        "False: the height map's slopes only",
    )
    threads: int = Field(
        default=2, ge=1, le=64, description="threads per tile (row strips; same results)"
    )
    write_exr: bool = True
