"""Fine x-slopes from the shading ratio of the gloss camera's 90° frame and the colour frame.

The rig already captures the painting under two lights: the projector, nearly
on the normal (the left camera's colour frame, cross-polarised: diffuse only),
and the LED panel at ~56° (the 90° gloss frame, whose diffuse half passes the
polariser). Both diffuse images carry the same albedo, so their ratio

    G90 / C = K(p) · (n · Φ(p)) / (n · l(p))

depends only on the local normal n, the panel's vector irradiance Φ, the
projector's direction l and a smooth calibration factor K (flat fields, panel
and projector illuminance, the cameras' sensitivities). With n ∝ (−s_x, −s_y, 1)
the ratio moves by ``d ln(n·Φ)/ds_x ≈ −tan 56° ≈ −1.5`` per unit x-slope (the
panel lies along +x): ~2.6 % per degree, at the gloss camera's resolution,
where the height map's normals miss several degrees of unresolved relief.
Across (y) the ratio is nearly blind, so the y-slope stays the height map's.

K is estimated from the data only: the low-pass of ``ln(G90/C) − ln S(n_h)``
with the height map's normals n_h (their error is small at the low-pass scale),
so the high-pass of the residual is the fine slope the heights miss. The fused
x-slope adds it in a Wiener blend: the ratio's σ (shot noise, the false slope of
albedo edges, ``ALBEDO_EDGE_PX``, and a floor, ``RATIO_FLOOR_DEG``) against the
height map's (``HEIGHT_SLOPE_SIGMA_DEG``), so dark pixels and albedo edges keep
the heights' slope.

With a 45° gloss frame as well (``unpolarised_part``) the polarised specular is
solved per pixel from the three frames and the ratio uses the diffuse alone: the
90° frame keeps a specular leak (its analyser is crossed to the s-polarised
specular only where the plane of incidence is the design's), on a glossy dark
painting ~2× the red diffuse's x-slope signal.

Grid arrays are (rows, cols): rows along world +y, columns along +x; slopes are
dz/dx and dz/dy (dimensionless, mm per mm).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import numpy.typing as npt

from processing.reconstruct.height_grid import GridSpec
from processing.reconstruct.threads import run_strips
from processing.virtual_rig.optics import polygon_vector_irradiance

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: σ of the calibration factor's low-pass, mm: the height map's slopes are good to
#: ~1° above it, and the relief they miss is finer.
CALIBRATION_SIGMA_MM = 0.25
#: σ of the height map's x-slope error for the Wiener blend, degrees (full-resolution
#: sunflowers at 0.25 mm smoothing: 4.4° rms against the renderer's slopes; the blend
#: scores best with 2° against the ratio's shot noise alone; docs/reconstruction.md).
HEIGHT_SLOPE_SIGMA_DEG = 2.0
#: Error floor of the ratio's x-slope besides its shot noise and albedo edges, degrees:
#: the polariser's white specular leak (~±2 % of the 0°–90° difference) is in the 90°
#: frame, and relief finer than the gloss camera's pixel (~1.8× coarser along x than
#: across: 56° view) is read blurred.
RATIO_FLOOR_DEG = 1.0
#: Mismatch of the two cameras' samples of one grid point, grid pixels (misregistration
#: by height error, different footprints): at an albedo edge the ratio is then off by
#: this × the log-albedo gradient per pixel, a false slope; so that error enters the
#: ratio's σ, and coarse grids (binned, nearly noise-free pixels, heights that resolve
#: the relief) keep their heights at edges.
ALBEDO_EDGE_PX = 1.0
#: Least signal of either frame for the ratio to be used, DN above black.
MIN_SIGNAL_DN = 2.0
#: Grid rows per strip of the per-pixel parts of ``fused_slope_x``.
STRIP_ROWS = 16
#: Coarse-grid step of the smooth geometric fields (panel irradiance, projector direction).
FIELD_STEP_PX = 8


def _coarse_field(grid: GridSpec, z_mm: F32, step: int, fn: Callable[[F64], F64]) -> F32:
    """``fn(points)`` (…, 3) → (…, 3) on every ``step``-th grid point, bilinearly up-sampled."""
    # Coarse nodes every ``step`` pixels, the last one at or past the grid's far edge.
    rs = np.arange(0, grid.rows + step - 1, step)
    cs = np.arange(0, grid.cols + step - 1, step)
    xs = grid.origin_x_mm + (cs + 0.5) * grid.pixel_mm
    ys = grid.origin_y_mm + (rs + 0.5) * grid.pixel_mm
    gx, gy = np.meshgrid(xs, ys)  # float64: the coarse field is cheap
    rr, cc = np.minimum(rs, grid.rows - 1), np.minimum(cs, grid.cols - 1)
    z = np.nan_to_num(z_mm[np.ix_(rr, cc)]).astype(np.float64)
    coarse = np.asarray(fn(np.stack([gx, gy, z], axis=-1)), np.float32)
    # Coarse node i sits on fine pixel i·step: fine (x, y) reads coarse (x/step, y/step).
    m = np.array([[1.0 / step, 0.0, 0.0], [0.0, 1.0 / step, 0.0]])
    out = cv2.warpAffine(
        coarse,
        m,
        (grid.cols, grid.rows),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return np.asarray(out, np.float32)


def panel_irradiance_vectors(
    panel_corners_mm: F64, grid: GridSpec, z_mm: F32, *, step: int = FIELD_STEP_PX
) -> F32:
    """Vector irradiance Φ of a unit-radiance panel at the grid's surface points.

    Parameters
    ----------
    panel_corners_mm : (4, 3) world corners of the LED panel, in order around it
    grid : GridSpec
    z_mm : (rows, cols) float32 surface height, mm (NaN read as 0)
    step : Φ is computed every ``step`` grid pixels and interpolated (it turns by
        < 0.01° per pixel: the panel is ~450 mm away)

    Returns
    -------
    (rows, cols, 3) float32, sr (irradiance on a normal n is L · n·Φ)
    """
    corners = np.asarray(panel_corners_mm, np.float64)

    def phi(p: F64) -> F64:
        return np.asarray(polygon_vector_irradiance(corners - p[..., None, :]), np.float64)

    return _coarse_field(grid, z_mm, step, phi)


def light_directions(light_mm: F64, grid: GridSpec, z_mm: F32, *, step: int = FIELD_STEP_PX) -> F32:
    """Unit vectors (rows, cols, 3) float32 from the grid's surface points to a point light."""
    c = np.asarray(light_mm, np.float64)

    def direction(p: F64) -> F64:
        v = c - p
        return np.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True), np.float64)

    return _coarse_field(grid, z_mm, step, direction)


