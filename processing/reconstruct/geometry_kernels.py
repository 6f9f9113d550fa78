"""Compiled kernels of the camera model: projection, ray undistortion, triangulation, resampling.

Each is the NumPy form it replaced (``geometry.project_xyz``, ``geometry.ray_directions``,
``triangulate.triangulate_pixels``, ``height_grid.resample_to_grid`` and
``sample_camera_map``) operation by operation, so it returns the same bits; the tests
(``tests/reconstruct/test_geometry_kernels.py``, ``test_height_grid_kernels.py``)
hold those NumPy forms. All of them live in this one file because Numba's cache
does not see changes in a called kernel defined in another file (nor in globals):
a kernel calling ``_project_point`` from elsewhere would keep stale code.

Camera parameters come as float64 arrays ``r`` (3, 3), ``t`` (3,), ``k`` (3, 3) and
``dist`` (k1, k2, p1, p2, k3) (``geometry.camera_arrays``).
"""

from __future__ import annotations

import math

import numpy as np

from processing.reconstruct.jit import kernel

#: Points per block of the kernels' fixed-point loops: the loop over the points of a block
#: is innermost and branch-free (LLVM vectorises it); one point per outer iteration with
#: the undistortion steps inside was not vectorised (no faster than NumPy).
BLOCK = 256


@kernel
def _projection(r, t, k, dist):  # type: ignore[no-untyped-def]
    # The projection's 22 parameters as one tuple of floats: values, not loads from the
    # arrays, which a loop's stores to its outputs might alias (no vectorisation then).
    return (
        r[0, 0], r[0, 1], r[0, 2], r[1, 0], r[1, 1], r[1, 2], r[2, 0], r[2, 1], r[2, 2],
        t[0], t[1], t[2], k[0, 0], k[0, 1], k[0, 2], k[1, 1], k[1, 2],
        dist[0], dist[1], dist[2], dist[3], dist[4],
    )  # fmt: skip


@kernel
def _project_point(c, a, b, z):  # type: ignore[no-untyped-def]
    # Pixel (u, v) of world point (a, b, z) with _projection's parameters c: NumPy's former
    # chunked form operation by operation (same bits).
    (r00, r01, r02, r10, r11, r12, r20, r21, r22, t0, t1, t2) = c[:12]
    (k00, k01, k02, k11, k12, k1, k2, p1, p2, k3) = c[12:]
    iz = 1.0 / (r20 * a + r21 * b + r22 * z + t2)
    xn = (r00 * a + r01 * b + r02 * z + t0) * iz
    yn = (r10 * a + r11 * b + r12 * z + t1) * iz
    x2, y2, xy = xn * xn, yn * yn, xn * yn
    r2 = x2 + y2
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = xn * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x2)
    yd = yn * radial + p1 * (r2 + 2.0 * y2) + 2.0 * p2 * xy
    return k00 * xd + k01 * yd + k02, k11 * yd + k12


@kernel
def project_kernel(r, t, k, dist, x, y, z, u, v):  # type: ignore[no-untyped-def]
    c = _projection(r, t, k, dist)
    for i in range(x.size):
        u[i], v[i] = _project_point(c, x[i], y[i], z[i])


