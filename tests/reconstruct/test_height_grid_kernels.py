"""The grid resampling's compiled steps return the former NumPy forms' values bit for bit.

``resample_to_grid`` and ``sample_camera_map`` against the NumPy code they
replaced (meshgrids, ``project_xyz``, ``cv2.remap``, NaN-aware reads), on a
camera point map with holes and a height map with NaN and infinities.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt
import pytest

from processing.reconstruct.geometry import project_xyz, ray_directions
from processing.reconstruct.height_grid import (
    MIN_VALID_WEIGHT,
    GridSpec,
    resample_to_grid,
    sample_camera_map,
    sample_camera_maps,
    tile_grid,
)
from processing.reconstruct.smoothing import smoothed_neighbour_correlation
from processing.virtual_rig import Rig, perturbed_rig
from processing.virtual_rig.rig import CameraModel

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]

# NaN and ±inf inputs on purpose: NumPy's warnings about them are expected.
pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


@pytest.fixture(scope="module")
def rig() -> Rig:
    """The as-built rig at 1/16 (lens distortion and pose errors included)."""
    return perturbed_rig("sixteenth", seed=1)


def _relief(x: F64, y: F64) -> F64:
    return 0.3 + 0.2 * np.sin(x / 3.0) * np.cos(y / 5.0)


def _point_map(cam: CameraModel, seed: int) -> F32:
    """(H, W, 3) float32 points of a relief seen by ``cam``, with holes (NaN)."""
    vv, uu = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float64)
    d = ray_directions(cam, uu, vv)
    o = cam.centre
    z = np.full(uu.shape, 0.3)
    for _ in range(6):  # the ray's crossing of z = relief(x, y)
        t = (z - o[2]) / d[2]
        z = _relief(o[0] + t * d[0], o[1] + t * d[1])
    t = (z - o[2]) / d[2]
    p = np.stack([o[0] + t * d[0], o[1] + t * d[1], z], -1).astype(np.float32)
    rng = np.random.default_rng(seed)
    p[rng.random(uu.shape) < 0.05] = np.nan  # scattered unmatched pixels
    p[40:60, 100:160] = np.nan  # a hole larger than the stencil
    p[70, 70, 0], p[71, 75, 1], p[72, 80, 2] = np.inf, -np.inf, np.inf
    return p


def _resample_reference(
    points: F32, camera: CameraModel, grid: GridSpec, z_start_mm: float, rho: float
) -> tuple[F32, F32, F32]:
    """resample_to_grid's former NumPy form on one block (all rows)."""
    xs, ys = grid.centres()
    wmap = np.isfinite(points[..., 2]).astype(np.float32)
    zmap = np.nan_to_num(np.ascontiguousarray(points[..., 2]), nan=0.0)
    xmap = np.nan_to_num(np.ascontiguousarray(points[..., 0]), nan=0.0)
    ymap = np.nan_to_num(np.ascontiguousarray(points[..., 1]), nan=0.0)

    def read(a: F32, u: F32, v: F32, wsum: F32) -> F32:
        s = cv2.remap(a, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        return np.where(wsum >= MIN_VALID_WEIGHT, s / wsum, np.float32(np.nan)).astype(np.float32)

    gx, gy = np.meshgrid(xs, ys)
    z = np.full(gx.shape, z_start_mm, np.float64)
    for _ in range(4):
        u64, v64 = project_xyz(camera, gx, gy, z)
        u, v = u64.astype(np.float32), v64.astype(np.float32)
        wsum = cv2.remap(
            wmap, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0
        )
        zs = read(zmap, u, v, wsum)
        z = np.where(np.isfinite(zs), zs, z)
    err = np.hypot(read(xmap, u, v, wsum) - gx, read(ymap, u, v, wsum) - gy).astype(np.float32)
    fu, fv = u - np.floor(u), v - np.floor(v)
    vfac = (1 - 2 * fu * (1 - fu) * (1 - rho)) * (1 - 2 * fv * (1 - fv) * (1 - rho))
    return zs, err, vfac


def _sample_reference(image: F32, camera: CameraModel, grid: GridSpec, z_mm: F32) -> F32:
    """sample_camera_map's former NumPy form on one block (all rows), bilinear."""
    xs, ys = grid.centres()
    gx, gy = np.meshgrid(xs, ys)
    z = np.nan_to_num(z_mm.astype(np.float64), nan=0.0)
    u64, v64 = project_xyz(camera, gx, gy, z)
    u, v = u64.astype(np.float32), v64.astype(np.float32)
    nan4 = (np.nan,) * 4  # every channel NaN outside (a scalar NaN fills channel 0 only)
    s = cv2.remap(image, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=nan4)
    s = np.asarray(s, np.float32)
    s[~np.isfinite(z_mm)] = np.nan
    return s


def _grid(rig: Rig) -> GridSpec:
    g = tile_grid((rig.cam_left, rig.cam_right, rig.cam_gloss), pixel_mm=0.4)
    # 15 cells past the common view on each side: grid points whose pixels leave the image.
    return GridSpec(g.origin_x_mm - 6.0, g.origin_y_mm - 6.0, g.pixel_mm, g.rows + 30, g.cols + 30)


@pytest.mark.parametrize("smoothing_px", [0.0, 1.5])
@pytest.mark.parametrize("block_rows", [7, 64])
def test_resample_to_grid_is_the_numpy_form_bit_for_bit(
    rig: Rig, smoothing_px: float, block_rows: int
) -> None:
    cam = rig.cam_left
    points = _point_map(cam, 1)
    grid = _grid(rig)
    want = _resample_reference(
        points, cam, grid, 0.25, smoothed_neighbour_correlation(smoothing_px)
    )
    got = resample_to_grid(
        points,
        cam,
        grid,
        z_start_mm=0.25,
        block_rows=block_rows,
        noise_smoothing_px=smoothing_px,
        threads=2,
    )
    assert np.isnan(want[0]).any() and np.isfinite(want[0]).mean() > 0.5  # holes and heights
    for g, w in zip(got, want, strict=True):
        assert g.dtype == np.float32 and g.shape == w.shape and g.tobytes() == w.tobytes()


@pytest.mark.parametrize("channels", [0, 2])
def test_sample_camera_map_is_the_numpy_form_bit_for_bit(rig: Rig, channels: int) -> None:
    cam = rig.cam_gloss
    grid = _grid(rig)
    rng = np.random.default_rng(4)
    shape = (cam.height, cam.width, channels) if channels else (cam.height, cam.width)
    image = rng.random(shape).astype(np.float32)
    xs, ys = grid.centres()
    z = _relief(*np.meshgrid(xs, ys)).astype(np.float32)
    z[3, :] = np.nan
    z[5, 7], z[6, 8], z[9, 9] = np.inf, -np.inf, 1e30
    got = sample_camera_map(image, cam, grid, z, block_rows=5, threads=2)
    want = _sample_reference(image, cam, grid, z)
    assert np.isfinite(want).mean() > 0.5 and np.isnan(want[3]).all()
    assert got.shape == want.shape and got.tobytes() == want.tobytes()


@pytest.mark.parametrize("channels", [0, 3])
def test_sample_camera_map_is_nan_in_every_channel_outside_the_image(
    rig: Rig, channels: int
) -> None:
    cam = rig.cam_left
    grid = _grid(rig)  # reaches past the image on every side
    shape = (cam.height, cam.width, channels) if channels else (cam.height, cam.width)
    got = sample_camera_map(
        np.ones(shape, np.float32), cam, grid, np.zeros((grid.rows, grid.cols), np.float32)
    )
    got = got.reshape(grid.rows, grid.cols, -1)
    outside = np.isnan(got[..., 0])
    assert 0.01 < outside.mean() < 0.5
    assert np.isnan(got[outside]).all()  # not (NaN, 0, 0): a color pixel is measured or not
    assert (got[~outside] == 1.0).all()


def test_sample_camera_map_refuses_a_height_map_of_another_shape(rig: Rig) -> None:
    grid = _grid(rig)
    image = np.zeros((rig.cam_gloss.height, rig.cam_gloss.width), np.float32)
    with pytest.raises(ValueError, match="z_mm is"):
        sample_camera_map(image, rig.cam_gloss, grid, np.zeros((grid.rows - 1, grid.cols)))


def test_sample_camera_maps_share_one_projection_and_keep_each_images_bits(rig: Rig) -> None:
    cam = rig.cam_gloss
    grid = _grid(rig)
    rng = np.random.default_rng(7)
    images = [
        rng.random((cam.height, cam.width)).astype(np.float32),
        rng.random((cam.height, cam.width, 3)).astype(np.float32),
        (rng.random((cam.height, cam.width)) * 4000).astype(np.uint16),
    ]
    xs, ys = grid.centres()
    z = _relief(*np.meshgrid(xs, ys)).astype(np.float32)
    z[3, :] = np.nan
    got = sample_camera_maps(images, cam, grid, z, block_rows=5, threads=2)
    assert len(got) == len(images)
    for image, g in zip(images, got, strict=True):
        want = sample_camera_map(image, cam, grid, z, block_rows=7)
        assert np.isfinite(want).mean() > 0.5 and np.isnan(want[3]).all()
        assert g.dtype == np.float32 and g.shape == want.shape
        assert g.tobytes() == want.tobytes()
