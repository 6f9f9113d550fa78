"""Gloss of one tile: raw gloss from the polarised frames, and its geometric corrections.

Following the paper (section 4): raw gloss is the HSL lightness difference of
the 0° (s) and 90° (p) polariser frames; the diffuse part, depolarised, cancels.
The specular part left is, per surface point (the virtual rig's model, and the
paper's),

    L0 − L90 ∝ ρ_s · e · f · cos 2(σ − δ) · cos⁴(field angle)

with the paper's path factor ``e = ((k + m) / (k_j + m_j))²`` and Fresnel factor
``f = (Rs − Rp)(θ_j) / (Rs − Rp)(θ_B)``, and two factors the paper leaves out:
the angle ``σ`` of the s axis (normal to the local plane of incidence) in the
filter plane, which turns across the field and with the relief, against the
polariser's calibrated zero ``δ``; and the camera's natural vignetting. With a
45° frame the polarised amplitude is measured directly (linear Stokes
parameters), which needs no model of σ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from processing.reconstruct.geometry import TileGeometry
from processing.reconstruct.height_grid import GridSpec, sample_camera_maps
from processing.reconstruct.jit import kernel
from processing.reconstruct.threads import run_strips
from processing.virtual_rig.optics import (
    fresnel_rs_rp,
    smith_g1_ggx,
)

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
Correction = Literal["none", "paper", "full"]
#: Grid rows per strip of the per-pixel steps run on the tile's threads.
STRIP_ROWS = 16
#: Least share of the nominal mirror lobe (relative to the design geometry) that
#: must reach the panel for a pixel to count as measured (0.5: the mirror direction
#: at the panel's edge); a flat tile keeps ≥ 0.58 (its far +x edge), so only relief
#: falls below.
DEFAULT_MIN_LOBE_SHARE = 0.5


def hsl_lightness(frame: npt.NDArray[np.uint16], *, black_level_dn: float) -> F32:
    """HSL lightness ``(max + min) / 2`` over RGB of a black-subtracted raw frame.

    Parameters
    ----------
    frame : (H, W, 3) uint16 raw DN
    black_level_dn : subtracted before the lightness

    Returns
    -------
    (H, W) float32, DN above black
    """
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"gloss frames are (H, W, 3), got {frame.shape}")
    # Max and min on the raw codes (by channel: a reduction over a last axis of 3 is
    # slow); subtracting the black level afterwards gives the same float32 values.
    r, g, b = frame[..., 0], frame[..., 1], frame[..., 2]
    black = np.float32(black_level_dn)
    hi = np.maximum(np.maximum(r, g), b).astype(np.float32) - black
    lo = np.minimum(np.minimum(r, g), b).astype(np.float32) - black
    return np.asarray(np.float32(0.5) * (hi + lo), np.float32)


@dataclass(frozen=True, eq=False)
class GlossGeometry:
    """Per grid point quantities of the gloss module, (rows, cols) float32 each.

    Attributes
    ----------
    mirror_angle_rad : θ_j, angle between the view ray and the local normal
    path_mm : k_j + m_j, surface → panel along the mirror ray plus surface → camera
    s_angle_rad : angle of the s axis in the filter plane, from camera y towards camera x
    cos4 : natural vignetting of the gloss camera at the point's pixel
    on_panel : the mirror ray meets the LED panel
    panel_coverage : share of a GGX lobe of the nominal roughness that sees the
        panel, times Smith masking G1(θ_v)² (1 for a mirror well inside the panel)
    edge_margin_rad : how far the normal may turn before the mirror ray leaves the
        panel: half the angle, seen from the point, between the mirror ray's hit and
        the panel's nearest edge (negative off the panel; panel seen face-on)
    reference_coverage : ``panel_coverage`` of a flat patch (z = 0, normal +z) at
        the grid's centre, the design geometry (a scalar)
    """

    mirror_angle_rad: F32
    path_mm: F32
    s_angle_rad: F32
    cos4: F32
    on_panel: BoolArray
    panel_coverage: F32
    edge_margin_rad: F32
    reference_coverage: float = 1.0

    def lobe_off_panel(self, min_lobe_share: float) -> BoolArray:
        """True where the mirror lobe is cut by the panel's edge (or misses the panel).

        Where the nominal lobe keeps less than ``min_lobe_share`` of its share at
        the design geometry, the measured value depends on the unknown local
        roughness as much as on ρ_s (a rough lobe loses less to the edge than a
        sharp one), so it cannot be corrected: the paper's premise that "the
        light source is sufficiently large to include the mirror angle for
        every surface point" fails there.
        """
        share = self.panel_coverage / np.float32(self.reference_coverage)
        return np.asarray(~self.on_panel | (share < np.float32(min_lobe_share)))

    def rows(self, rows: slice) -> GlossGeometry:
        """The same quantities on grid rows ``rows`` (views)."""
        return GlossGeometry(
            self.mirror_angle_rad[rows],
            self.path_mm[rows],
            self.s_angle_rad[rows],
            self.cos4[rows],
            self.on_panel[rows],
            self.panel_coverage[rows],
            self.edge_margin_rad[rows],
            self.reference_coverage,
        )


def surface_slopes(z_um: F32, pixel_mm: float) -> tuple[F32, F32]:
    """Slopes (dz/dx, dz/dy) of the height map (µm, rows along +y), each (rows, cols) float32."""
    gy, gx = np.gradient(z_um.astype(np.float32) * np.float32(1e-3), np.float32(pixel_mm))
    return np.asarray(gx, np.float32), np.asarray(gy, np.float32)


def normals_from_slopes(slope_x: F32, slope_y: F32, *, threads: int = 1) -> F32:
    """Unit normals (rows, cols, 3) float32 of a surface with slopes dz/dx, dz/dy (+z out).

    ``threads``: row strips worked on at once (same result).
    """
    out = np.empty((*np.shape(slope_x), 3), np.float32)

    def strip(r0: int) -> None:
        b = slice(r0, r0 + 64)
        sx, sy = slope_x[b], slope_y[b]
        inv = 1.0 / np.sqrt(sx * sx + sy * sy + 1.0)
        out[b, :, 0] = -sx * inv
        out[b, :, 1] = -sy * inv
        out[b, :, 2] = inv

    run_strips(strip, range(0, out.shape[0], 64), threads)
    return out


def surface_normals(z_um: F32, pixel_mm: float, *, threads: int = 1) -> F32:
    """Unit normals (rows, cols, 3) of the height map, world frame (+z out of the painting)."""
    return normals_from_slopes(*surface_slopes(z_um, pixel_mm), threads=threads)


def gloss_geometry(
    geometry: TileGeometry,
    grid: GridSpec,
    z_um: F32,
    normals: F32,
    *,
    roughness_alpha: float | F32 = 0.05,
    block_rows: int = 256,
    threads: int = 1,
) -> GlossGeometry:
    """Mirror angle, light path, s-axis angle and vignetting at every grid point.

    Parameters
    ----------
    geometry : TileGeometry at the tile's stage position (calibrated)
    grid : GridSpec
    z_um : (rows, cols) float32 height, µm (filled)
    normals : (rows, cols, 3) float32 unit normals (``surface_normals``, smoothed heights)
    roughness_alpha : nominal GGX roughness of varnish for the panel-coverage factor
        (a float, or a (rows, cols) map)
    block_rows, threads : grid rows per block, blocks worked on at once (same results)
    """
    cam, panel = geometry.gloss, geometry.panel
    xs, ys = grid.centres()
    shape = (grid.rows, grid.cols)
    out = GlossGeometry(
        mirror_angle_rad=np.empty(shape, np.float32),
        path_mm=np.empty(shape, np.float32),
        s_angle_rad=np.empty(shape, np.float32),
        cos4=np.empty(shape, np.float32),
        on_panel=np.empty(shape, bool),
        panel_coverage=np.empty(shape, np.float32),
        edge_margin_rad=np.empty(shape, np.float32),
        reference_coverage=_reference_coverage(geometry, grid, roughness_alpha),
    )

    def f64(a: F64) -> F64:
        return np.ascontiguousarray(a, np.float64)

    c, r_cam, corners = f64(cam.centre), f64(cam.R), f64(panel.corners())
    pc, pn, pu, pv = f64(panel.centre_mm), f64(panel.normal), f64(panel.u_axis), f64(panel.v_axis)
    half_u, half_v = float(panel.size_mm[0]) / 2, float(panel.size_mm[1]) / 2
    alpha_map = np.broadcast_to(np.asarray(roughness_alpha, np.float64), shape)

    def block(r0: int) -> None:
        _gloss_geometry_kernel(
            xs,
            ys,
            z_um,
            normals,
            alpha_map,
            r0,
            min(grid.rows, r0 + block_rows),
            c,
            r_cam,
            pc,
            pn,
            pu,
            pv,
            half_u,
            half_v,
            corners,
            out.mirror_angle_rad,
            out.path_mm,
            out.s_angle_rad,
            out.cos4,
            out.on_panel,
            out.panel_coverage,
            out.edge_margin_rad,
        )

    run_strips(block, range(0, grid.rows, block_rows), threads)
    return out


#: Grid points per block of ``_gloss_geometry_kernel``.
_BLOCK = 256
#: Rows of its scratch buffer (one row of ``_BLOCK`` per quantity: see the kernel).
_ROWS = 35


@kernel
def _corner_direction(  # type: ignore[no-untyped-def]
    cx, cy, cz, px, py, pz, vx, vy, vz, t1x, t1y, t1z, t2x, t2y, t2z, nx, ny, nz, a
):
    # One corner's slope-space direction (``_panel_coverage``'s loop body, same order).
    lx, ly, lz = cx - px, cy - py, cz - pz
    inv = 1.0 / np.sqrt(lx * lx + ly * ly + lz * lz)
    hx, hy, hz = lx * inv + vx, ly * inv + vy, lz * inv + vz
    q1 = hx * t1x + hy * t1y + hz * t1z
    q2 = hx * t2x + hy * t2y + hz * t2z
    qn = hx * nx + hy * ny + hz * nz
    q3 = a * qn
    inv = np.copysign(1.0 / np.sqrt(q1 * q1 + q2 * q2 + q3 * q3), qn)
    return q1 * inv, q2 * inv, q3 * inv


@kernel
def _gloss_geometry_kernel(  # type: ignore[no-untyped-def]
    xs,
    ys,
    z_um,
    normals,
    alpha,
    r0,
    r1,
    cam_c,
    r_cam,
    pc,
    pn,
    pu,
    pv,
    half_u,
    half_v,
    corners,
    mirror_angle,
    path_mm,
    s_angle,
    cos4,
    on_panel,
    coverage,
    edge_margin,
):
    # ``gloss_geometry`` and ``_panel_coverage`` of grid rows r0 .. r1-1, NumPy's
    # operations in NumPy's order. Blocks of _BLOCK points; every compute loop reads
    # and writes only the scratch buffer ``s`` (rows at constant offsets: no aliasing
    # for the vectoriser to check), constants are scalars, the arccos/arctan2 calls
    # have a loop of their own. ``a if a < b else b`` selects keep clip/maximum/
    # minimum's NaN propagation.
    b = _BLOCK
    s = np.empty(_ROWS * _BLOCK)
    cols = xs.shape[0]
    big = 1.7976931348623157e308  # np.nan_to_num's stand-in for ±inf
    c0_, c1_, c2_ = cam_c[0], cam_c[1], cam_c[2]
    r00, r01, r02 = r_cam[0, 0], r_cam[0, 1], r_cam[0, 2]
    r10, r11, r12 = r_cam[1, 0], r_cam[1, 1], r_cam[1, 2]
    r20, r21, r22 = r_cam[2, 0], r_cam[2, 1], r_cam[2, 2]
    pc0, pc1, pc2 = pc[0], pc[1], pc[2]
    pn0, pn1, pn2 = pn[0], pn[1], pn[2]
    pu0, pu1, pu2 = pu[0], pu[1], pu[2]
    pv0, pv1, pv2 = pv[0], pv[1], pv[2]
    k0x, k0y, k0z = corners[0, 0], corners[0, 1], corners[0, 2]
    k1x, k1y, k1z = corners[1, 0], corners[1, 1], corners[1, 2]
    k2x, k2y, k2z = corners[2, 0], corners[2, 1], corners[2, 2]
    k3x, k3y, k3z = corners[3, 0], corners[3, 1], corners[3, 2]
    for r in range(r0, r1):
        py = ys[r]
        for c0 in range(0, cols, b):
            nb = min(b, cols - c0)
            # Rows 0-5: p_x, p_z, n, α.
            for i in range(nb):
                s[i] = xs[c0 + i]
                z = float(z_um[r, c0 + i])
                z = 0.0 if math.isnan(z) else z
                z = big if z > big else z
                z = -big if z < -big else z
                s[b + i] = z * 1e-3
                s[2 * b + i] = normals[r, c0 + i, 0]
                s[3 * b + i] = normals[r, c0 + i, 1]
                s[4 * b + i] = normals[r, c0 + i, 2]
                s[5 * b + i] = alpha[r, c0 + i]
            # Rows 6-15: view, n · view, path, on panel, edge margin, cos⁴, arctan2 arguments.
            for i in range(nb):
                px, pz = s[i], s[b + i]
                nx, ny, nz = s[2 * b + i], s[3 * b + i], s[4 * b + i]
                vx, vy, vz = c0_ - px, c1_ - py, c2_ - pz
                m = np.sqrt(vx * vx + vy * vy + vz * vz)
                vx, vy, vz = vx / m, vy / m, vz / m
                ndv = nx * vx + ny * vy + nz * vz
                ndv = 1e-6 if ndv < 1e-6 else ndv
                ndv = 1.0 if ndv > 1.0 else ndv
                two = 2.0 * ndv
                rx, ry, rz = two * nx - vx, two * ny - vy, two * nz - vz
                rdn = rx * pn0 + ry * pn1 + rz * pn2
                dx, dy, dz = pc0 - px, pc1 - py, pc2 - pz
                front = rdn < -1e-9
                t = (dx * pn0 + dy * pn1 + dz * pn2) / (rdn if front else -1e-9)
                hx, hy, hz = t * rx - dx, t * ry - dy, t * rz - dz  # hit − panel centre
                mu = half_u - abs(hx * pu0 + hy * pu1 + hz * pu2)
                mv = half_v - abs(hx * pv0 + hy * pv1 + hz * pv2)
                margin = mu if (mu < mv) | math.isnan(mu) else mv
                on = front & (t > 0.0) & (margin >= 0.0)
                tt = 1e-9 if t < 1e-9 else t
                k = t if front else np.sqrt(dx * dx + dy * dy + dz * dz)
                # s axis n × view; its length does not change its angle.
                sx, sy, sz = ny * vz - nz * vy, nz * vx - nx * vz, nx * vy - ny * vx
                xc0 = -(vx * r00 + vy * r01 + vz * r02)
                xc1 = -(vx * r10 + vy * r11 + vz * r12)
                xc2 = -(vx * r20 + vy * r21 + vz * r22)
                q = xc2 * xc2
                tan2 = (xc0 * xc0 + xc1 * xc1) / (1e-12 if q < 1e-12 else q)
                s[6 * b + i], s[7 * b + i], s[8 * b + i], s[9 * b + i] = vx, vy, vz, ndv
                s[10 * b + i] = k + m
                s[11 * b + i] = 1.0 if on else 0.0
                # A normal turned by β turns the mirror ray by 2β.
                s[12 * b + i] = 0.5 * margin / tt if on else -1.0
                s[13 * b + i] = 1.0 / ((1.0 + tan2) * (1.0 + tan2))
                s[14 * b + i] = sx * r00 + sy * r01 + sz * r02
                s[15 * b + i] = sx * r10 + sy * r11 + sz * r12
            # Rows 16-27: the corners' slope-space directions (local frame t1, t2, n).
            for i in range(nb):
                px, pz, a = s[i], s[b + i], s[5 * b + i]
                nx, ny, nz = s[2 * b + i], s[3 * b + i], s[4 * b + i]
                vx, vy, vz = s[6 * b + i], s[7 * b + i], s[8 * b + i]
                t1x, t1y, t1z = 1.0 - nx * nx, -nx * ny, -nx * nz
                inv = 1.0 / np.sqrt(t1x * t1x + t1y * t1y + t1z * t1z)
                t1x, t1y, t1z = t1x * inv, t1y * inv, t1z * inv
                t2x, t2y, t2z = ny * t1z - nz * t1y, nz * t1x - nx * t1z, nx * t1y - ny * t1x
                f = (vx, vy, vz, t1x, t1y, t1z, t2x, t2y, t2z, nx, ny, nz, a)
                d = _corner_direction(k0x, k0y, k0z, px, py, pz, *f)
                s[16 * b + i], s[17 * b + i], s[18 * b + i] = d
                d = _corner_direction(k1x, k1y, k1z, px, py, pz, *f)
                s[19 * b + i], s[20 * b + i], s[21 * b + i] = d
                d = _corner_direction(k2x, k2y, k2z, px, py, pz, *f)
                s[22 * b + i], s[23 * b + i], s[24 * b + i] = d
                d = _corner_direction(k3x, k3y, k3z, px, py, pz, *f)
                s[25 * b + i], s[26 * b + i], s[27 * b + i] = d
            # Rows 28-31: cos θ of the 4 edges, clipped.
            for e in range(4):
                ea, eb = (16 + 3 * e) * b, (16 + 3 * ((e + 1) % 4)) * b
                for i in range(nb):
                    d = (
                        s[ea + i] * s[eb + i]
                        + s[ea + b + i] * s[eb + b + i]
                        + s[ea + 2 * b + i] * s[eb + 2 * b + i]
                    )
                    d = -1.0 if d < -1.0 else d
                    s[(28 + e) * b + i] = 1.0 if d > 1.0 else d
            # The transcendentals (libm calls): θ in place, mirror angle 33, s angle 34.
            for i in range(4 * nb):
                e, j = divmod(i, nb)
                s[(28 + e) * b + j] = np.arccos(s[(28 + e) * b + j])
            for i in range(nb):
                s[33 * b + i] = np.arccos(s[9 * b + i])
                s[34 * b + i] = np.arctan2(s[14 * b + i], s[15 * b + i])
            # Row 32: Lambert's formula on the slope-space polygon, times G1(θ_v)².
            for i in range(nb):
                phi_x = phi_y = phi_z = 0.0
                sx = sy = sz = 0.0
                for e in range(4):
                    ea, eb = (16 + 3 * e) * b, (16 + 3 * ((e + 1) % 4)) * b
                    ax, ay, az = s[ea + i], s[ea + b + i], s[ea + 2 * b + i]
                    bx, by, bz = s[eb + i], s[eb + b + i], s[eb + 2 * b + i]
                    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
                    cn = np.sqrt(cx * cx + cy * cy + cz * cz)
                    w = 0.5 * s[(28 + e) * b + i] / (1e-30 if cn < 1e-30 else cn)
                    phi_x, phi_y, phi_z = phi_x + w * cx, phi_y + w * cy, phi_z + w * cz
                    sx, sy, sz = sx + ax, sy + ay, sz + az
                towards = phi_x * sx + phi_y * sy + phi_z * sz >= 0.0
                prob = (phi_z if towards else -phi_z) / np.pi
                prob = 0.0 if prob < 0.0 else prob
                prob = 1.0 if prob > 1.0 else prob
                c = s[9 * b + i]
                c = 1e-6 if c < 1e-6 else c
                c = 1.0 if c > 1.0 else c
                a = s[5 * b + i]
                tan2 = (1.0 - c * c) / (c * c)
                g = 2.0 / (1.0 + np.sqrt(1.0 + a * a * tan2))
                s[32 * b + i] = prob * (g * g)
            # Out, one array per loop.
            for i in range(nb):
                path_mm[r, c0 + i] = s[10 * b + i]
            for i in range(nb):
                on_panel[r, c0 + i] = s[11 * b + i] != 0.0
            for i in range(nb):
                edge_margin[r, c0 + i] = s[12 * b + i]
            for i in range(nb):
                cos4[r, c0 + i] = s[13 * b + i]
            for i in range(nb):
                coverage[r, c0 + i] = s[32 * b + i]
            for i in range(nb):
                mirror_angle[r, c0 + i] = s[33 * b + i]
            for i in range(nb):
                s_angle[r, c0 + i] = s[34 * b + i]


def _reference_coverage(geometry: TileGeometry, grid: GridSpec, alpha: float | F32) -> float:
    """Panel coverage of a flat patch at the grid's centre (the design geometry)."""
    xs, ys = grid.centres()
    p = np.array([0.5 * (xs[0] + xs[-1]), 0.5 * (ys[0] + ys[-1]), 0.0])
    to_cam = geometry.gloss.centre - p
    view = to_cam / np.linalg.norm(to_cam)
    comp = [np.full((1, 1), x) for x in (*p, 0.0, 0.0, 1.0, *view)]  # p, n = +z, view
    a = float(np.median(alpha)) if np.ndim(alpha) else float(alpha)
    cov = _panel_coverage(
        (comp[0], comp[1], comp[2]),
        (comp[3], comp[4], comp[5]),
        (comp[6], comp[7], comp[8]),
        comp[8],  # n · view with n = +z
        geometry.panel.corners(),
        np.full((1, 1), a),
    )
    return float(cov[0, 0])


