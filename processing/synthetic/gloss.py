"""Spatially-varying gloss: gradual varnish changes, abrupt matte passages and glossy strokes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from processing.synthetic.fields import F64, Grid, smooth_field

Mask = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class GlossParams:
    """Gloss of the varnish layer and the passages that break it.

    ``specular`` is the specular magnitude rho_s in [0, 1]; ``roughness`` the GGX alpha.
    The varnish thickness ``v`` in [0, 1] (a linear gradient across the painting plus
    slow noise) maps linearly to rho_s and alpha between the thin and thick values.
    """

    gradient: float = 0.5
    variation: float = 0.15
    variation_scale_mm: float = 80.0
    thin_specular: float = 0.35
    thick_specular: float = 0.85
    thin_roughness: float = 0.15
    thick_roughness: float = 0.04
    matte_per_100cm2: float = 1.5
    matte_size_mm: tuple[float, float] = (10.0, 45.0)
    matte_specular: float = 0.06
    matte_roughness: float = 0.4
    glossy_stroke_fraction: float = 0.2
    glossy_specular: float = 0.95
    glossy_roughness: float = 0.025


@dataclass(frozen=True)
class Gloss:
    """Gloss maps (H, W) and the parts they were built from."""

    specular: F64
    roughness: F64
    varnish: F64
    matte: Mask
    glossy_strokes: Mask


def _polygon_mask(grid: Grid, cx: float, cy: float, radii: F64, phase: float) -> Mask:
    """Pixels inside a star-shaped polygon with straight edges (vertices at ``radii``)."""
    n = radii.size
    angles = phase + 2 * np.pi * np.arange(n) / n
    vx = cx + radii * np.cos(angles)
    vy = cy + radii * np.sin(angles)
    p = grid.pixel_mm
    r_max = float(radii.max())
    c0, c1 = max(0, int((cx - r_max) / p)), min(grid.cols, int((cx + r_max) / p) + 2)
    r0, r1 = max(0, int((cy - r_max) / p)), min(grid.rows, int((cy + r_max) / p) + 2)
    mask = np.zeros((grid.rows, grid.cols), dtype=bool)
    if c1 <= c0 or r1 <= r0:
        return mask
    x = (np.arange(c0, c1) + 0.5) * p
    y = (np.arange(r0, r1) + 0.5) * p
    xx, yy = np.meshgrid(x, y)
    inside = np.zeros(xx.shape, dtype=bool)
    # Even-odd rule, one edge at a time.
    for k in range(n):
        x0, y0, x1, y1 = vx[k], vy[k], vx[(k + 1) % n], vy[(k + 1) % n]
        crosses = (y0 > yy) != (y1 > yy)
        with np.errstate(divide="ignore", invalid="ignore"):
            xi = x0 + (yy - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (xx < xi)
    mask[r0:r1, c0:c1] = inside
    return mask


def generate_gloss(
    grid: Grid,
    *,
    params: GlossParams,
    seed: int,
    stroke_id: npt.NDArray[np.int32] | None = None,
    n_strokes: int = 0,
) -> Gloss:
    """Specular magnitude and roughness maps for a painting.

    Parameters
    ----------
    grid : Grid
        The painting's sampling grid.
    params : GlossParams
        Levels and sizes (mm).
    seed : int
        Same seed, same gloss at any pixel size.
    stroke_id : (H, W) int32, optional
        Topmost stroke per pixel from the relief; a random ``glossy_stroke_fraction``
        of strokes gets medium-rich, high-gloss paint with sharp edges.
    n_strokes : int
        Number of stroke ids in ``stroke_id``.

    Returns
    -------
    Gloss
        ``specular`` in [0, 1], ``roughness`` in (0, 1], both (H, W) float64.
    """
    rng_v, rng_m, rng_s = (np.random.default_rng([seed, 100 + k]) for k in range(3))
    angle = float(rng_v.uniform(0, 2 * np.pi))
    xs = grid.x_mm()[None, :] / grid.width_mm - 0.5
    ys = grid.y_mm()[:, None] / grid.height_mm - 0.5
    ramp = xs * np.cos(angle) + ys * np.sin(angle)
    noise = smooth_field(grid, scale_mm=params.variation_scale_mm, rng=rng_v)
    varnish = np.clip(0.5 + params.gradient * ramp + params.variation * noise, 0.0, 1.0)
    specular = params.thin_specular + (params.thick_specular - params.thin_specular) * varnish
    roughness = params.thin_roughness + (params.thick_roughness - params.thin_roughness) * varnish

    matte = np.zeros((grid.rows, grid.cols), dtype=bool)
    n_matte = round(params.matte_per_100cm2 * grid.width_mm * grid.height_mm / 10000.0)
    for _ in range(max(n_matte, 1 if params.matte_per_100cm2 > 0 else 0)):
        size = float(rng_m.uniform(*params.matte_size_mm))
        n_vert = int(rng_m.integers(4, 9))
        radii = 0.5 * size * rng_m.uniform(0.6, 1.0, n_vert)
        cx = float(rng_m.uniform(0, grid.width_mm))
        cy = float(rng_m.uniform(0, grid.height_mm))
        matte |= _polygon_mask(grid, cx, cy, radii, float(rng_m.uniform(0, 2 * np.pi)))
    specular = np.where(matte, params.matte_specular, specular)
    roughness = np.where(matte, params.matte_roughness, roughness)

    glossy = np.zeros((grid.rows, grid.cols), dtype=bool)
    if stroke_id is not None and n_strokes > 0:
        chosen = rng_s.random(n_strokes + 1) < params.glossy_stroke_fraction
        chosen[0] = False
        glossy = chosen[stroke_id]
        specular = np.where(glossy, params.glossy_specular, specular)
        roughness = np.where(glossy, params.glossy_roughness, roughness)
    return Gloss(
        specular=np.clip(specular, 0.0, 1.0),
        roughness=np.clip(roughness, 1e-3, 1.0),
        varnish=varnish,
        matte=matte,
        glossy_strokes=glossy,
    )


def uniform_gloss(grid: Grid, *, specular: float = 0.6, roughness: float = 0.05) -> Gloss:
    """The same gloss everywhere (for gloss-correction tests)."""
    ones = np.ones((grid.rows, grid.cols))
    none = np.zeros((grid.rows, grid.cols), dtype=bool)
    return Gloss(
        specular=ones * specular,
        roughness=ones * roughness,
        varnish=ones,
        matte=none,
        glossy_strokes=none.copy(),
    )