@kernel
def _ray_block(r, k, dist, iterations, u, v, i0, m, xd, yd, xn, yn, dx, dy, dz, o0):  # type: ignore[no-untyped-def]
    # Directions of points i0 .. i0+m-1 of (u, v) into dx, dy, dz at o0 ..; xd .. yn are
    # scratch of BLOCK. NumPy's former chunked form operation by operation (same bits).
    # Parameters in locals: loads from the arrays after stores to the (possibly aliasing)
    # scratch kept the loops from vectorising (rays 25 % slower).
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    k00, k01, k02, k11, k12 = k[0, 0], k[0, 1], k[0, 2], k[1, 1], k[1, 2]
    r00, r01, r02, r10, r11, r12 = r[0, 0], r[0, 1], r[0, 2], r[1, 0], r[1, 1], r[1, 2]
    r20, r21, r22 = r[2, 0], r[2, 1], r[2, 2]
    for j in range(m):
        yd[j] = (v[i0 + j] - k12) / k11
        xd[j] = (u[i0 + j] - k02 - k01 * yd[j]) / k00
        xn[j] = xd[j]
        yn[j] = yd[j]
    for _ in range(iterations):
        for j in range(m):
            x, y = xn[j], yn[j]
            x2, y2, xy = x * x, y * y, x * y
            r2 = x2 + y2
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            xn[j] = (xd[j] - (2.0 * p1 * xy + p2 * (r2 + 2.0 * x2))) / radial
            yn[j] = (yd[j] - (p1 * (r2 + 2.0 * y2) + 2.0 * p2 * xy)) / radial
    for j in range(m):
        x, y = xn[j], yn[j]
        inv = 1.0 / np.sqrt(x * x + y * y + 1.0)
        # R^T (x_n, y_n, 1), normalised
        dx[o0 + j] = (r00 * x + r10 * y + r20) * inv
        dy[o0 + j] = (r01 * x + r11 * y + r21) * inv
        dz[o0 + j] = (r02 * x + r12 * y + r22) * inv


@kernel
def rays_kernel(r, k, dist, iterations, u, v, dx, dy, dz):  # type: ignore[no-untyped-def]
    xd, yd = np.empty(BLOCK), np.empty(BLOCK)
    xn, yn = np.empty(BLOCK), np.empty(BLOCK)
    n = u.size
    for i0 in range(0, n, BLOCK):
        m = min(BLOCK, n - i0)
        _ray_block(r, k, dist, iterations, u, v, i0, m, xd, yd, xn, yn, dx, dy, dz, i0)


@kernel
def triangulate_kernel(rl, kl, dl, rr, kr, dr, o1, o2, w0, on_left, lu, lv, ru, rv, x, y, z, gap):  # type: ignore[no-untyped-def]
    # Both rays of a block of BLOCK points, then the closest points: NumPy's former
    # chunked form operation by operation (same bits).
    s1, s2, s3, s4 = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
    ax, ay, az = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
    cx, cy, cz = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
    w00, w01, w02 = w0[0], w0[1], w0[2]
    o1x, o1y, o1z, o2x, o2y, o2z = o1[0], o1[1], o1[2], o2[0], o2[1], o2[2]
    n = lu.size
    for i0 in range(0, n, BLOCK):
        m = min(BLOCK, n - i0)
        _ray_block(rl, kl, dl, 8, lu, lv, i0, m, s1, s2, s3, s4, ax, ay, az, 0)
        _ray_block(rr, kr, dr, 8, ru, rv, i0, m, s1, s2, s3, s4, cx, cy, cz, 0)
        for j in range(m):
            b = ax[j] * cx[j] + ay[j] * cy[j] + az[j] * cz[j]
            d = ax[j] * w00 + ay[j] * w01 + az[j] * w02
            e = cx[j] * w00 + cy[j] * w01 + cz[j] * w02
            den = 1.0 - b * b
            inv = 1.0 / (1e-12 if den < 1e-12 else den)  # unit directions; NaN stays NaN
            s = (b * e - d) * inv
            t = (e - b * d) * inv
            p1x, p2x = o1x + s * ax[j], o2x + t * cx[j]
            p1y, p2y = o1y + s * ay[j], o2y + t * cy[j]
            p1z, p2z = o1z + s * az[j], o2z + t * cz[j]
            if on_left:
                x[i0 + j], y[i0 + j], z[i0 + j] = p1x, p1y, p1z
            else:
                x[i0 + j] = 0.5 * (p1x + p2x)
                y[i0 + j] = 0.5 * (p1y + p2y)
                z[i0 + j] = 0.5 * (p1z + p2z)
            qx, qy, qz = p1x - p2x, p1y - p2y, p1z - p2z
            gap[i0 + j] = np.sqrt(qx * qx + qy * qy + qz * qz)


_BIG = float(np.finfo(np.float64).max)