Vec3 = tuple[F64, F64, F64]


def _panel_coverage(p: Vec3, n: Vec3, view: Vec3, ndv: F64, corners: F64, alpha: F64) -> F32:
    """GGX slope probability inside the panel's image in slope space, times G1(θ_v)².

    ``p``, ``n``, ``view`` are (x, y, z) components, each (rows, cols); ``ndv`` =
    n · view clipped to [1e-6, 1]; ``corners`` (4, 3) in order around the panel.

    The slope-space polygon's vertices ``(h·t1, h·t2, α h·n) / (α h·n)`` (h the
    half vector to a corner, t1, t2, n the local frame) enter Lambert's formula
    (``polygon_vector_irradiance``) only as unit directions, so neither h nor
    the vertices are divided out: each direction is the unit vector of
    ``(h·t1, h·t2, α h·n)``, flipped where ``h·n < 0``. Only the z component
    of the irradiance vector is needed, and the sign test on its whole.
    """
    px, py, pz = p
    nx, ny, nz = n
    vx, vy, vz = view
    # Tangent t1: world x projected on the tangent plane; t2 = n × t1.
    t1x, t1y, t1z = 1.0 - nx * nx, -nx * ny, -nx * nz
    inv = 1.0 / np.sqrt(t1x * t1x + t1y * t1y + t1z * t1z)
    t1x, t1y, t1z = t1x * inv, t1y * inv, t1z * inv
    t2x, t2y, t2z = ny * t1z - nz * t1y, nz * t1x - nx * t1z, nx * t1y - ny * t1x
    dirs = []
    for cx, cy, cz in corners:
        lx, ly, lz = cx - px, cy - py, cz - pz
        inv = 1.0 / np.sqrt(lx * lx + ly * ly + lz * lz)
        hx, hy, hz = lx * inv + vx, ly * inv + vy, lz * inv + vz
        q1 = hx * t1x + hy * t1y + hz * t1z
        q2 = hx * t2x + hy * t2y + hz * t2z
        qn = hx * nx + hy * ny + hz * nz
        q3 = alpha * qn
        inv = np.copysign(1.0 / np.sqrt(q1 * q1 + q2 * q2 + q3 * q3), qn)
        dirs.append((q1 * inv, q2 * inv, q3 * inv))
    phi_x = phi_y = phi_z = np.zeros_like(ndv)
    for i, (ax, ay, az) in enumerate(dirs):
        bx, by, bz = dirs[(i + 1) % len(dirs)]
        theta = np.arccos(np.clip(ax * bx + ay * by + az * bz, -1.0, 1.0))
        cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        w = 0.5 * theta / np.maximum(np.sqrt(cx * cx + cy * cy + cz * cz), 1e-30)
        phi_x = phi_x + w * cx
        phi_y = phi_y + w * cy
        phi_z = phi_z + w * cz
    # Orient towards the polygon (the cross products follow the winding).
    sx = sum(d[0] for d in dirs)
    sy = sum(d[1] for d in dirs)
    sz = sum(d[2] for d in dirs)
    towards = phi_x * sx + phi_y * sy + phi_z * sz >= 0.0
    prob = np.clip(np.where(towards, phi_z, -phi_z) / np.pi, 0.0, 1.0)
    return np.asarray(prob * smith_g1_ggx(ndv, alpha) ** 2, np.float32)


