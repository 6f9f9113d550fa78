"""The painting's surface as the renderer samples it: maps, ray casting, normals, shadows.

All positions are world millimetres (see ``processing.virtual_rig``). Maps are
sampled bilinearly with ``cv2.remap``; beyond the painting the surface is
black velvet (albedo 0, no gloss) at z = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from processing.virtual_rig.errors import RenderError
from processing.virtual_rig.painting import PaintingTruth

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]

#: Horizontal travel of one march step of the ray caster, in map pixels.
MARCH_STEP_PX = 1.5
BISECTIONS = 7
#: Shadow-march steps done one by one before the doubling (see ``shadow_map``).
EXACT_SHADOW_PX = 8


@dataclass(frozen=True, eq=False)
class SurfaceMaps:
    """A crop of the painting truth around one tile, ready for sampling.

    Attributes
    ----------
    albedo : (H, W, 3) float32, linear RGB
    height_mm : (H, W) float32, mm above the canvas plane
    grad_x, grad_y : (H, W) float32, ∂h/∂x and ∂h/∂y (dimensionless)
    specular, roughness : (H, W) float32
    pixel_mm, origin_x_mm, origin_y_mm : float
        Grid pitch and world position of the top-left corner of pixel (0, 0).
    """

    albedo: F32
    height_mm: F32
    grad_x: F32
    grad_y: F32
    specular: F32
    roughness: F32
    pixel_mm: float
    origin_x_mm: float
    origin_y_mm: float

    @property
    def h_max_mm(self) -> float:
        """Highest point of the crop, mm."""
        return float(self.height_mm.max())

    def grid_coords(self, x_mm: F64, y_mm: F64) -> tuple[F32, F32]:
        """Map coordinates (col, row) for ``cv2.remap`` of world (x, y), float32."""
        col = (x_mm - self.origin_x_mm) / self.pixel_mm - 0.5
        row = (y_mm - self.origin_y_mm) / self.pixel_mm - 0.5
        return col.astype(np.float32), row.astype(np.float32)

    def sample(self, arr: F32, col: F32, row: F32, outside: float = 0.0) -> F32:
        """Bilinear sample of one map at map coordinates (2-D col/row arrays)."""
        border = (outside, outside, outside, outside)
        out = cv2.remap(
            arr, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=border
        )
        return np.asarray(out, dtype=np.float32)

    def height_at(self, x_mm: F64, y_mm: F64) -> F32:
        """Height (mm) at world (x, y); 0 beyond the painting."""
        col, row = self.grid_coords(x_mm, y_mm)
        return self.sample(self.height_mm, col, row)


def surface_maps(
    truth: PaintingTruth,
    bounds_mm: tuple[float, float, float, float],
    *,
    footprint_mm: float,
) -> SurfaceMaps:
    """Crop ``truth`` to ``bounds_mm`` = (x0, y0, x1, y1) and prepare it for sampling.

    When a camera pixel (``footprint_mm``) is larger than a map pixel, the maps
    are low-passed with a Gaussian of σ = 0.4 footprint first, so that point
    sampling approximates the pixel's area integral instead of aliasing.
    """
    x0, y0, x1, y1 = bounds_mm
    px = truth.pixel_mm
    w_mm, h_mm = truth.size_mm
    ox, oy = truth.origin_x_mm, truth.origin_y_mm
    if x1 < ox or y1 < oy or x0 > ox + w_mm or y0 > oy + h_mm:
        raise RenderError(
            f"tile ({x0:.1f}..{x1:.1f}, {y0:.1f}..{y1:.1f}) mm misses painting {truth.name!r} "
            f"at ({ox:.1f}..{ox + w_mm:.1f}, {oy:.1f}..{oy + h_mm:.1f}) mm"
        )
    crop = truth.cropped_mm(x0, y0, x1, y1, margin_px=2)
    sigma = 0.4 * footprint_mm / px
    albedo = crop.albedo
    height = crop.height_um * np.float32(1e-3)
    spec, rough = crop.specular, crop.roughness
    if sigma > 0.5:
        albedo, height, spec, rough = (_blur(a, sigma) for a in (albedo, height, spec, rough))
    grad_y, grad_x = np.gradient(height.astype(np.float32), px)
    return SurfaceMaps(
        albedo=np.ascontiguousarray(albedo, dtype=np.float32),
        height_mm=np.ascontiguousarray(height, dtype=np.float32),
        grad_x=np.ascontiguousarray(grad_x, dtype=np.float32),
        grad_y=np.ascontiguousarray(grad_y, dtype=np.float32),
        specular=np.ascontiguousarray(spec, dtype=np.float32),
        roughness=np.ascontiguousarray(np.clip(rough, 1e-3, 1.0), dtype=np.float32),
        pixel_mm=px,
        origin_x_mm=crop.origin_x_mm,
        origin_y_mm=crop.origin_y_mm,
    )


def _blur(a: F32, sigma: float) -> F32:
    return np.asarray(
        cv2.GaussianBlur(a, (0, 0), sigma, borderType=cv2.BORDER_REFLECT), dtype=np.float32
    )


def intersect_heightfield(centre: F64, dirs: F64, maps: SurfaceMaps) -> F64:
    """First intersection of camera rays with the relief z = h(x, y).

    The ray is marched down from just above the highest point in steps of
    at most ``MARCH_STEP_PX`` map pixels of horizontal travel, which brackets
    the first crossing (the visible surface, so occlusion by relief is
    honoured), then refined by bisection and a final secant step.

    Parameters
    ----------
    centre : (3,) float64
        Ray origin (the camera centre), world mm, with z > h_max.
    dirs : (R, C, 3) float64
        Unit ray directions, pointing down (d_z < 0).
    maps : SurfaceMaps

    Returns
    -------
    (R, C, 3) float64 world points on the surface.
    """
    dz = dirs[..., 2]
    if np.any(dz >= 0):
        raise RenderError("camera rays must point towards the painting (d_z < 0)")
    # Along a ray, map coordinates are linear in z: col(z) = col0 + z * col_dz (float32).
    x0 = centre[0] - centre[2] / dz * dirs[..., 0]
    y0 = centre[1] - centre[2] / dz * dirs[..., 1]
    col0, row0 = maps.grid_coords(x0, y0)
    col_dz = (dirs[..., 0] / dz / maps.pixel_mm).astype(np.float32)
    row_dz = (dirs[..., 1] / dz / maps.pixel_mm).astype(np.float32)
    # Bracket with the relief actually under these rays, not the whole crop's.
    h_all = maps.h_max_mm
    cols = np.concatenate([col0.ravel(), (col0 + h_all * col_dz).ravel()])
    rows = np.concatenate([row0.ravel(), (row0 + h_all * row_dz).ravel()])
    hr, hc = maps.height_mm.shape
    c_lo, c_hi = int(np.clip(cols.min() - 2, 0, hc - 1)), int(np.clip(cols.max() + 3, 1, hc))
    r_lo, r_hi = int(np.clip(rows.min() - 2, 0, hr - 1)), int(np.clip(rows.max() + 3, 1, hr))
    local = maps.height_mm[r_lo:r_hi, c_lo:c_hi]
    z_top = float(local.max()) + 1e-3 if local.size else 1e-3
    z_bot = min(float(local.min()) if local.size else 0.0, 0.0) - 1e-3
    tan_max = float(np.max(np.hypot(col_dz, row_dz))) * maps.pixel_mm
    n_steps = max(2, math.ceil((z_top - z_bot) * tan_max / (MARCH_STEP_PX * maps.pixel_mm)))

    def f(z: F32) -> F32:
        return z - maps.sample(maps.height_mm, col0 + z * col_dz, row0 + z * row_dz)

    zs = np.linspace(z_top, z_bot, n_steps + 1, dtype=np.float32)
    hi = np.full(dz.shape, zs[0], dtype=np.float32)  # f > 0 (above the surface)
    lo = np.full(dz.shape, zs[-1], dtype=np.float32)  # f <= 0 (below)
    found = np.zeros(dz.shape, dtype=bool)
    prev = zs[0]
    for z in zs[1:]:
        below = (f(np.full(dz.shape, z, dtype=np.float32)) <= 0.0) & ~found
        lo = np.where(below, z, lo)
        hi = np.where(below, prev, hi)
        found |= below
        prev = z
        if found.all():
            break
    for _ in range(BISECTIONS):
        mid = np.float32(0.5) * (hi + lo)
        below = f(mid) <= 0.0
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    f_hi, f_lo = f(hi), f(lo)
    denom = f_hi - f_lo
    w = np.where(np.abs(denom) > 1e-9, f_hi / np.where(denom == 0, 1.0, denom), 0.5)
    z = (hi - np.clip(w, 0.0, 1.0) * (hi - lo)).astype(np.float64)
    t = (z - centre[2]) / dz
    return np.stack([centre[0] + t * dirs[..., 0], centre[1] + t * dirs[..., 1], z], axis=-1)


def normals_from_gradient(grad_x: F32, grad_y: F32) -> F32:
    """Unit normals (..., 3) of z = h(x, y) from its gradient: (−h_x, −h_y, 1)/norm."""
    inv = 1.0 / np.sqrt(grad_x * grad_x + grad_y * grad_y + 1.0)
    return np.stack([-grad_x * inv, -grad_y * inv, inv], axis=-1).astype(np.float32, copy=False)


def shadow_map(maps: SurfaceMaps, light_mm: F64) -> F32:
    """Cast shadows of the relief from a point light, on the map grid.

    Horizon test: a map point p is in shadow when, going towards the light's
    azimuth u(p), the relief rises above the straight line to the light:
    ``max_k h(p + k u) − k δ tan(elevation(p)) > h(p)`` over k = 1 … K map
    pixels, K covering the longest possible shadow, (h_max − h_min) /
    tan(lowest elevation). The first ``EXACT_SHADOW_PX`` steps are marched one
    by one; beyond, the running maximum is doubled (S_2m(p) = max(S_m(p),
    S_m(p + m u) − m δ tan e)), which assumes the light's direction is the
    same at p and p + m u (it turns by < 0.3° over a 2 mm shadow).

    Parameters
    ----------
    maps : SurfaceMaps
    light_mm : (3,) world position of the light (panel or projector centre).

    Returns
    -------
    (H, W) float32, 1 in shadow and 0 lit.
    """
    h = maps.height_mm
    rows, cols = h.shape
    xs = maps.origin_x_mm + (np.arange(cols) + 0.5) * maps.pixel_mm
    ys = maps.origin_y_mm + (np.arange(rows) + 0.5) * maps.pixel_mm
    dx = (light_mm[0] - xs)[None, :].astype(np.float32)
    dy = (light_mm[1] - ys)[:, None].astype(np.float32)
    horiz = np.sqrt(dx * dx + dy * dy) + np.float32(1e-6)
    ux, uy = dx / horiz, dy / horiz
    drop = (np.float32(light_mm[2]) - h) / horiz * np.float32(maps.pixel_mm)  # rise per pixel
    relief = float(h.max() - h.min())
    if relief <= 0.0:
        return np.zeros_like(h)
    n_steps = math.ceil(relief / float(drop.min()))
    col0 = np.broadcast_to(np.arange(cols, dtype=np.float32)[None, :], h.shape)
    row0 = np.broadcast_to(np.arange(rows, dtype=np.float32)[:, None], h.shape)

    def at(a: F32, k: float) -> F32:
        col, row = col0 + np.float32(k) * ux, row0 + np.float32(k) * uy
        return np.asarray(cv2.remap(a, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE))

    # horizon[p] = max_k (h(p + k u) - k * drop(p)) over the steps done so far
    horizon = np.full(h.shape, -np.inf, dtype=np.float32)
    exact = min(n_steps, EXACT_SHADOW_PX)
    for k in range(1, exact + 1):
        horizon = np.maximum(horizon, at(h, k) - np.float32(k) * drop)
    m = exact
    while m < n_steps:
        horizon = np.maximum(horizon, at(horizon, m) - np.float32(m) * drop)
        m *= 2
    shadow = horizon > h + np.float32(1e-4)
    return shadow.astype(np.float32)