def log_shading_ratio(slope_x: F32, slope_y: F32, phi: F32, light_dir: F32) -> tuple[F32, F32]:
    """``ln(n·Φ / n·l)`` of the model and its derivative along the x-slope.

    Parameters
    ----------
    slope_x, slope_y : (rows, cols) float32 dz/dx, dz/dy of the surface
    phi : (rows, cols, 3) float32 panel vector irradiance (``panel_irradiance_vectors``)
    light_dir : (rows, cols, 3) float32 unit vectors towards the projector

    Returns
    -------
    ln_ratio, d_ln_ratio_dx : (rows, cols) float32 each (the normal's length cancels)
    """
    a = phi[..., 2] - slope_x * phi[..., 0] - slope_y * phi[..., 1]
    b = light_dir[..., 2] - slope_x * light_dir[..., 0] - slope_y * light_dir[..., 1]
    a = np.maximum(a, np.float32(1e-6))
    b = np.maximum(b, np.float32(1e-6))
    ln = np.log(a) - np.log(b)
    d = -phi[..., 0] / a + light_dir[..., 0] / b
    return np.asarray(ln, np.float32), np.asarray(d, np.float32)


def _low_pass(a: F32, w: F32, sigma_px: float, threads: int = 1) -> F32:
    """Weighted Gaussian mean of ``a`` (weights ``w``; 0 where no weight is near).

    With ``threads`` > 1 the two blurs run at once (cv2's blur keeps to one core).
    """

    def blur(x: F32) -> F32:
        return np.asarray(cv2.GaussianBlur(x, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT))

    if threads > 1:
        with ThreadPoolExecutor(max_workers=1) as pool:
            f_den = pool.submit(blur, w)
            num = blur(a * w)
            den = f_den.result()
    else:
        num, den = blur(a * w), blur(w)
    return np.asarray(num / np.maximum(den, np.float32(1e-12)), np.float32)