def design_path_mm(geometry: TileGeometry, stage_xy_mm: tuple[float, float]) -> float:
    """k + m of the paper at the tile centre: centre → panel centre plus centre → camera, mm."""
    o = np.array([stage_xy_mm[0], stage_xy_mm[1], 0.0])
    return float(
        np.linalg.norm(geometry.panel.centre_mm - o) + np.linalg.norm(geometry.gloss.centre - o)
    )


def correction_factor(
    gg: GlossGeometry,
    *,
    refractive_index: float,
    design_path_mm: float,
    polarizer_offset_deg: float,
    correction: Correction,
    min_lobe_share: float = 0.0,
) -> F32:
    """The factor the measured polarised difference carries relative to the design geometry.

    ``"none"``: 1 (vignetting only removed); ``"paper"``: e · f; ``"full"``:
    e · f · cos 2(σ − δ) · panel coverage. The corrected gloss is the raw gloss
    divided by it.

    Parameters
    ----------
    min_lobe_share : NaN where ``gg.lobe_off_panel(min_lobe_share)`` (0 = only
        where the correction is undefined)

    Returns
    -------
    (rows, cols) float32 (NaN where the correction is undefined, |factor| < 0.05,
    or the mirror lobe is cut by the panel's edge)
    """
    factor = gg.cos4.astype(np.float64)
    if correction in ("paper", "full"):
        theta_b = float(np.arctan(refractive_index))
        rs, rp = fresnel_rs_rp(gg.mirror_angle_rad.astype(np.float64), refractive_index)
        rs0, rp0 = fresnel_rs_rp(np.array(theta_b), refractive_index)
        f = (rs - rp) / float(rs0 - rp0)
        e = (design_path_mm / gg.path_mm.astype(np.float64)) ** 2
        factor = factor * e * f
    if correction == "full":
        delta = np.radians(polarizer_offset_deg)
        factor = factor * np.cos(2.0 * (gg.s_angle_rad.astype(np.float64) - delta))
        factor = factor * gg.panel_coverage.astype(np.float64)
    ok = np.abs(factor) > 0.05
    if min_lobe_share > 0.0:
        ok &= ~gg.lobe_off_panel(min_lobe_share)
    return np.where(ok, factor, np.nan).astype(np.float32)


