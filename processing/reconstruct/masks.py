"""Normal and shadow masks of the gloss map, from the height map (paper, section 4.3).

Grid arrays are (rows, cols): rows along world +y, columns along +x.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import numpy.typing as npt

from processing.reconstruct.height_grid import GridSpec
from processing.reconstruct.infill import local_max
from processing.reconstruct.threads import run_strips

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: The paper's experimentally determined threshold on the local normal's tilt.
NORMAL_MASK_DEG = 10.0
#: Grid rows per strip of the per-pixel steps run on the tile's threads.
STRIP_ROWS = 64
#: Grid rows per strip of a horizon step (its maps and samples stay in the L2 cache).
HORIZON_STRIP_ROWS = 16
#: Steps of the horizon march done one by one before doubling.
EXACT_STEPS = 8
#: Cut-lobe test (``cut_lobe_mask``): a pixel below this share of the largest gloss
#: around it ...
CUT_LOBE_RATIO = 0.5
#: ... within this radius, mm (a few grid pixels at 25 µm: the relief's bristle ridges;
#: matte passages and strokes are mm wide) ...
CUT_LOBE_RADIUS_MM = 0.25
#: ... where the normal may be this many times its local uncertainty off (``normal_detail_rad``)
#: before the mirror ray leaves the panel.
CUT_LOBE_SIGMAS = 3.0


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

    def step(src: F32, k: float, prev: F32, dst: F32) -> None:
        """``dst = max(prev, src k pixels towards the light − the ray's rise over them)``.

        In strips of rows (a remap's output pixel depends only on its own map entries),
        so the maps and samples stay in cache instead of full-tile passes.
        """
        kk = np.float32(k)
        for r0 in range(0, grid.rows, HORIZON_STRIP_ROWS):
            b = slice(r0, r0 + HORIZON_STRIP_ROWS)
            map_x = col0 + kk * ux[b]
            map_y = row0[b] + kk * uy[b]
            seen = cv2.remap(src, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            seen -= kk * drop[b]
            np.maximum(prev[b], seen, out=dst[b])

    horizon = np.full(h.shape, -np.inf, np.float32)
    exact = min(n_steps, EXACT_STEPS)
    for k in range(1, exact + 1):
        step(h, k, horizon, horizon)
    m = exact
    spare = np.empty_like(horizon)
    while m < n_steps:
        step(horizon, m, horizon, spare)  # reads the whole previous horizon: a second buffer
        horizon, spare = spare, horizon
        m *= 2
    return np.asarray(horizon > h + np.float32(1e-4))


def normal_detail_rad(normals: F32, normals_fine: F32, *, sigma_px: float, threads: int = 1) -> F32:
    """Local rms angle between two normal maps: what the smoothing of the heights removed.

    A lower bound of the normals' uncertainty at each pixel (relief finer than the
    smoothing, and the fine map's noise), used by ``cut_lobe_mask``.

    Parameters
    ----------
    normals : (rows, cols, 3) float32 unit normals of the smoothed heights (the correction's)
    normals_fine : (rows, cols, 3) float32 unit normals of lightly smoothed heights
    sigma_px : σ of the Gaussian window of the rms, grid pixels
    threads : row strips of the angles worked on at once (same result)

    Returns
    -------
    (rows, cols) float32, radians
    """
    rows = normals.shape[0]
    ang2: F32 = np.empty(normals.shape[:2], np.float32)

    def strip(r0: int) -> None:
        # Per pixel: strips give the whole map's values without full-size temporaries.
        b = slice(r0, r0 + STRIP_ROWS)
        c = np.einsum("ijk,ijk->ij", normals[b], normals_fine[b], dtype=np.float32)
        ang2[b] = np.arccos(np.clip(c, -1.0, 1.0)) ** 2

    run_strips(strip, range(0, rows, STRIP_ROWS), threads)
    if sigma_px > 0.3:
        ang2 = np.asarray(
            cv2.GaussianBlur(ang2, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT), np.float32
        )
    return np.asarray(np.sqrt(ang2), np.float32)


def cut_lobe_mask(
    gloss: F32,
    usable: BoolArray,
    *,
    radius_px: float,
    ratio: float = CUT_LOBE_RATIO,
    edge_margin_rad: F32 | None = None,
    normal_uncertainty_rad: F32 | None = None,
    sigmas: float = CUT_LOBE_SIGMAS,
) -> BoolArray:
    """Pixels whose mirror lobe is probably cut by the panel's edge at a normal not resolved.

    The correction divides by the lobe share of the *estimated* normal. At 25 µm
    the height map's normals miss ~6° rms of the relief's (noise below ~0.15 mm
    of smoothing, unresolved relief above), which turns the mirror ray by ~12°,
    ~95 mm on a panel 140 mm from centre to edge: almost any lobe may be cut.
    A cut lobe only *lowers* the corrected gloss, often many-fold, while no
    normal raises a lobe's share much above the design one (99.9 % of the
    pixels of the 1/8 sunflowers tile by < 4 %, with the renderer's own
    normals). So a pixel is flagged when its corrected gloss is below ``ratio``
    × the largest usable gloss within ``radius_px`` (the paper's own premise of
    local-maximum infill, that nearby gloss is the same material, over a reach
    far shorter than a stroke or a matte passage) and, given the margins, the
    normal may be off by enough to cut it: ``edge_margin_rad < sigmas ×
    normal_uncertainty_rad``. Where the normals are good to a fraction of the
    margin (coarse presets, smooth passages), low gloss is the material's.

    Parameters
    ----------
    gloss : (rows, cols) float32 corrected gloss (NaN = not measured)
    usable : (rows, cols) bool, pixels that may set the local maximum (unmasked)
    radius_px : neighbourhood radius, grid pixels
    ratio : below this share of the local maximum a pixel is suspect (0 = off)
    edge_margin_rad : (rows, cols) float32, ``GlossGeometry.edge_margin_rad`` (None:
        no margin test)
    normal_uncertainty_rad : (rows, cols) float32 (``normal_detail_rad``), with
        ``edge_margin_rad``
    sigmas : margin needed, in units of ``normal_uncertainty_rad``

    Returns
    -------
    (rows, cols) bool, True = not measured (infill it)
    """
    if ratio <= 0.0:
        return np.zeros(gloss.shape, bool)
    top = local_max(gloss, usable, radius_px=radius_px)
    with np.errstate(invalid="ignore"):  # NaN gloss compares False
        low = gloss < np.float32(ratio) * top
    low &= usable
    if edge_margin_rad is not None and normal_uncertainty_rad is not None:
        low &= edge_margin_rad < np.float32(sigmas) * normal_uncertainty_rad
    return np.asarray(low)