def unpolarised_part(
    i0_dn: F32,
    i45_dn: F32,
    i90_dn: F32,
    *,
    k1: float,
    k2: float,
    gain_e_per_dn: float,
    clip_dn: float | None = None,
) -> tuple[F32, F32]:
    """The diffuse (unpolarised) part of the gloss frames, and its shot-noise variance.

    Per pixel ``I(θ) = D·(k1+k2)/2 + S·[k1 cos²(θ−φ) + k2 sin²(θ−φ)]`` (Malus with
    the analyser's principal transmittances k1, k2; S the polarised specular at its
    angle φ): the mean ``c = (I0 + I90)/2 = (D + S)(k1+k2)/2`` and the linear Stokes
    amplitude ``2a = hypot(I0 − I90, 2 I45 − I0 − I90) = S (k1−k2)`` give
    ``D·(k1+k2)/2 = c − a (k1+k2)/(k1−k2)`` for any φ.

    Parameters
    ----------
    i0_dn, i45_dn, i90_dn : (rows, cols) float32, one channel of the 0°, 45° and 90°
        gloss frames (analyser angles from its calibrated zero), DN above black
    k1, k2 : the analyser's principal transmittances (k1 > k2 ≥ 0)
    gain_e_per_dn : sensor gain, e⁻/DN
    clip_dn : the sensor's saturation, DN above black: a sample at or above it is
        clipped, and so is a NaN one (the caller samples clipped camera pixels as NaN);
        None: no check

    Returns
    -------
    diffuse_dn : (rows, cols) float32, ``D·(k1+k2)/2``: the diffuse as the 90° frame
        holds it, DN; NaN where a sample is clipped (the solve needs all three true)
    var_dn2 : (rows, cols) float32, its shot-noise variance, DN² (linearised; NaN there too)
    """
    if not k1 > k2 >= 0.0:
        raise ValueError(f"polariser transmittances must satisfy k1 > k2 >= 0, got {k1}, {k2}")
    u = i0_dn - i90_dn
    v = np.float32(2.0) * i45_dn - i0_dn - i90_dn
    h = np.hypot(u, v)
    kappa = np.float32((k1 + k2) / (k1 - k2))
    diffuse = np.float32(0.5) * (i0_dn + i90_dn) - np.float32(0.5) * kappa * h
    # Shot noise through the linearised map (no direction where the amplitude is 0).
    hs = np.maximum(h, np.float32(1e-6))
    cu = np.where(h > 0, u / hs, np.float32(0.0))
    sv = np.where(h > 0, v / hs, np.float32(0.0))
    half_k = np.float32(0.5) * kappa
    d0 = np.float32(0.5) - half_k * (cu - sv)
    d90 = np.float32(0.5) + half_k * (cu + sv)
    d45 = -kappa * sv
    n0, n45, n90 = (np.maximum(i, np.float32(0.0)) for i in (i0_dn, i45_dn, i90_dn))
    var = (d0 * d0 * n0 + d45 * d45 * n45 + d90 * d90 * n90) / np.float32(gain_e_per_dn)
    if clip_dn is not None:
        # A clipped glint understates its sample: the amplitude, so D, comes out wrong.
        top = np.float32(clip_dn)
        with np.errstate(invalid="ignore"):
            bad = ~((i0_dn < top) & (i45_dn < top) & (i90_dn < top))
        diffuse[bad] = np.nan
        var[bad] = np.nan
    return np.asarray(diffuse, np.float32), np.asarray(var, np.float32)