def stokes_amplitude(l0: F32, l45: F32, l90: F32) -> F32:
    """Polarised amplitude from three polariser angles, independent of the s-axis angle.

    With ``L(ψ) = c + a cos 2(σ − ψ)``: ``L0 − L90 = 2a cos 2σ'`` and
    ``2 L45 − L0 − L90 = 2a sin 2σ'``, so ``2a = hypot`` of the two.
    """
    return np.asarray(np.hypot(l0 - l90, 2.0 * l45 - l0 - l90), np.float32)


def gloss_on_grid(
    lightness: dict[float, F32],
    geometry: TileGeometry,
    grid: GridSpec,
    z_um: F32,
    gg: GlossGeometry,
    *,
    design_path_mm: float,
    correction: Correction = "full",
    min_lobe_share: float = DEFAULT_MIN_LOBE_SHARE,
    threads: int = 1,
) -> F32:
    """Corrected gloss on the grid, relative (1 ≈ the design response of ρ_s = 1).

    Parameters
    ----------
    lightness : {polariser angle (deg): (H, W) float32 HSL lightness in gloss-camera pixels}
        Needs 0 and 90; with 45 as well and ``correction="full"`` the s-axis
        angle is measured (Stokes) instead of modelled.
    geometry, grid, z_um, gg : as for ``gloss_geometry``
    correction : "none", "paper" (e and f) or "full" (e, f and the plane of incidence)
    min_lobe_share : pixels whose nominal mirror lobe keeps less than this share
        of its design-geometry share on the panel are not measured (NaN; see
        ``GlossGeometry.lobe_off_panel``); 0 turns the test off
    threads : row blocks of each sampling and of the correction worked on at once (same
        result)

    Returns
    -------
    (rows, cols) float32 corrected gloss in DN at design geometry (NaN = not measured)
    """
    z_mm = z_um * np.float32(1e-3)
    # One projection of the grid for all the angles' frames (same gloss camera).
    maps = sample_camera_maps(list(lightness.values()), geometry.gloss, grid, z_mm, threads=threads)
    sampled = dict(zip(lightness, maps, strict=True))
    k = np.float32(geometry.polarizer_k1 - geometry.polarizer_k2)
    stokes = correction == "full" and 45.0 in sampled
    out = np.empty((grid.rows, grid.cols), np.float32)

    def strip(r0: int) -> None:
        # Per pixel, so strips on the threads give the whole map's values; their
        # float64 temporaries stay small (no full-tile page faults).
        rows = slice(r0, r0 + STRIP_ROWS)
        g = gg.rows(rows)
        if stokes:
            amp = stokes_amplitude(sampled[0.0][rows], sampled[45.0][rows], sampled[90.0][rows])
            factor = (
                correction_factor(
                    g,
                    refractive_index=geometry.refractive_index,
                    design_path_mm=design_path_mm,
                    polarizer_offset_deg=geometry.polarizer_offset_deg,
                    correction="paper",
                    min_lobe_share=min_lobe_share,
                )
                * g.panel_coverage
            )
        else:
            amp = sampled[0.0][rows] - sampled[90.0][rows]
            factor = correction_factor(
                g,
                refractive_index=geometry.refractive_index,
                design_path_mm=design_path_mm,
                polarizer_offset_deg=geometry.polarizer_offset_deg,
                correction=correction,
                min_lobe_share=min_lobe_share,
            )
        out[rows] = amp / factor / k

    run_strips(strip, range(0, grid.rows, STRIP_ROWS), threads)
    return out


def normalise_min_max(
    gloss: F32, use: BoolArray, *, low_percentile: float = 0.0, high_percentile: float = 100.0
) -> F32:
    """Min–max normalisation to [0, 1], as an explicit separate step.

    Parameters
    ----------
    gloss : (rows, cols) float32
    use : (rows, cols) bool, pixels that define the range (unmasked, measured)
    low_percentile, high_percentile : robust range ends (0 and 100 = true min and max)

    Returns
    -------
    (rows, cols) float32 clipped to [0, 1], NaN where ``gloss`` is NaN
    """
    vals = gloss[use & np.isfinite(gloss)]
    if vals.size == 0:
        return np.full_like(gloss, np.nan)
    lo, hi = np.percentile(vals, [low_percentile, high_percentile])
    span = float(hi - lo) or 1.0
    return np.asarray(np.clip((gloss - np.float32(lo)) / np.float32(span), 0.0, 1.0), np.float32)
