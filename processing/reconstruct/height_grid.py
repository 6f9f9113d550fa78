"""The tile's regular world grid, and resampling of camera-pixel point maps onto it.

Grid pixel (r, c) has its centre at world
``(origin_x_mm + (c + 0.5) * pixel_mm, origin_y_mm + (r + 0.5) * pixel_mm)``:
rows along +y, columns along +x (``docs/tile-maps.md``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt
from scipy import ndimage

from processing.reconstruct.geometry import camera_arrays, project_xyz
from processing.reconstruct.geometry_kernels import (
    grid_uv_kernel,
    height_step_kernel,
    resample_finish_kernel,
    split_points_kernel,
)
from processing.reconstruct.smoothing import smoothed_neighbour_correlation
from processing.reconstruct.threads import run_strips
from processing.virtual_rig.rig import CameraModel

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Grid pitch at full resolution (the paper's 25 µm); a preset scales it by 1/scale.
FULL_PIXEL_MM = 0.025


@dataclass(frozen=True)
class GridSpec:
    """A regular grid on the painting plane, world mm."""

    origin_x_mm: float
    origin_y_mm: float
    pixel_mm: float
    rows: int
    cols: int

    def centres(self) -> tuple[F64, F64]:
        """World x (cols,) and y (rows,) of the pixel centres, mm."""
        x = self.origin_x_mm + (np.arange(self.cols) + 0.5) * self.pixel_mm
        y = self.origin_y_mm + (np.arange(self.rows) + 0.5) * self.pixel_mm
        return np.asarray(x, np.float64), np.asarray(y, np.float64)


#: Least share of a bilinear read's weight that must fall on measured pixels (0.5 kept
#: noisier edge pixels: gloss r on the 1/16 astronaut fell 0.982 -> 0.979).
MIN_VALID_WEIGHT = 0.75


def _seen(cam: CameraModel, x: F64, y: F64, z_mm: float, margin_px: float) -> BoolArray:
    """Which world points (x, y, z_mm) project inside ``cam``'s image, ``margin_px`` clear."""
    u, v = project_xyz(cam, x, y, z_mm)
    m = margin_px
    ok = (u >= m) & (u <= cam.width - 1 - m)
    ok &= (v >= m) & (v <= cam.height - 1 - m)
    return np.asarray(ok)


def tile_grid(
    cameras: tuple[CameraModel, ...],
    *,
    pixel_mm: float,
    margin_px: float = 8.0,
    relief_mm: float = 1.2,
    search_mm: float = 160.0,
    step_mm: float = 0.5,
) -> GridSpec:
    """The largest-area grid (greedy) inside what every camera sees, on the ``pixel_mm`` lattice.

    Parameters
    ----------
    cameras : the cameras (calibrated, at the tile's stage position)
    pixel_mm : grid pitch, mm (``FULL_PIXEL_MM / preset scale``)
    margin_px : kept clear of every image edge, camera pixels
    relief_mm : the common area must hold at z = 0 and at z = relief_mm
    search_mm : half-width of the square searched around the first camera's axis, mm
    step_mm : pitch of the coverage test, mm
    """
    o, d = cameras[0].rays(np.array([[(cameras[0].width - 1) / 2, (cameras[0].height - 1) / 2]]))
    t = -o[0, 2] / d[0, 2]
    cx, cy = float(o[0, 0] + t * d[0, 0]), float(o[0, 1] + t * d[0, 1])
    xs = cx + np.arange(-search_mm, search_mm + step_mm, step_mm)
    ys = cy + np.arange(-search_mm, search_mm + step_mm, step_mm)
    gx, gy = np.meshgrid(xs, ys)
    ok = np.ones(gx.shape, bool)
    for cam in cameras:
        for z in (0.0, relief_mm):
            ok &= _seen(cam, gx, gy, z, margin_px)
    rows, cols = np.nonzero(ok)
    if rows.size == 0:
        raise ValueError("the cameras have no common field of view")
    r0, r1, c0, c1 = rows.min(), rows.max(), cols.min(), cols.max()
    # Peel the side with the most uncovered cells until the rectangle is fully covered.
    while r0 < r1 and c0 < c1:
        box = ok[r0 : r1 + 1, c0 : c1 + 1]
        if box.all():
            break
        bad = {
            "top": int((~box[0]).sum()),
            "bottom": int((~box[-1]).sum()),
            "left": int((~box[:, 0]).sum()),
            "right": int((~box[:, -1]).sum()),
        }
        side = max(
            bad, key=lambda k: bad[k] / (box.shape[1] if k in ("top", "bottom") else box.shape[0])
        )
        if side == "top":
            r0 += 1
        elif side == "bottom":
            r1 -= 1
        elif side == "left":
            c0 += 1
        else:
            c1 -= 1
    x0, x1 = xs[c0], xs[c1]
    y0, y1 = ys[r0], ys[r1]
    k0, j0 = math.ceil(x0 / pixel_mm), math.ceil(y0 / pixel_mm)
    k1, j1 = math.floor(x1 / pixel_mm), math.floor(y1 / pixel_mm)
    return GridSpec(k0 * pixel_mm, j0 * pixel_mm, pixel_mm, max(0, j1 - j0), max(0, k1 - k0))


