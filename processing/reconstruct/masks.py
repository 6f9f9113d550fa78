"""Normal and shadow masks of the gloss map, from the height map (paper, section 4.3).

Grid arrays are (rows, cols): rows along world +y, columns along +x.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import numpy.typing as npt

from processing.reconstruct.height_grid import GridSpec

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: The paper's experimentally determined threshold on the local normal's tilt.
NORMAL_MASK_DEG = 10.0
#: Steps of the horizon march done one by one before doubling.
EXACT_STEPS = 8


def smooth_height(z_um: F32, *, sigma_px: float) -> F32:
    """Gaussian-smoothed height (rows, cols) float32, µm, for normals (noise → slope noise)."""
    if sigma_px <= 0.3:
        return z_um.copy()
    return np.asarray(
        cv2.GaussianBlur(z_um, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT), np.float32
    )


def normal_mask(
    normals: F32, global_normal: F64, *, threshold_deg: float = NORMAL_MASK_DEG
) -> BoolArray:
    """True where the local normal is more than ``threshold_deg`` from the global normal.

    Parameters
    ----------
    normals : (rows, cols, 3) float32 unit normals (``gloss.surface_normals``)
    global_normal : (3,) unit normal of the tile's best-fit plane
    """
    cos_t = np.float32(math.cos(math.radians(threshold_deg)))
    g = np.asarray(global_normal, np.float32)
    return np.asarray(normals @ g < cos_t)


def horizon_mask(z_um: F32, grid: GridSpec, light_mm: F64) -> BoolArray:
    """Cast shadow of the relief from a point (the LED panel's centre, or a camera).

    A grid point is shadowed when, marching towards the light's azimuth, the
    relief rises above the straight line to the light. The first
    ``EXACT_STEPS`` pixels are marched one by one; beyond, the running horizon
    doubles its reach each pass (its direction is taken as constant along the
    short shadows of a painting), so a 60-pixel shadow costs ~11 look-ups.

    Parameters
    ----------
    z_um : (rows, cols) float32 height, µm (NaN-free)
    grid : GridSpec
    light_mm : (3,) world position of the light, mm

    Returns
    -------
    (rows, cols) bool, True in shadow
    """
    h = (z_um * np.float32(1e-3)).astype(np.float32)
    xs, ys = grid.centres()
    dx = (light_mm[0] - xs)[None, :].astype(np.float32)
    dy = (light_mm[1] - ys)[:, None].astype(np.float32)
    horiz = np.sqrt(dx * dx + dy * dy) + np.float32(1e-6)
    ux, uy = dx / horiz, dy / horiz
    drop = (np.float32(light_mm[2]) - h) / horiz * np.float32(grid.pixel_mm)
    relief = float(np.nanmax(h) - np.nanmin(h))
    if relief <= 0.0:
        return np.zeros(h.shape, bool)
    n_steps = math.ceil(relief / max(float(drop.min()), 1e-6))
    col0 = np.arange(grid.cols, dtype=np.float32)[None, :]
    row0 = np.arange(grid.rows, dtype=np.float32)[:, None]
    # Full-tile float32 buffers reused by every step (fresh ~100 MB temporaries per
    # step cost more in page faults than the remap itself).
    map_x, map_y = np.empty_like(h), np.empty_like(h)
    seen, step_drop = np.empty_like(h), np.empty_like(h)

    def rise(a: F32, k: float) -> F32:
        """``a`` k pixels towards the light, minus the ray's rise over those k pixels."""
        kk = np.float32(k)
        np.add(col0, np.multiply(kk, ux, out=map_x), out=map_x)
        np.add(row0, np.multiply(kk, uy, out=map_y), out=map_y)
        cv2.remap(a, map_x, map_y, cv2.INTER_LINEAR, dst=seen, borderMode=cv2.BORDER_REPLICATE)
        return np.subtract(seen, np.multiply(kk, drop, out=step_drop), out=seen)

    horizon = np.full(h.shape, -np.inf, np.float32)
    exact = min(n_steps, EXACT_STEPS)
    for k in range(1, exact + 1):
        np.maximum(horizon, rise(h, k), out=horizon)
    m = exact
    while m < n_steps:
        np.maximum(horizon, rise(horizon, m), out=horizon)
        m *= 2
    return np.asarray(horizon > h + np.float32(1e-4))
