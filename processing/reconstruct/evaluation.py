"""Comparison of reconstructed tile maps with the virtual rig's truth (tests, benchmarks).

Never used by ``paintscan process``: the truth of a simulated scan lives beside
the archive (``<archive>.truth/``) and only evaluation reads it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from processing.reconstruct.height_grid import GridSpec, resample_to_grid
from processing.virtual_rig.painting import PaintingTruth
from processing.virtual_rig.render import footprint_bounds
from processing.virtual_rig.rig import Rig
from processing.virtual_rig.shading import pixel_rays
from processing.virtual_rig.specular_peak import specular_peak
from processing.virtual_rig.surface import intersect_heightfield, surface_maps

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def truth_on_grid(truth: PaintingTruth, grid: GridSpec, name: str, *, footprint_mm: float) -> F32:
    """A truth map sampled at the grid's pixel centres, low-passed as the renderer does.

    Parameters
    ----------
    truth : the painting as hung (world coordinates)
    grid : GridSpec
    name : "height_um", "specular", "roughness" or "albedo" (linear RGB)
    footprint_mm : camera pixel footprint; the map is blurred with σ = 0.4 footprint
        (the renderer's anti-aliasing), so that the comparison is at the camera's resolution

    Returns
    -------
    (rows, cols) float32, (rows, cols, 3) for "albedo"
    """
    a = np.asarray(getattr(truth, name), np.float32)
    sigma = 0.4 * footprint_mm / truth.pixel_mm
    if sigma > 0.5:
        a = np.asarray(cv2.GaussianBlur(a, (0, 0), sigma, borderType=cv2.BORDER_REFLECT))
    xs, ys = grid.centres()
    gx, gy = np.meshgrid(xs, ys)
    col = ((gx - truth.origin_x_mm) / truth.pixel_mm - 0.5).astype(np.float32)
    row = ((gy - truth.origin_y_mm) / truth.pixel_mm - 0.5).astype(np.float32)
    return np.asarray(cv2.remap(a, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE))


def rendered_footprint_mm(rig: Rig) -> float:
    """The footprint the virtual rig low-passes the painting with: its finest camera's, mm.

    The renderer blurs every map once, with σ = 0.4 × this (``render.prepare_scene``),
    whichever camera looks; a truth compared with its frames is blurred the same.
    """
    return min(c.footprint_mm() for c in (rig.cam_left, rig.cam_right, rig.cam_gloss))


def height_truth_on_grid(truth: PaintingTruth, rig: Rig, grid: GridSpec) -> F32:
    """The point truth of the height: the rendered surface at each grid point, µm.

    Parameters
    ----------
    truth : the painting as hung (world coordinates)
    rig : the rig that rendered the tile
    grid : GridSpec

    Returns
    -------
    (rows, cols) float32, µm, low-passed exactly as the renderer's surface
    (``rendered_footprint_mm``)
    """
    return truth_on_grid(truth, grid, "height_um", footprint_mm=rendered_footprint_mm(rig))


def seen_height_truth(
    truth: PaintingTruth,
    rig: Rig,
    grid: GridSpec,
    *,
    stage_xy_mm: tuple[float, float] = (0.0, 0.0),
    block_rows: int = 256,
) -> F32:
    """The height a perfect measurement would give: the truth seen through the pipeline's sampling.

    The left camera's pixel rays are cast onto the rendered surface (the renderer's
    own ray caster and low-pass), which gives the exact point map a noise-free,
    perfectly matched measurement would triangulate; it is resampled onto the grid
    by ``resample_to_grid``, as the pipeline resamples its measured point map. The
    difference from ``height_truth_on_grid`` is the measurand's own floor: a surface
    with detail finer than the camera's pixel lattice, read back bilinearly.

    Parameters
    ----------
    truth : the painting as hung (world coordinates)
    rig : the rig that rendered the tile (as built, stage at (0, 0))
    grid : GridSpec
    stage_xy_mm : the tile's stage position
    block_rows : camera rows cast at once (memory: ~100 bytes per pixel of a block)

    Returns
    -------
    (rows, cols) float32, µm, NaN where the resampling finds no surface point
    """
    r = rig.at_stage(stage_xy_mm)
    cam = r.cam_left
    z_max = float(truth.height_um.max()) * 1e-3
    bounds = footprint_bounds((r.cam_left, r.cam_right, r.cam_gloss), z_max)
    maps = surface_maps(truth, bounds, footprint_mm=rendered_footprint_mm(r))
    points = np.empty((cam.height, cam.width, 3), np.float32)
    for r0 in range(0, cam.height, block_rows):
        r1 = min(cam.height, r0 + block_rows)
        dirs, _ = pixel_rays(cam, r0, r1)
        points[r0:r1] = intersect_heightfield(cam.centre, dirs, maps)
    z_mm = resample_to_grid(points, cam, grid, z_start_mm=float(np.mean(points[..., 2])))[0]
    return np.asarray(z_mm * np.float32(1000.0), np.float32)


def specular_peak_truth(
    truth: PaintingTruth,
    rig: Rig,
    grid: GridSpec,
    *,
    stage_xy_mm: tuple[float, float] = (0.0, 0.0),
) -> F32:
    """The true specular peak on the grid: what the gloss module should measure.

    ``ρ_s · P_panel(α) · G₁(θ_B, α)²``: the Fresnel- and illuminance-normalised
    specular reflectance that a flat patch of each point's material shows at
    the rig's design geometry (tile centre, Brewster's angle), lit by its LED
    panel (``processing.virtual_rig.specular_peak``). ρ_s and α are sampled as
    the renderer does (``truth_on_grid`` with the gloss camera's footprint),
    then combined. ``truth.specular`` alone is the GGX weight of the lobe,
    which does not include the roughness scattering that the paper's ρ_s does.

    Parameters
    ----------
    truth : the painting as hung (world coordinates)
    rig : the rig that rendered the tile (its gloss camera and panel)
    grid : GridSpec
    stage_xy_mm : the tile's stage position (the reference patch is its centre)

    Returns
    -------
    (rows, cols) float32, on the scale of ρ_s (a mirror-smooth patch gives ρ_s)
    """
    fp = rig.cam_gloss.footprint_mm()
    rho = truth_on_grid(truth, grid, "specular", footprint_mm=fp)
    alpha = truth_on_grid(truth, grid, "roughness", footprint_mm=fp)
    return specular_peak(rho, alpha, rig, stage_xy_mm=stage_xy_mm)


@dataclass(frozen=True)
class HeightErrors:
    """Height error statistics, µm (``detrended``: the best-fit plane of the error removed)."""

    rmse_um: float
    rmse_detrended_um: float
    median_abs_um: float
    p99_abs_um: float
    plane_tilt_urad: float
    offset_um: float


def height_errors(z_um: F32, truth_um: F32, use: BoolArray, grid: GridSpec) -> HeightErrors:
    """RMSE of ``z_um − truth_um`` over ``use``, raw and after removing a plane of the error.

    The plane is the calibration's placement of the painting plane (the chart's
    world frame), which the stitcher's global solve absorbs. With no usable pixel
    (e.g. no steep relief on a flat tile) every figure is NaN.
    """
    e = (z_um - truth_um).astype(np.float64)
    m = use & np.isfinite(e)
    if not m.any():
        nan = float("nan")
        return HeightErrors(nan, nan, nan, nan, nan, nan)
    xs, ys = grid.centres()
    gx, gy = np.meshgrid(xs, ys)
    a = np.column_stack([gx[m], gy[m], np.ones(int(m.sum()))])
    coef, *_ = np.linalg.lstsq(a, e[m], rcond=None)
    res = e[m] - a @ coef
    return HeightErrors(
        rmse_um=float(np.sqrt(np.mean(e[m] ** 2))),
        rmse_detrended_um=float(np.sqrt(np.mean(res**2))),
        median_abs_um=float(np.median(np.abs(res))),
        p99_abs_um=float(np.percentile(np.abs(res), 99)),
        plane_tilt_urad=float(np.hypot(coef[0], coef[1]) * 1e3),
        offset_um=float(coef[2]),
    )


def pearson(a: F32, b: F32, use: BoolArray) -> float:
    """Pearson correlation of two maps over ``use`` (finite pixels only).

    NaN where it is undefined: fewer than two pixels, or either map constant there
    (a uniform-gloss truth; ``residual_gradient`` measures that case).
    """
    m = use & np.isfinite(a) & np.isfinite(b)
    x, y = a[m].astype(np.float64), b[m].astype(np.float64)
    if x.size < 2 or np.ptp(x) == 0.0 or np.ptp(y) == 0.0:
        return float("nan")
    return float(np.corrcoef(x, y)[0, 1])


def residual_gradient(gloss: F32, use: BoolArray, grid: GridSpec) -> float:
    """Range of the best-fit plane of ``gloss`` over the used pixels, relative to its mean.

    0.01 = a 1 % ramp across the tile: the issue's measure of an uncorrected
    off-centre fall-off on a uniform-gloss painting.
    """
    m = use & np.isfinite(gloss)
    xs, ys = grid.centres()
    gx, gy = np.meshgrid(xs, ys)
    a = np.column_stack([gx[m], gy[m], np.ones(int(m.sum()))])
    coef, *_ = np.linalg.lstsq(a, gloss[m].astype(np.float64), rcond=None)
    plane = a @ coef
    return float((plane.max() - plane.min()) / plane.mean())