def resample_to_grid(
    points: F32,
    camera: CameraModel,
    grid: GridSpec,
    *,
    z_start_mm: float,
    iterations: int = 4,
    block_rows: int = 64,
    noise_smoothing_px: float = 0.0,
    threads: int = 1,
) -> tuple[F32, F32, F32]:
    """Heights on the grid from a camera's per-pixel point map.

    For a grid point (x, y) the surface point lies on the camera ray through
    the pixel where (x, y, z) projects; z is found by the fixed-point
    iteration ``z ← Z(project(x, y, z))`` (converges while the relief's slope
    times the camera's obliquity is below 1).

    Parameters
    ----------
    points : (H, W, 3) float32 world mm per camera pixel (NaN = not measured)
    camera : CameraModel that ``points`` belongs to
    grid : GridSpec
    z_start_mm : start height (the best-fit plane at the tile centre)

    Returns
    -------
    z_mm : (rows, cols) float32, NaN where not measured
    xy_error_mm : (rows, cols) float32, horizontal distance of the sampled point from the
        grid point (a check of the resampling, ≪ 1 grid pixel when converged)
    variance_factor : (rows, cols) float32, the factor by which the bilinear interpolation
        reduces the variance of the point map's noise: Σ w² for independent pixels; with
        ``noise_smoothing_px`` > 0 (the map's noise was Gaussian-smoothed with that σ, px,
        so neighbours correlate by ρ = exp(−1 / (4 σ²))) Σ w_i w_j ρ_ij, nearer 1
    threads : row blocks worked on at once (same result)
    """
    if iterations < 1:
        raise ValueError(f"resample_to_grid: iterations must be >= 1, got {iterations}")
    xs, ys = grid.centres()
    # NaN-aware bilinear reads (normalised by the valid neighbours' weight): a plain
    # bilinear read of a map with NaN holes blanks every grid point next to one.
    wmap, xmap, ymap, zmap = (np.empty(points.shape[:2], np.float32) for _ in range(4))
    split_points_kernel(np.asarray(points, np.float32), wmap, xmap, ymap, zmap)
    # Every row is written by one block below (no fill pass over the full-size outputs).
    z_out, err, vfac = (np.empty((grid.rows, grid.cols), np.float32) for _ in range(3))
    # Correlation of adjacent pixels' noise (0: independent, Σ w² = (1−f)² + f² per axis).
    rho = smoothed_neighbour_correlation(noise_smoothing_px)
    cam = camera_arrays(camera)

    def remap(a: F32, u: F32, v: F32) -> F32:
        return np.asarray(
            cv2.remap(a, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        )

    def block(r0: int) -> None:
        r1 = min(grid.rows, r0 + block_rows)
        shape = (r1 - r0, grid.cols)
        z = np.full(shape, z_start_mm, np.float64)
        zs = z_out[r0:r1]
        u, v = np.empty(shape, np.float32), np.empty(shape, np.float32)
        grid_uv_kernel(*cam, xs, ys[r0:r1], z, u, v)
        for i in range(iterations):
            wsum = remap(wmap, u, v)
            # The read heights, z where they are NaN, and (but after the last) the next pixels.
            height_step_kernel(
                *cam,
                xs,
                ys[r0:r1],
                remap(zmap, u, v),
                wsum,
                MIN_VALID_WEIGHT,
                zs,
                z,
                u,
                v,
                i + 1 < iterations,
            )
        # The last iteration's pixel (u, v), its weight and height (zs) are the result.
        resample_finish_kernel(
            xs, ys[r0:r1], u, v, remap(xmap, u, v), remap(ymap, u, v), wsum, MIN_VALID_WEIGHT,
            np.float32(1 - rho), err[r0:r1], vfac[r0:r1],
        )  # fmt: skip

    run_strips(block, range(0, grid.rows, block_rows), threads)
    return z_out, err, vfac


NAN_BORDER = (np.nan, np.nan, np.nan, np.nan)


def sample_camera_map(
    image: npt.NDArray[np.generic],
    camera: CameraModel,
    grid: GridSpec,
    z_mm: F32,
    *,
    block_rows: int = 64,
    interpolation: int = cv2.INTER_LINEAR,
    threads: int = 1,
) -> F32:
    """Sample a camera image at the camera's projections of the grid's surface points.

    Parameters
    ----------
    image : (H, W) or (H, W, C) array in camera pixels (converted to float32 for sampling)
    camera : CameraModel of ``image``
    grid : GridSpec
    z_mm : (rows, cols) float32 surface height at the grid points (NaN → not sampled)
    threads : row blocks worked on at once (same result)

    Returns
    -------
    (rows, cols[, C]) float32, NaN where z is NaN or the point is outside the image
    """
    (out,) = sample_camera_maps(
        [image], camera, grid, z_mm, block_rows=block_rows, interpolation=interpolation,
        threads=threads,
    )  # fmt: skip
    return out


def sample_camera_maps(
    images: Sequence[npt.NDArray[np.generic]],
    camera: CameraModel,
    grid: GridSpec,
    z_mm: F32,
    *,
    block_rows: int = 64,
    interpolation: int = cv2.INTER_LINEAR,
    threads: int = 1,
) -> list[F32]:
    """``sample_camera_map`` of several images of one camera, projecting the grid once.

    Each image is remapped on its own (not as one multi-channel stack), so every
    result is bit for bit that of ``sample_camera_map`` on that image.

    Parameters
    ----------
    images : (H, W) or (H, W, C) arrays of ``camera``, each its own size and channels
    camera, grid, z_mm, block_rows, interpolation, threads : as for ``sample_camera_map``

    Returns
    -------
    one (rows, cols[, C]) float32 map per image, in their order
    """
    xs, ys = grid.centres()
    srcs = [np.asarray(image, np.float32) for image in images]
    outs = [np.empty((grid.rows, grid.cols, *src.shape[2:]), np.float32) for src in srcs]
    cam = camera_arrays(camera)
    zf = np.asarray(z_mm)
    if zf.dtype not in (np.float32, np.float64):
        zf = zf.astype(np.float64)
    if zf.shape != (grid.rows, grid.cols):  # the kernel does not check its indices
        raise ValueError(f"sample_camera_map: z_mm is {zf.shape}, the grid {grid.rows, grid.cols}")

    def block(r0: int) -> None:
        r1 = min(grid.rows, r0 + block_rows)
        u = np.empty((r1 - r0, grid.cols), np.float32)
        v = np.empty_like(u)
        grid_uv_kernel(*cam, xs, ys[r0:r1], zf[r0:r1], u, v)
        bad = ~np.isfinite(zf[r0:r1])
        for src, out in zip(srcs, outs, strict=True):
            # One NaN per channel: a scalar border is (NaN, 0, 0, 0) to OpenCV.
            s = cv2.remap(
                src, u, v, interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=NAN_BORDER
            )
            s = np.asarray(s, np.float32)
            s[bad] = np.nan
            out[r0:r1] = s

    run_strips(block, range(0, grid.rows, block_rows), threads)
    return outs


def fill_flagged_holes(z: F32, holes: BoolArray, *, crop_below: float = 0.02) -> F32:
    """Fill the flagged pixels with the nearest measured value, then one smoothing pass.

    Only pixels in ``holes`` change; the caller keeps them flagged (valid = 0).
    With fewer than ``crop_below`` of the pixels unknown (a tile: ~0.01 %) the
    nearest values are found in a window around each cluster of unknown pixels,
    grown until every unknown pixel's nearest measured one is inside it, so the
    values are those of the whole-map transform (2 s less on a full tile).

    Parameters
    ----------
    z : (rows, cols) float32 (NaN allowed anywhere)
    holes : (rows, cols) bool, the pixels to fill
    """
    known = np.isfinite(z) & ~holes
    if not known.any() or not holes.any():
        return z.copy()
    if np.count_nonzero(~known) > crop_below * z.size:
        return _fill_window(z, holes, known)
    out = z.copy()
    h, w = z.shape
    # Clusters of unknown pixels, merged where their 5 × 5 smoothing windows touch.
    near = cv2.dilate((~known).view(np.uint8), np.ones((5, 5), np.uint8))
    _, _, stats, _ = cv2.connectedComponentsWithStats(near, connectivity=8)
    for c0, r0, bw, bh, _ in stats[1:]:
        r1, c1 = r0 + bh, c0 + bw
        m = 8
        while True:
            a0, a1, b0, b1 = max(0, r0 - m), min(h, r1 + m), max(0, c0 - m), min(w, c1 + m)
            win = (slice(a0, a1), slice(b0, b1))
            dist = ndimage.distance_transform_edt(~known[win])
            # Each unknown pixel of the cluster must be nearer its measured pixel than any
            # pixel past a window side that is not the map's edge.
            inner = ~known[r0:r1, c0:c1]
            d = dist[r0 - a0 : r1 - a0, c0 - b0 : c1 - b0][inner]
            rr, cc = np.nonzero(inner)
            room = np.full(d.shape, np.inf)
            if a0 > 0:
                room = np.minimum(room, rr + r0 - a0)
            if a1 < h:
                room = np.minimum(room, a1 - 1 - (rr + r0))
            if b0 > 0:
                room = np.minimum(room, cc + c0 - b0)
            if b1 < w:
                room = np.minimum(room, b1 - 1 - (cc + c0))
            if (d <= room).all() or (a0, a1, b0, b1) == (0, h, 0, w):
                break
            m *= 2
        filled = _fill_window(z[win], holes[win], known[win])
        sel = holes[r0:r1, c0:c1]
        out[r0:r1, c0:c1][sel] = filled[r0 - a0 : r1 - a0, c0 - b0 : c1 - b0][sel]
    return out


def _fill_window(z: F32, holes: BoolArray, known: BoolArray) -> F32:
    """``fill_flagged_holes`` on a whole map (or window): nearest known value, 5 × 5 mean."""
    idx = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
    nearest = z[idx[0], idx[1]]
    smooth = cv2.blur(nearest, (5, 5))
    out = z.copy()
    out[holes] = smooth[holes]
    return out
