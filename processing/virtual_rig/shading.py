"""Per-camera geometry and light transport, computed once per tile, a row chunk at a time.

Each function fills the rows ``r0:r1`` of a camera's buffers; frames are then
cheap per-pixel combinations of the buffers (see ``render.py``). Buffers hold
sensor-plane illuminance in lux (per unit of projected pattern intensity for
the 3D cameras), so the sensor model only multiplies by the exposure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from processing.virtual_rig.optics import (
    cross3,
    dot3,
    fresnel_rs_rp,
    ggx_ndf,
    ggx_slope_probability_in_polygon,
    polygon_vector_irradiance,
    smith_g1_ggx,
    unit3,
)
from processing.virtual_rig.rig import CameraModel, Rig
from processing.virtual_rig.sensor import sensor_illuminance_per_luminance
from processing.virtual_rig.surface import SurfaceMaps, intersect_heightfield, normals_from_gradient

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]


@dataclass(eq=False)
class StereoBuffers:
    """What a 3D camera sees under the projector, (H, W[, 3]) float32.

    ``proj_u``/``proj_v``: projector pixel coordinates lighting each camera pixel;
    ``diffuse``: sensor lux per unit pattern, RGB; ``specular``: the glint that
    leaks through the crossed polarisers, sensor lux per unit pattern (white).
    """

    proj_u: F32
    proj_v: F32
    diffuse: F32
    specular: F32

    @classmethod
    def empty(cls, cam: CameraModel) -> StereoBuffers:
        """Zeroed buffers for ``cam``."""
        h, w = cam.height, cam.width
        z = lambda *s: np.zeros((h, w, *s), dtype=np.float32)  # noqa: E731
        return cls(proj_u=z(), proj_v=z(), diffuse=z(3), specular=z())


@dataclass(eq=False)
class GlossBuffers:
    """What the gloss camera sees under the LED panel, before its polariser.

    ``diffuse`` (H, W, 3) and ``spec_s``/``spec_p`` (H, W): sensor lux of the
    unpolarised diffuse light and of the s- and p-polarised specular light;
    ``s_angle``: direction of the s axis in the filter plane, radians from the
    camera's y axis towards its x axis. Diagnostics of the paper's model:
    ``mirror_angle`` θ_j (rad), ``k_mm`` (surface → panel along the mirror
    ray), ``m_mm`` (surface → camera centre), ``on_panel`` (the mirror ray hits the panel).
    """

    diffuse: F32
    spec_s: F32
    spec_p: F32
    s_angle: F32
    mirror_angle: F32
    k_mm: F32
    m_mm: F32
    on_panel: npt.NDArray[np.bool_]

    @classmethod
    def empty(cls, cam: CameraModel) -> GlossBuffers:
        """Zeroed buffers for ``cam``."""
        h, w = cam.height, cam.width
        z = lambda *s: np.zeros((h, w, *s), dtype=np.float32)  # noqa: E731
        return cls(
            diffuse=z(3),
            spec_s=z(),
            spec_p=z(),
            s_angle=z(),
            mirror_angle=z(),
            k_mm=z(),
            m_mm=z(),
            on_panel=np.zeros((h, w), dtype=bool),
        )


def pixel_rays(cam: CameraModel, r0: int, r1: int) -> tuple[F64, F32]:
    """Unit world directions (r1−r0, W, 3) of the rows' pixels and their cos⁴ vignetting."""
    cols, rows = np.meshgrid(
        np.arange(cam.width, dtype=np.float64), np.arange(r0, r1, dtype=np.float64)
    )
    pix = np.stack([cols.ravel(), rows.ravel()], axis=1)
    xn, yn = cam.normalised_rays(pix)
    d = np.stack([xn, yn, np.ones_like(xn)], axis=1) @ cam.R
    d /= np.sqrt(dot3(d, d))[:, None]
    cos2 = 1.0 / (1.0 + xn * xn + yn * yn)
    shape = (r1 - r0, cam.width)
    return d.reshape(*shape, 3), (cos2 * cos2).reshape(shape).astype(np.float32)


