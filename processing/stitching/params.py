"""Stitch settings, typed; unknown keys are refused."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class StitchParams(BaseModel):
    """Settings of one stitch.

    Attributes
    ----------
    max_shift_mm
        Search radius around the stage-prior offset, mm.
    max_window_px
        Largest side of the overlap window that is correlated, px.
    coarse_px
        The window is decimated (block mean) to at most this side for the coarse
        correlation, px.
    patch_px
        Side of the full-resolution patches that refine the coarse offset, px.
    patches
        How many (most textured) patches refine it; their median shift is kept.
    upsample
        Sub-pixel factor of the upsampled correlation.
    refine
        Run the Lucas-Kanade step after the correlation.
    huber_px
        Huber scale of the global solve, px.
    null_sigmas
        A pair is a match only if its score exceeds the false-match scores' mean by
        this many standard deviations (and 1.5 x their maximum).
    sigma_px
        Gaussian sigma splitting the low and high bands in blending, px.
    block_px
        Block side of the height-harmonisation samples, px.
    window_px
        Side of the output windows (and zarr chunks), px; a multiple of 256.
    pairs_per_tile
        Each tile is registered with (at least) its this-many most-overlapping
        neighbours; a pair is kept if it is among the best of either tile. With
        the usual 30 % overlap this is every neighbour, diagonals included.
    null_samples
        Most correlations of non-overlapping windows run for the false-match model.
    blend_band_mm
        Width of the band around each seam over which the low-band weights ramp,
        mm (at least two low-band halos and at most the overlap, in px; see
        docs/stitching.md). Outside it a pixel's low band is its owner's alone.
    blend_tiles
        A pixel where no tile of the band is valid hands over to at most this many
        other tiles (by ownership priority).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    max_shift_mm: float = Field(default=1.0, gt=0)
    max_window_px: int = Field(default=1024, ge=64)
    coarse_px: int = Field(default=512, ge=64)
    patch_px: int = Field(default=256, ge=32)
    patches: int = Field(default=3, ge=1)
    upsample: int = Field(default=16, ge=1)
    refine: bool = True
    huber_px: float = Field(default=0.5, gt=0)
    null_sigmas: float = Field(default=6.0, gt=0)
    sigma_px: float = Field(default=4.0, gt=0)
    block_px: int = Field(default=32, ge=4)
    window_px: int = Field(default=1024, ge=256, multiple_of=256)
    pairs_per_tile: int = Field(default=8, ge=1)
    null_samples: int = Field(default=64, ge=4)
    blend_band_mm: float = Field(default=2.0, gt=0)
    blend_tiles: int = Field(default=4, ge=1)
