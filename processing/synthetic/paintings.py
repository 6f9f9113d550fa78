"""Ready-made synthetic paintings: relief, gloss and albedo put together as a PaintingTruth."""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np

from processing.synthetic.albedo import albedo_from_photo
from processing.synthetic.fields import Grid
from processing.synthetic.gloss import GlossParams, generate_gloss, uniform_gloss
from processing.synthetic.relief import ReliefParams, flat_relief, generate_relief
from processing.virtual_rig.painting import PaintingTruth

PaintingKind = Literal["sunflowers", "astronaut", "flat"]
PAINTING_KINDS: tuple[str, ...] = get_args(PaintingKind)

FULL_PIXEL_MM = 0.025


def make_painting(
    kind: PaintingKind,
    *,
    size_mm: tuple[float, float],
    pixel_mm: float = FULL_PIXEL_MM,
    seed: int = 0,
) -> PaintingTruth:
    """A synthetic painting of ``size_mm`` = (width, height) sampled at ``pixel_mm``.

    - ``sunflowers``: dense impasto up to 1.1 mm with flower heads (like the paper's
      Sunflowers), varnish gradient, matte passages and glossy strokes, albedo
      from scikit-image's ``coffee`` photograph;
    - ``astronaut``: moderate relief (<= 0.6 mm), the same kind of gloss, albedo
      from ``astronaut``;
    - ``flat``: a flat surface of uniform gloss (rho_s 0.6, alpha 0.05) with the
      ``chelsea`` photograph as albedo, for gloss-correction tests.

    The origin is (0, 0); use ``PaintingTruth.moved_to`` to hang it on the frame.
    """
    width_mm, height_mm = size_mm
    if width_mm <= 0 or height_mm <= 0:
        raise ValueError(f"painting size must be positive, got {size_mm}")
    grid = Grid.for_size(width_mm, height_mm, pixel_mm)
    if kind == "flat":
        relief = flat_relief(width_mm, height_mm, pixel_mm=pixel_mm)
        gloss = uniform_gloss(grid)
        albedo = albedo_from_photo("chelsea", grid)
    elif kind in ("sunflowers", "astronaut"):
        params = ReliefParams.sunflowers() if kind == "sunflowers" else ReliefParams.moderate()
        relief = generate_relief(width_mm, height_mm, pixel_mm=pixel_mm, params=params, seed=seed)
        gloss = generate_gloss(
            grid,
            params=GlossParams(),
            seed=seed,
            stroke_id=relief.stroke_id,
            n_strokes=relief.n_strokes,
        )
        albedo = albedo_from_photo("coffee" if kind == "sunflowers" else "astronaut", grid)
    else:
        raise ValueError(f"unknown painting {kind!r}; choose one of {', '.join(PAINTING_KINDS)}")
    return PaintingTruth(
        albedo=albedo.astype(np.float32),
        height_um=relief.height_um.astype(np.float32),
        specular=gloss.specular.astype(np.float32),
        roughness=gloss.roughness.astype(np.float32),
        pixel_mm=pixel_mm,
        name=kind,
    )