@kernel
def _grid_uv(c, x, y, z):  # type: ignore[no-untyped-def]
    # float32 pixel of grid point (x, y, z): as project_xyz(...).astype(np.float32), z as
    # np.nan_to_num(z.astype(np.float64), nan=0.0) (±inf → ±the largest float64).
    zz = float(z)
    zz = 0.0 if np.isnan(zz) else zz
    zz = _BIG if zz > _BIG else zz
    zz = -_BIG if zz < -_BIG else zz
    u, v = _project_point(c, x, y, zz)
    return np.float32(u), np.float32(v)


@kernel
def grid_uv_kernel(r, t, k, dist, xs, ys, z, u, v):  # type: ignore[no-untyped-def]
    # u, v (rows, cols) float32 of grid columns xs, rows ys, heights z (rows, cols).
    c = _projection(r, t, k, dist)
    for i in range(ys.size):
        for j in range(xs.size):
            u[i, j], v[i, j] = _grid_uv(c, xs[j], ys[i], z[i, j])


@kernel
def height_step_kernel(r, t, k, dist, xs, ys, s, wsum, min_weight, zs, z, u, v, project):  # type: ignore[no-untyped-def]
    # One fixed-point step of resample_to_grid: zs = the NaN-aware read s / wsum (NaN under
    # min_weight), z = zs where finite, then (if ``project``) u, v of the new z.
    nan, lo = np.float32(np.nan), np.float32(min_weight)
    c = _projection(r, t, k, dist)
    for i in range(ys.size):
        for j in range(xs.size):
            w = wsum[i, j]
            q = s[i, j] / w if w >= lo else nan
            zs[i, j] = q
            z[i, j] = np.float64(q) if np.isfinite(q) else z[i, j]
        if project:
            for j in range(xs.size):
                u[i, j], v[i, j] = _grid_uv(c, xs[j], ys[i], z[i, j])


@kernel
def resample_finish_kernel(xs, ys, u, v, sx, sy, wsum, min_weight, one_minus_rho, err, vfac):  # type: ignore[no-untyped-def]
    # err = |read (x, y) − grid (x, y)|, vfac = Σ w² of the bilinear stencil (float32 as
    # NumPy's float32 arithmetic with the float scalars cast to float32).
    nan = np.float32(np.nan)
    one, two, lo = np.float32(1.0), np.float32(2.0), np.float32(min_weight)
    for i in range(ys.size):
        for j in range(xs.size):
            w = wsum[i, j]
            ex = sx[i, j] / w if w >= lo else nan
            ey = sy[i, j] / w if w >= lo else nan
            err[i, j] = np.float32(math.hypot(np.float64(ex) - xs[j], np.float64(ey) - ys[i]))
            # Σ w² of the full 2 × 2 stencil; with a missing neighbour the renormalised
            # weights give a slightly larger variance, not modelled.
            fu = u[i, j] - np.float32(np.floor(u[i, j]))
            fv = v[i, j] - np.float32(np.floor(v[i, j]))
            vfac[i, j] = (one - two * fu * (one - fu) * one_minus_rho) * (
                one - two * fv * (one - fv) * one_minus_rho
            )


_BIG32 = np.float32(np.finfo(np.float32).max)


@kernel
def _nan_to_num32(a):  # type: ignore[no-untyped-def]
    # np.nan_to_num(a, nan=0.0) of a float32: NaN → 0, ±inf → ±the largest float32.
    a = np.float32(0.0) if np.isnan(a) else a
    a = _BIG32 if a > _BIG32 else a
    return -_BIG32 if a < -_BIG32 else a


@kernel
def split_points_kernel(points, wmap, xmap, ymap, zmap):  # type: ignore[no-untyped-def]
    # One pass over an (H, W, 3) float32 point map: wmap = isfinite(z) as float32 and
    # the x, y, z maps through np.nan_to_num(..., nan=0.0).
    one, zero = np.float32(1.0), np.float32(0.0)
    for i in range(points.shape[0]):
        for j in range(points.shape[1]):
            wmap[i, j] = one if np.isfinite(points[i, j, 2]) else zero
            xmap[i, j] = _nan_to_num32(points[i, j, 0])
            ymap[i, j] = _nan_to_num32(points[i, j, 1])
            zmap[i, j] = _nan_to_num32(points[i, j, 2])