@dataclass(frozen=True, eq=False)
class SurfaceSample:
    """The surface seen by a block of camera pixels."""

    points: F64  # (R, C, 3) world mm
    normal: F32  # (R, C, 3)
    albedo: F32  # (R, C, 3)
    specular: F32  # (R, C)
    roughness: F32  # (R, C)
    col: F32  # map coordinates, for sampling shadow maps
    row: F32


def sample_surface(cam: CameraModel, maps: SurfaceMaps, dirs: F64) -> SurfaceSample:
    """Cast the rays ``dirs`` from ``cam`` onto the relief and sample the maps there."""
    p = intersect_heightfield(cam.centre, dirs, maps)
    col, row = maps.grid_coords(p[..., 0], p[..., 1])
    n = normals_from_gradient(
        maps.sample(maps.grad_x, col, row), maps.sample(maps.grad_y, col, row)
    )
    return SurfaceSample(
        points=p,
        normal=n,
        albedo=maps.sample(maps.albedo, col, row),
        specular=maps.sample(maps.specular, col, row),
        roughness=maps.sample(maps.roughness, col, row, outside=0.5),
        col=col,
        row=row,
    )


def fill_stereo(
    buf: StereoBuffers,
    cam: CameraModel,
    rig: Rig,
    maps: SurfaceMaps,
    projector_shadow: F32,
    r0: int,
    r1: int,
) -> None:
    """Fill rows r0:r1 of a 3D camera's buffers (projector light, cross-polarised)."""
    dirs, cos4 = pixel_rays(cam, r0, r1)
    s = sample_surface(cam, maps, dirs)
    proj = rig.projector
    p32 = s.points.astype(np.float32)  # shading in float32; projection below in float64
    to_light = proj.centre.astype(np.float32) - p32
    dist = np.sqrt(dot3(to_light, to_light))
    l_dir = to_light / dist[..., None]
    n_dot_l = np.clip(dot3(s.normal, l_dir), 0.0, None)
    uv = proj.project(s.points.reshape(-1, 3)).reshape(*dist.shape, 2)
    u, v = uv[..., 0], uv[..., 1]
    in_frame = (u >= -0.5) & (u <= proj.width - 0.5) & (v >= -0.5) & (v <= proj.height - 0.5)
    cos_axis = np.clip(dot3(-l_dir, proj.optical_axis.astype(np.float32)), 1e-3, 1.0)
    lit = (1.0 - maps.sample(projector_shadow, s.col, s.row)) * in_frame
    # Irradiance on the ray-normal plane: uniform E0 on the reference plane ⊥ axis.
    e_ray = proj.irradiance_lux * (proj.reference_distance_mm / dist) ** 2 / cos_axis**3 * lit
    e_surf = e_ray * n_dot_l
    view = unit3(cam.centre.astype(np.float32) - p32)
    n_dot_v = np.clip(dot3(s.normal, view), 1e-4, 1.0)
    pol = rig.cross_polarizer
    k_cam = sensor_illuminance_per_luminance(cam) * cos4
    diffuse = s.albedo * (e_surf / np.pi * 0.5 * (pol.k1 + pol.k2))[..., None]
    # Glint of the (polarised) projector through the crossed analyser: only k2 leaks.
    half = unit3(l_dir + view)
    n_dot_h = np.clip(dot3(s.normal, half), 0.0, 1.0)
    rs, rp = fresnel_rs_rp(np.arccos(np.clip(dot3(l_dir, half), -1.0, 1.0)), rig.refractive_index)
    brdf = (
        ggx_ndf(n_dot_h, s.roughness)
        * 0.5
        * (rs + rp)
        * smith_g1_ggx(n_dot_l, s.roughness)
        * smith_g1_ggx(n_dot_v, s.roughness)
        / (4.0 * n_dot_v)
    )
    spec = s.specular * brdf * (e_ray * (n_dot_l > 0)) * pol.k2
    buf.proj_u[r0:r1] = u
    buf.proj_v[r0:r1] = v
    buf.diffuse[r0:r1] = diffuse * k_cam[..., None]
    buf.specular[r0:r1] = spec * k_cam


