"""The gloss step of one tile: geometry, corrected gloss, masks and infill, on the height grid.

``tile_gloss`` is called by ``tile_pipeline.reconstruct_tile`` once the tile's
height is known; it follows docs/reconstruction.md (gloss section) in order.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from processing.reconstruct.geometry import TileGeometry
from processing.reconstruct.gloss import (
    gloss_geometry,
    gloss_on_grid,
    hsl_lightness,
    normals_from_slopes,
    surface_normals,
    surface_slopes,
)
from processing.reconstruct.gloss_denoise import lee_denoise, relative_noise
from processing.reconstruct.height import FrameSource, HeightResult
from processing.reconstruct.height_grid import FULL_PIXEL_MM, GridSpec, sample_camera_map
from processing.reconstruct.infill import local_max_infill, poisson_infill
from processing.reconstruct.masks import (
    cut_lobe_mask,
    horizon_mask,
    normal_detail_rad,
    normal_mask,
    smooth_height,
)
from processing.reconstruct.options import ProcessOptions
from processing.reconstruct.photometric_normals import (
    CALIBRATION_SIGMA_MM,
    brightest_channel,
    fused_slope_x,
    light_directions,
    panel_irradiance_vectors,
    unpolarised_part,
)
from processing.reconstruct.threads import run_strips
from processing.virtual_rig.rig import CameraModel

F32 = npt.NDArray[np.float32]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class TileGloss:
    """One tile's gloss maps, (rows, cols) on the height grid.

    ``gloss`` after infill (relative units), ``gloss_uninfilled`` before (NaN
    where not measured), both denoised (``gloss_denoise``) when the option is on;
    ``gloss_per_pixel`` the corrected gloss before denoise and infill (NaN where not
    measured; the same array as ``gloss_uninfilled`` when the denoise is off);
    ``mask_infilled`` every pixel whose gloss was infilled
    (normal, shadow, mirror lobe off the panel, lobe cut by an unresolved
    normal, correction undefined).
    """

    gloss: F32
    gloss_uninfilled: F32
    gloss_per_pixel: F32
    mask_normal: BoolArray
    mask_shadow: BoolArray
    mask_infilled: BoolArray


def tile_gloss(
    frames: FrameSource,
    polarizer_angles: tuple[float, ...],
    height: HeightResult,
    geo: TileGeometry,
    grid: GridSpec,
    *,
    black_level_dn: float,
    gain_e_per_dn: float,
    design_path_mm: float,
    options: ProcessOptions,
    saturation_dn: float | None = None,
) -> TileGloss:
    """Corrected, masked and infilled gloss of one tile.

    Parameters
    ----------
    frames : callable name → raw uint16 frame; ``gloss_pol0``, ``gloss_pol90`` (and
        ``gloss_pol45`` if in ``polarizer_angles``) are read, and ``left_color`` with
        ``options.photometric_normals``
    polarizer_angles : gloss frames present, degrees (0 and 90 are required by the caller)
    height : the tile's height on ``grid`` (µm, NaN where not measured)
    geo, grid : the tile's cameras at its stage position, and the 25 µm (or preset) grid
    black_level_dn : sensor black level, DN
    gain_e_per_dn : sensor gain, e⁻/DN (the shading ratio's shot noise)
    design_path_mm : the design's panel → painting → camera path length, mm (paper's e)
    options : the reconstruction settings used here (smoothing, masks, correction,
        denoise, infill)
    saturation_dn : sensor saturation, DN (a clipped gloss or colour sample gives the
        photometric ratio nothing: the heights' slope is kept there; None: not checked)
    """
    opts = options
    pixel_mm = grid.pixel_mm
    # Per-pixel height noise (~20 µm over 25 µm) would cast false horizons, and moves the
    # point where the gloss camera is read by ~1 px (z error × tan 56°); shadows are cast
    # by relief far wider than 0.1 mm, so both use lightly smoothed heights.
    z_light = smooth_height(height.z_um, sigma_px=opts.shadow_smoothing_mm / pixel_mm)
    if opts.threads > 1:  # the two horizon tests are independent (NumPy releases the GIL)
        with ThreadPoolExecutor(max_workers=2) as pool:
            hidden = pool.submit(horizon_mask, z_light, grid, geo.gloss.centre)
            m_shadow = horizon_mask(z_light, grid, geo.panel.centre_mm)
            m_shadow |= hidden.result()
    else:
        m_shadow = horizon_mask(z_light, grid, geo.panel.centre_mm)
        m_shadow |= horizon_mask(z_light, grid, geo.gloss.centre)  # hidden from the camera
    z_smooth = smooth_height(height.z_um, sigma_px=opts.normal_smoothing_mm / pixel_mm)
    slope_x, slope_y = surface_slopes(z_smooth, pixel_mm)
    del z_smooth
    if opts.photometric_normals:
        slope_x = _photometric_slope_x(
            frames,
            geo,
            grid,
            z_light,
            slope_x,
            slope_y,
            height.valid & ~m_shadow,
            black_level_dn=black_level_dn,
            gain_e_per_dn=gain_e_per_dn,
            threads=opts.threads,
            with_45=45.0 in polarizer_angles,
            saturation_dn=saturation_dn,
        )
    normals = normals_from_slopes(slope_x, slope_y, threads=opts.threads)
    del slope_x, slope_y
    gg = gloss_geometry(
        geo,
        grid,
        z_light,
        normals,
        roughness_alpha=opts.roughness_alpha,
        block_rows=32,  # rows per threaded block (chunks inside stay cache-sized)
        threads=opts.threads,
    )
    lightness = {
        a: _lightness(frames(f"gloss_pol{a:g}"), black_level_dn, opts.threads)
        for a in polarizer_angles
        if a in (0.0, 45.0, 90.0)
    }
    gloss = gloss_on_grid(
        lightness,
        geo,
        grid,
        z_light,
        gg,
        design_path_mm=design_path_mm,
        correction=opts.gloss_correction,
        threads=opts.threads,
    )
    del lightness
    m_normal = normal_mask(normals, height.plane.normal, threshold_deg=opts.normal_threshold_deg)
    normal_uncertainty = normal_detail_rad(
        normals,
        surface_normals(z_light, pixel_mm, threads=opts.threads),
        sigma_px=max(1.0, opts.cut_lobe_radius_mm / pixel_mm),
        threads=opts.threads,
    )
    del normals, z_light
    masked = m_normal | m_shadow | ~gg.on_panel | ~np.isfinite(gloss)  # NaN: lobe off the panel
    cut = cut_lobe_mask(
        gloss,
        ~masked,
        radius_px=opts.cut_lobe_radius_mm / pixel_mm,
        ratio=opts.cut_lobe_ratio,
        edge_margin_rad=gg.edge_margin_rad,
        normal_uncertainty_rad=normal_uncertainty,
    )
    gloss[cut] = np.nan  # not measured, like a lobe off the panel
    masked |= cut
    per_pixel = gloss
    if opts.gloss_denoise_mm is not None:
        # Each pixel's error is its normal's (unresolved relief), fine-scale: averaged
        # over the normals' own resolution, edges kept (gloss_denoise.py).
        noise = relative_noise(
            gg.mirror_angle_rad,
            normal_uncertainty,
            refractive_index=geo.refractive_index,
            threads=opts.threads,
        )
        gloss = lee_denoise(gloss, ~masked, noise, sigma_px=opts.gloss_denoise_mm / pixel_mm)
        del noise
    del normal_uncertainty
    if opts.infill == "poisson":
        filled = poisson_infill(gloss, masked)
    else:
        radius_px = opts.infill_radius_full_px * (FULL_PIXEL_MM / pixel_mm)  # the paper's 40 px
        filled = local_max_infill(gloss, masked, radius_px=radius_px)
    return TileGloss(
        gloss=filled,
        gloss_uninfilled=gloss,
        gloss_per_pixel=per_pixel,
        mask_normal=m_normal,
        mask_shadow=m_shadow,
        mask_infilled=masked,
    )


def _photometric_slope_x(
    frames: FrameSource,
    geo: TileGeometry,
    grid: GridSpec,
    z_light: F32,
    slope_x: F32,
    slope_y: F32,
    usable: BoolArray,
    *,
    black_level_dn: float,
    gain_e_per_dn: float,
    threads: int = 1,
    with_45: bool = False,
    saturation_dn: float | None = None,
) -> F32:
    """``photometric_normals.fused_slope_x`` from the tile's 90° gloss and left colour frames.

    One channel of each frame, the brightest of the 90° frame over the tile (the
    polariser's white specular leak is the smallest share of it), is sampled at the
    grid's surface points (``z_light``). The projector is taken at the 3D cameras'
    midpoint: the calibration carries no projector pose, and the ratio's x-slope
    sensitivity changes by < 1 % for a 10 mm error of it. With ``with_45`` the 0°
    and 45° frames are sampled too and the ratio uses their diffuse part
    (``unpolarised_part``): no specular leak. With ``saturation_dn``, a grid sample
    that touches a clipped camera pixel of any frame it uses (the 90° or colour
    frame, the 0° and 45° too with ``with_45``) is NaN: the ratio is false there, and
    the pixel keeps the heights' slope.
    """
    frame90 = frames("gloss_pol90")
    color = frames("left_color")
    if frame90.ndim != 3 or color.ndim != 3:
        return slope_x  # hsl_lightness names the bad frame
    black = np.float32(black_level_dn)
    ch = brightest_channel(np.asarray(frame90[::16, ::16], np.float32).reshape(-1, 3) - black)
    z_mm = z_light * np.float32(1e-3)

    def on_grid(frame: npt.NDArray[np.uint16], cam: CameraModel, strips: int = 1) -> F32:
        img = np.empty(frame.shape[:2], np.float32)

        def strip(r0: int) -> None:
            # 64 rows of the (memory-mapped) frame at a time: no full-frame temporaries.
            raw = frame[r0 : r0 + 64, :, ch]
            out = img[r0 : r0 + 64]
            out[...] = raw
            out -= black
            if saturation_dn is not None:
                # A clipped pixel reads low (a false slope): NaN, which the remap spreads
                # to every sample it touches and fused_slope_x leaves to the heights.
                out[raw >= saturation_dn] = np.nan

        run_strips(strip, range(0, frame.shape[0], 64), strips)
        return sample_camera_map(img, cam, grid, z_mm, threads=strips)

    if threads > 1:  # the two samplings are independent (cv2 and numpy release the GIL)
        with ThreadPoolExecutor(max_workers=2) as pool:
            f_g90 = pool.submit(on_grid, frame90, geo.gloss)
            col = on_grid(color, geo.left)
            g90 = f_g90.result()
    else:
        g90, col = on_grid(frame90, geo.gloss), on_grid(color, geo.left)
    g_var = None
    if with_45:
        frame0, frame45 = frames("gloss_pol0"), frames("gloss_pol45")
        if frame0.ndim != 3 or frame45.ndim != 3:
            return slope_x  # hsl_lightness names the bad frame
        clip_dn = None if saturation_dn is None else saturation_dn - black_level_dn
        g90, g_var = unpolarised_part(
            on_grid(frame0, geo.gloss, threads),
            on_grid(frame45, geo.gloss, threads),
            g90,
            k1=geo.polarizer_k1,
            k2=geo.polarizer_k2,
            gain_e_per_dn=gain_e_per_dn,
            clip_dn=clip_dn,
        )
    projector = 0.5 * (geo.left.centre + geo.right.centre)
    corners = geo.panel.corners()
    if threads > 1:  # two independent fields (cv2 and numpy release the GIL)
        with ThreadPoolExecutor(max_workers=2) as pool:
            f_phi = pool.submit(panel_irradiance_vectors, corners, grid, z_mm)
            light = light_directions(projector, grid, z_mm)
            phi = f_phi.result()
    else:
        phi = panel_irradiance_vectors(corners, grid, z_mm)
        light = light_directions(projector, grid, z_mm)
    return fused_slope_x(
        g90,
        col,
        slope_x,
        slope_y,
        phi,
        light,
        usable,
        gain_e_per_dn=gain_e_per_dn,
        calibration_sigma_px=CALIBRATION_SIGMA_MM / grid.pixel_mm,
        gloss_var_dn2=g_var,
        threads=threads,
    )


def _lightness(frame: npt.NDArray[np.uint16], black_level_dn: float, threads: int) -> F32:
    """``hsl_lightness`` of a (memory-mapped) frame, 64 rows at a time: no full float copy."""
    if frame.ndim != 3:
        return hsl_lightness(frame, black_level_dn=black_level_dn)  # its error message
    out = np.empty(frame.shape[:2], np.float32)

    def strip(r0: int) -> None:
        out[r0 : r0 + 64] = hsl_lightness(frame[r0 : r0 + 64], black_level_dn=black_level_dn)

    run_strips(strip, range(0, frame.shape[0], 64), threads)
    return out