def fused_slope_x(
    gloss90_dn: F32,
    color_dn: F32,
    slope_x: F32,
    slope_y: F32,
    phi: F32,
    light_dir: F32,
    usable: BoolArray,
    *,
    gain_e_per_dn: float,
    calibration_sigma_px: float,
    height_sigma_rad: float = float(np.radians(HEIGHT_SLOPE_SIGMA_DEG)),
    gloss_var_dn2: F32 | None = None,
    threads: int = 1,
) -> F32:
    """The height map's x-slope with the fine x-slope of the shading ratio added.

    Parameters
    ----------
    gloss90_dn : (rows, cols) float32, one channel of the 90° gloss frame on the
        grid, DN above black (or the diffuse part of the gloss frames,
        ``unpolarised_part``)
    color_dn : (rows, cols) float32, the same channel of the projector-lit colour
        frame on the grid, DN above black
    slope_x, slope_y : (rows, cols) float32, the height map's slopes (smoothed heights)
    phi, light_dir : ``panel_irradiance_vectors``, ``light_directions`` (projector)
    usable : (rows, cols) bool, pixels whose frames may be used (measured, lit by
        both lights); others, pixels darker than ``MIN_SIGNAL_DN`` and NaN samples
        (the caller's mark of a clipped camera pixel) keep ``slope_x``
    gain_e_per_dn : sensor gain, for the ratio's shot noise
    calibration_sigma_px : σ of the calibration factor's low-pass, grid pixels
    height_sigma_rad : σ of the height map's x-slope error for the blend, radians
    gloss_var_dn2 : (rows, cols) float32 noise variance of ``gloss90_dn``, DN², when
        it is not a raw frame's shot noise (``unpolarised_part``); None: shot noise
    threads : row strips worked on at once (same result)

    Returns
    -------
    (rows, cols) float32, dz/dx
    """
    rows = gloss90_dn.shape[0]
    ok = np.empty(gloss90_dn.shape, bool)
    residual = np.empty(gloss90_dn.shape, np.float32)
    w = np.empty(gloss90_dn.shape, np.float32)
    log_c = np.empty(gloss90_dn.shape, np.float32)
    jac = np.empty(gloss90_dn.shape, np.float32)
    out = np.empty(gloss90_dn.shape, np.float32)

    def before_low_pass(r0: int) -> None:
        # Per pixel: strips on the threads give the whole map's values, and keep the
        # temporaries small.
        b = slice(r0, r0 + STRIP_ROWS)
        g90, col = gloss90_dn[b], color_dn[b]
        o = usable[b] & (g90 > MIN_SIGNAL_DN) & (col > MIN_SIGNAL_DN)
        o &= np.isfinite(g90) & np.isfinite(col)
        g = np.where(o, g90, np.float32(1.0))
        c = np.where(o, col, np.float32(1.0))
        ln_model, j = log_shading_ratio(slope_x[b], slope_y[b], phi[b], light_dir[b])
        jac[b] = np.where(np.abs(j) > 0.1, j, np.float32(0.1))  # the panel is always along x
        log_c[b] = np.log(c)
        residual[b] = np.where(o, np.log(g) - log_c[b] - ln_model, np.float32(0.0))
        w[b] = o
        ok[b] = o

    run_strips(before_low_pass, range(0, rows, STRIP_ROWS), threads)
    low = _low_pass(residual, w, calibration_sigma_px, threads)  # ln K
    h2 = np.float32(height_sigma_rad**2)

    def after_low_pass(r0: int) -> None:
        b = slice(r0, r0 + STRIP_ROWS)
        o = ok[b]
        g = np.where(o, gloss90_dn[b], np.float32(1.0))
        c = np.where(o, color_dn[b], np.float32(1.0))
        j = jac[b]
        delta = (residual[b] - low[b]) / j
        # Shot noise of ln G90 − ln C, in x-slope: σ² = (1/N_G + 1/N_C) / J².
        if gloss_var_dn2 is None:
            var = (1.0 / g + 1.0 / c) / np.float32(gain_e_per_dn) / (j * j)
        else:
            gv = np.where(o, gloss_var_dn2[b], np.float32(0.0))
            var = (gv / (g * g) + 1.0 / c / np.float32(gain_e_per_dn)) / (j * j)
        var += np.float32(np.radians(RATIO_FLOOR_DEG) ** 2)
        # Albedo edges, from the colour frame's log-gradient (its shading barely moves:
        # the projector is on the normal); a row of halo each side, the map's edges one-sided.
        h0, h1 = max(0, r0 - 1), min(rows, r0 + STRIP_ROWS + 1)
        grad = np.gradient(log_c[h0:h1])
        inner = slice(r0 - h0, r0 - h0 + min(STRIP_ROWS, rows - r0))
        gy_c, gx_c = np.asarray(grad[0])[inner], np.asarray(grad[1])[inner]
        var += np.float32(ALBEDO_EDGE_PX**2) * (gx_c * gx_c + gy_c * gy_c) / (j * j)
        blend = np.where(o, h2 / (h2 + var), np.float32(0.0))
        out[b] = slope_x[b] + blend * delta

    run_strips(after_low_pass, range(0, rows, STRIP_ROWS), threads)
    return out


def brightest_channel(image_on_grid_sample: F32) -> int:
    """The colour channel with the highest median signal (the white leak's share is least there).

    Parameters
    ----------
    image_on_grid_sample : (N, 3) float32 DN above black, a sample of pixels
    """
    return int(np.argmax(np.nanmedian(image_on_grid_sample, axis=0)))