def fill_gloss(
    buf: GlossBuffers,
    cam: CameraModel,
    rig: Rig,
    maps: SurfaceMaps,
    panel_shadow: F32,
    r0: int,
    r1: int,
) -> None:
    """Fill rows r0:r1 of the gloss camera's buffers (LED panel light, before the polariser)."""
    dirs, cos4 = pixel_rays(cam, r0, r1)
    s = sample_surface(cam, maps, dirs)
    panel = rig.led_panel
    f32 = np.float32
    pc, pn = panel.centre_mm.astype(f32), panel.normal.astype(f32)
    pu, pv = panel.u_axis.astype(f32), panel.v_axis.astype(f32)
    p = s.points.astype(f32)
    to_cam = cam.centre.astype(f32) - p
    m_mm = np.sqrt(dot3(to_cam, to_cam))
    view = to_cam / m_mm[..., None]
    n = s.normal
    n_dot_v = np.clip(dot3(n, view), 1e-4, 1.0)
    theta_j = np.arccos(n_dot_v)
    mirror = 2.0 * n_dot_v[..., None] * n - view
    # Where the mirror ray meets the panel plane (the paper's k_j and on-panel test).
    r_dot_n = dot3(mirror, pn)
    t_hit = dot3(pc - p, pn) / np.where(r_dot_n < -1e-6, r_dot_n, -1e-6)
    valid = (r_dot_n < -1e-6) & (t_hit > 0)
    q = p + t_hit[..., None] * mirror
    a = dot3(q - pc, pu)
    b = dot3(q - pc, pv)
    on_panel = valid & (np.abs(a) <= panel.size_mm[0] / 2) & (np.abs(b) <= panel.size_mm[1] / 2)
    k_mm = np.where(valid, t_hit, np.sqrt(dot3(pc - p, pc - p)))
    lit = 1.0 - maps.sample(panel_shadow, s.col, s.row)
    corners = panel.corners().astype(f32)  # (4, 3)
    to_corners = corners[None, None, :, :] - p[..., None, :]
    # Diffuse: Lambert's closed-form irradiance of the panel rectangle.
    phi = polygon_vector_irradiance(to_corners)
    e_panel = panel.luminance_cd_m2 * np.clip(dot3(n, phi), 0.0, None) * lit
    # Specular: GGX slope probability over the panel's image in slope space.
    l_c = to_corners / np.sqrt(dot3(to_corners, to_corners))[..., None]
    h_c = l_c + view[..., None, :]
    h_c /= np.sqrt(dot3(h_c, h_c))[..., None]
    ref = np.zeros_like(n)
    ref[..., 0] = 1.0
    t1 = ref - dot3(ref, n)[..., None] * n
    t1 /= np.sqrt(dot3(t1, t1))[..., None]
    t2 = cross3(n, t1)
    h_n = dot3(h_c, n[..., None, :])
    slopes = np.stack(
        [dot3(h_c, t1[..., None, :]) / h_n, dot3(h_c, t2[..., None, :]) / h_n], axis=-1
    )
    prob = ggx_slope_probability_in_polygon(slopes, s.roughness)
    g = smith_g1_ggx(n_dot_v, s.roughness) ** 2
    rs, rp = fresnel_rs_rp(theta_j, rig.refractive_index)
    if panel.falloff == "inverse_square_mirror_path":
        falloff = (panel.design_path_mm / (k_mm + m_mm)) ** 2
    else:
        falloff = np.ones_like(m_mm)
    spec = panel.luminance_cd_m2 * s.specular * prob * g * lit * falloff
    # Light polarised perpendicular to the plane of incidence (n, view).
    e_s = cross3(n, view)
    e_s /= np.maximum(np.sqrt(dot3(e_s, e_s))[..., None], 1e-12)
    s_angle = np.arctan2(
        dot3(e_s, cam.R[0].astype(np.float32)), dot3(e_s, cam.R[1].astype(np.float32))
    )
    k_cam = sensor_illuminance_per_luminance(cam) * cos4
    buf.diffuse[r0:r1] = s.albedo * (e_panel / np.pi * k_cam)[..., None]
    buf.spec_s[r0:r1] = spec * 0.5 * rs * k_cam
    buf.spec_p[r0:r1] = spec * 0.5 * rp * k_cam
    buf.s_angle[r0:r1] = s_angle
    buf.mirror_angle[r0:r1] = theta_j
    buf.k_mm[r0:r1] = k_mm
    buf.m_mm[r0:r1] = m_mm
    buf.on_panel[r0:r1] = on_panel
