"""Closed-form optics used by the renderer: Fresnel, Malus, GGX and polygon form factors.

All angles are in radians, all functions are vectorised over numpy arrays and
keep the dtype of their floating-point inputs.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.floating]


def brewster_angle_rad(n2: float, n1: float = 1.0) -> float:
    """Brewster's angle ``arctan(n2 / n1)`` in radians (0.98125 rad = 56.22° for n2 = 1.495)."""
    return float(np.arctan2(n2, n1))


def fresnel_rs_rp(
    theta_i: FloatArray | float, n2: float, n1: float = 1.0
) -> tuple[FloatArray, FloatArray]:
    """Fresnel power reflectances for s- and p-polarised light (Hecht; paper eq. 1).

    Parameters
    ----------
    theta_i : array or float
        Angle of incidence from the surface normal, radians, in [0, pi/2].
    n2 : float
        Refractive index of the reflecting medium (1.495 for the average varnish).
    n1 : float
        Refractive index of the incident medium (air, 1.0).

    Returns
    -------
    rs, rp : arrays shaped like ``theta_i``
        Reflectance of the s (perpendicular) and p (parallel) components, in [0, 1].
    """
    th = np.asarray(theta_i)
    if not np.issubdtype(th.dtype, np.floating):
        th = th.astype(np.float64)
    cos_i = np.cos(th)
    sin_t = (n1 / n2) * np.sin(th)
    cos_t = np.sqrt(np.clip(1.0 - sin_t * sin_t, 0.0, None))
    rs = ((n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t)) ** 2
    rp = ((n1 * cos_t - n2 * cos_i) / (n1 * cos_t + n2 * cos_i)) ** 2
    return rs.astype(th.dtype, copy=False), rp.astype(th.dtype, copy=False)


def malus_transmission(delta: FloatArray | float, k1: float, k2: float) -> FloatArray:
    """Power transmission of a real linear polariser for linearly polarised light.

    ``k1 cos²(delta) + k2 sin²(delta)``: Malus's law with the principal
    transmittances ``k1`` (along the axis) and ``k2`` (across it, the extinction leak).
    ``delta`` is the angle between the polariser axis and the light's polarisation, radians.
    """
    c2 = np.cos(np.asarray(delta)) ** 2
    return np.asarray(k1 * c2 + k2 * (1.0 - c2))


def ggx_ndf(cos_h: FloatArray, alpha: FloatArray) -> FloatArray:
    """GGX / Trowbridge–Reitz normal distribution D(h), per steradian of microfacet normal.

    ``cos_h`` is the cosine between the microfacet normal and the mean normal;
    ``alpha`` the GGX roughness. Normalised so that ∫ D cos_h dω = 1.
    """
    c2 = cos_h * cos_h
    a2 = alpha * alpha
    denom = c2 * (a2 - 1.0) + 1.0
    return np.asarray(a2 / (np.pi * denom * denom))


def smith_g1_ggx(cos_theta: FloatArray, alpha: FloatArray) -> FloatArray:
    """Smith masking term G1 of GGX for a direction at ``cos_theta`` from the normal."""
    c = np.clip(cos_theta, 1e-6, 1.0)
    tan2 = (1.0 - c * c) / (c * c)
    return np.asarray(2.0 / (1.0 + np.sqrt(1.0 + alpha * alpha * tan2)))


def dot3(a: FloatArray, b: FloatArray) -> FloatArray:
    """Dot product over the last axis (size 3), by components (np.sum over 3 is slow)."""
    return np.asarray(a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2])


def cross3(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross product over the last axis, by components (coordinate formula)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def unit3(a: FloatArray) -> FloatArray:
    """``a`` scaled to unit length over the last axis."""
    return np.asarray(a / np.sqrt(dot3(a, a))[..., None])


def polygon_vector_irradiance(to_vertices: FloatArray) -> FloatArray:
    """Lambert's closed form: irradiance vector of a unit-radiance polygon.

    Parameters
    ----------
    to_vertices : (..., V, 3) array
        Vectors from the receiving point to the polygon's vertices, in order
        around the polygon (either winding).

    Returns
    -------
    (..., 3) array
        Vector ``Φ`` such that the irradiance on a surface with unit normal
        ``n`` is ``L · n·Φ`` for a Lambertian polygon of radiance ``L``,
        provided the whole polygon lies above the surface's tangent plane.
        The sign is fixed so that ``Φ`` points from the receiver towards the polygon.
    """
    n_vert = to_vertices.shape[-2]
    a = [unit3(to_vertices[..., i, :]) for i in range(n_vert)]
    phi = np.zeros((*to_vertices.shape[:-2], 3), dtype=to_vertices.dtype)
    centroid = np.zeros_like(phi)
    for i in range(n_vert):
        ai, bi = a[i], a[(i + 1) % n_vert]
        theta = np.arccos(np.clip(dot3(ai, bi), -1.0, 1.0))
        c = cross3(ai, bi)
        phi += (0.5 * theta / np.maximum(np.sqrt(dot3(c, c)), 1e-30))[..., None] * c
        centroid += ai
    # The cross products follow the winding; orient the result towards the polygon instead.
    return np.asarray(np.where((dot3(phi, centroid) < 0.0)[..., None], -phi, phi))


def ggx_slope_probability_in_polygon(slopes: FloatArray, alpha: FloatArray) -> FloatArray:
    """Probability that a GGX microfacet slope falls inside a polygon in slope space.

    The GGX slope density is ``P(s) = 1 / (π α² (1 + |s|²/α²)²)``. After scaling
    by ``1/α`` it equals the cosine-squared kernel of a point at unit height
    above a plane, so its integral over a polygon is the form factor from that
    point to the polygon: Lambert's formula, exact for straight-edged polygons.

    Parameters
    ----------
    slopes : (..., V, 2) array
        Polygon vertices in slope space (tangent-plane slopes ``-h_t/h_n``), in order.
    alpha : (...) array
        GGX roughness per polygon.

    Returns
    -------
    (...) array in [0, 1]
    """
    u = slopes / alpha[..., None, None]
    ones = np.ones((*u.shape[:-1], 1), dtype=u.dtype)
    verts = np.concatenate([u, ones], axis=-1)
    phi = polygon_vector_irradiance(verts)
    return np.asarray(np.clip(phi[..., 2] / np.pi, 0.0, 1.0))
