"""The compiled geometry kernels return their former NumPy forms' values bit for bit.

The references below are the chunked NumPy code the kernels replaced (same
operations in the same order); inputs include NaN, infinities, points off the
image, sizes that are not a multiple of the kernels' block and broadcasting.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import numpy.typing as npt
import pytest

from processing.reconstruct.geometry import camera_arrays, project_xyz, ray_directions
from processing.reconstruct.geometry_kernels import BLOCK
from processing.reconstruct.triangulate import triangulate_pixels
from processing.virtual_rig import Rig, perturbed_rig
from processing.virtual_rig.rig import CameraModel

F64 = npt.NDArray[np.float64]

# The inputs hold NaN, ±inf and 1e300 on purpose: NumPy's warnings about them are expected.
pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


@pytest.fixture(scope="module")
def rig() -> Rig:
    """The as-built rig at 1/16 (lens distortion and pose errors included)."""
    return perturbed_rig("sixteenth", seed=1)


def _project_reference(cam: CameraModel, x: F64, y: F64, z: F64) -> tuple[F64, F64]:
    r, t, k = cam.R, cam.t, cam.K
    k1, k2, p1, p2, k3 = (float(c) for c in cam.dist)
    iz = 1.0 / (r[2, 0] * x + r[2, 1] * y + r[2, 2] * z + t[2])
    xn = (r[0, 0] * x + r[0, 1] * y + r[0, 2] * z + t[0]) * iz
    yn = (r[1, 0] * x + r[1, 1] * y + r[1, 2] * z + t[1]) * iz
    x2, y2, xy = xn * xn, yn * yn, xn * yn
    r2 = x2 + y2
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = xn * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x2)
    yd = yn * radial + p1 * (r2 + 2.0 * y2) + 2.0 * p2 * xy
    return k[0, 0] * xd + k[0, 1] * yd + k[0, 2], k[1, 1] * yd + k[1, 2]


def _rays_reference(cam: CameraModel, u: F64, v: F64, iterations: int = 8) -> list[F64]:
    r, k = cam.R, cam.K
    k1, k2, p1, p2, k3 = (float(c) for c in cam.dist)
    yd = (v - k[1, 2]) / k[1, 1]
    xd = (u - k[0, 2] - k[0, 1] * yd) / k[0, 0]
    xn, yn = xd.copy(), yd.copy()
    for _ in range(iterations):
        x2, y2, xy = xn * xn, yn * yn, xn * yn
        r2 = x2 + y2
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xn = (xd - (2.0 * p1 * xy + p2 * (r2 + 2.0 * x2))) / radial
        yn = (yd - (p1 * (r2 + 2.0 * y2) + 2.0 * p2 * xy)) / radial
    inv = 1.0 / np.sqrt(xn * xn + yn * yn + 1.0)
    return [(r[0, j] * xn + r[1, j] * yn + r[2, j]) * inv for j in range(3)]


def _triangulate_reference(
    left: CameraModel, right: CameraModel, lu: F64, lv: F64, ru: F64, rv: F64, on_left: bool
) -> list[F64]:
    o1, o2 = left.centre, right.centre
    w0 = o1 - o2
    a = _rays_reference(left, lu, lv)
    c = _rays_reference(right, ru, rv)
    b = a[0] * c[0] + a[1] * c[1] + a[2] * c[2]
    d = a[0] * w0[0] + a[1] * w0[1] + a[2] * w0[2]
    e = c[0] * w0[0] + c[1] * w0[1] + c[2] * w0[2]
    inv = 1.0 / np.maximum(1.0 - b * b, 1e-12)
    s = (b * e - d) * inv
    t = (e - b * d) * inv
    out, gap2 = [], np.zeros_like(s)
    for j in range(3):
        p1 = o1[j] + s * a[j]
        p2 = o2[j] + t * c[j]
        out.append(p1 if on_left else 0.5 * (p1 + p2))
        gap2 += (p1 - p2) ** 2
    return [*out, np.sqrt(gap2)]


def _same(a: F64, b: F64) -> bool:
    """Same shape, dtype and bytes (NaN payloads included)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _pixels(cam: CameraModel, n: int, seed: int) -> tuple[F64, F64]:
    """Pixels over and past the image, with NaN, ±inf and the corners."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-50, cam.width + 50, n)
    v = rng.uniform(-50, cam.height + 50, n)
    u[:7] = [np.nan, 0.0, np.inf, -np.inf, 0.0, cam.width - 1, 1e300]
    v[:7] = [0.0, np.nan, 0.0, np.inf, 0.0, cam.height - 1, -1e300]
    return u, v


@pytest.mark.parametrize("n", [0, 1, BLOCK - 1, BLOCK, BLOCK + 1, 10 * BLOCK + 37, 100_003])
def test_ray_directions_is_the_numpy_form_bit_for_bit(rig: Rig, n: int) -> None:
    for cam in (rig.cam_left, rig.cam_right, rig.cam_gloss):
        u, v = _pixels(cam, max(n, 7), n)
        u, v = u[:n], v[:n]
        got = ray_directions(cam, u, v)
        want = _rays_reference(cam, u, v)
        assert all(_same(g, w) for g, w in zip(got, want, strict=True))


def test_ray_directions_keeps_shapes_broadcasts_and_iterations(rig: Rig) -> None:
    cam = rig.cam_left
    u, v = _pixels(cam, 600, 5)
    u2, v2 = u.reshape(20, 30), v.reshape(20, 30)
    got = ray_directions(cam, u2.astype(np.float32), v2[:1])  # float32 u, one row of v
    ub, vb = np.broadcast_arrays(u2.astype(np.float32).astype(np.float64), v2[:1])
    want = _rays_reference(cam, ub, vb)
    assert all(_same(g, w) for g, w in zip(got, want, strict=True))
    got3 = ray_directions(cam, u, v, iterations=3)
    assert all(_same(g, w) for g, w in zip(got3, _rays_reference(cam, u, v, 3), strict=True))


@pytest.mark.parametrize("n", [0, 1, 257, 100_003])
def test_project_xyz_is_the_numpy_form_bit_for_bit(rig: Rig, n: int) -> None:
    rng = np.random.default_rng(n)
    x, y = rng.uniform(-120, 120, n), rng.uniform(-80, 80, n)
    z = rng.uniform(-2, 3, n)
    if n:
        x[0], y[-1], z[n // 2] = np.nan, np.inf, -np.inf
    for cam in (rig.cam_left, rig.cam_right, rig.cam_gloss):
        got = project_xyz(cam, x, y, z)
        want = _project_reference(cam, x, y, z)
        assert _same(got[0], want[0]) and _same(got[1], want[1])


def test_project_xyz_broadcasts_a_scalar_height_and_2d_grids(rig: Rig) -> None:
    gx, gy = np.meshgrid(np.linspace(-60, 60, 301), np.linspace(-40, 40, 77))
    cam = rig.cam_gloss
    u, v = project_xyz(cam, gx, gy, 1.25)
    wu, wv = _project_reference(cam, gx, gy, np.full(gx.shape, 1.25))
    assert u.shape == gx.shape and _same(u, wu) and _same(v, wv)


@pytest.mark.parametrize("point", ["midpoint", "left"])
@pytest.mark.parametrize("n", [0, 1, BLOCK + 3, 50_001])
def test_triangulate_pixels_is_the_numpy_form_bit_for_bit(rig: Rig, point: str, n: int) -> None:
    left, right = rig.cam_left, rig.cam_right
    lu, lv = _pixels(left, max(n, 7), n + 1)
    rng = np.random.default_rng(n + 2)
    ru, rv = lu + rng.normal(0.0, 3.0, lu.size), lv + rng.normal(0.0, 3.0, lv.size)
    if n > 10:
        ru[9], rv[10] = np.nan, np.inf
        ru[8], rv[8] = lu[8], lv[8]  # the same pixel in both: nearly parallel rays
    lu, lv, ru, rv = lu[:n], lv[:n], ru[:n], rv[:n]
    got = triangulate_pixels(left, right, lu, lv, ru, rv, point=point)  # type: ignore[arg-type]
    want = _triangulate_reference(left, right, lu, lv, ru, rv, point == "left")
    assert all(_same(g, w) for g, w in zip(got, want, strict=True))


def test_triangulate_pixels_clamps_parallel_rays_as_numpy(rig: Rig) -> None:
    # One camera with itself: every pair of rays is parallel, 1 - b² hits the 1e-12 floor.
    cam = rig.cam_left
    u, v = _pixels(cam, 1000, 9)
    got = triangulate_pixels(cam, cam, u, v, u, v)
    want = _triangulate_reference(cam, cam, u, v, u, v, False)
    assert all(_same(g, w) for g, w in zip(got, want, strict=True))


def test_triangulate_pixels_refuses_arrays_of_unequal_size(rig: Rig) -> None:
    u = np.zeros(10)
    with pytest.raises(ValueError, match="one size"):
        triangulate_pixels(rig.cam_left, rig.cam_right, u, u, u, u[:9])


def test_camera_arrays_refuses_a_distortion_of_other_than_five_terms(rig: Rig) -> None:
    cam = replace(rig.cam_left, dist=np.zeros(4))
    with pytest.raises(ValueError, match="dist"):
        camera_arrays(cam)
    with pytest.raises(ValueError, match="dist"):
        ray_directions(cam, np.zeros(3), np.zeros(3))
