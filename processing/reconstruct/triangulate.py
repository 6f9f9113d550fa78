"""Triangulation of matched pixels and the best-fit plane of the points (world mm)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from processing.reconstruct.geometry import camera_arrays
from processing.reconstruct.geometry_kernels import triangulate_kernel
from processing.virtual_rig.rig import CameraModel

F64 = npt.NDArray[np.float64]


def triangulate_midpoint(
    left: CameraModel, right: CameraModel, left_px: F64, right_px: F64
) -> tuple[F64, F64]:
    """Closest points of the two undistorted rays: a linear least-squares solve.

    Parameters
    ----------
    left, right : CameraModel (calibrated)
    left_px, right_px : (N, 2) float64 pixel coordinates (u, v)

    Returns
    -------
    points : (N, 3) float64 world mm, midpoint of the shortest segment between the rays
    gap_mm : (N,) float64 length of that segment (epipolar consistency)
    """
    o1, d1 = left.rays(left_px)
    o2, d2 = right.rays(right_px)
    w0 = o1 - o2
    b = np.einsum("ij,ij->i", d1, d2)
    d = np.einsum("ij,ij->i", d1, w0)
    e = np.einsum("ij,ij->i", d2, w0)
    denom = np.maximum(1.0 - b * b, 1e-12)  # unit directions: a = c = 1
    s = (b * e - d) / denom
    t = (e - b * d) / denom
    p1 = o1 + s[:, None] * d1
    p2 = o2 + t[:, None] * d2
    return 0.5 * (p1 + p2), np.linalg.norm(p1 - p2, axis=1)


def triangulate_pixels(
    left: CameraModel,
    right: CameraModel,
    left_u: F64,
    left_v: F64,
    right_u: F64,
    right_v: F64,
    *,
    point: Literal["midpoint", "left"] = "midpoint",
) -> tuple[F64, F64, F64, F64]:
    """``triangulate_midpoint`` by components, for millions of pixels (1-D arrays).

    The same shortest segment between the undistorted rays (``ray_directions``'s
    undistortion), compiled in blocks of points without (N, 3) or per-operation
    temporaries (``geometry_kernels``; float64 throughout: the rays start ~500 mm
    away and the heights are wanted to a micrometre).

    Parameters
    ----------
    left, right : CameraModel (calibrated)
    left_u, left_v, right_u, right_v : (N,) pixel coordinates in each camera
    point : "midpoint" (the segment's midpoint) or "left" (its end on the left ray).
        With dense phase matching the left pixel is exact (a grid of pixel centres) and
        all the noise is in the right position, so the point on the left ray keeps the
        depth and drops the lateral noise the midpoint takes from the right ray.

    Returns
    -------
    x, y, z : (N,) float64 world mm of the chosen points
    gap_mm : (N,) float64 length of the segment (epipolar consistency)
    """
    if point not in ("midpoint", "left"):
        raise ValueError(f"triangulate_pixels: point must be 'midpoint' or 'left', got {point!r}")
    n = left_u.size
    if not left_v.size == right_u.size == right_v.size == n:
        raise ValueError("triangulate_pixels: the four pixel arrays must have one size")
    out = [np.empty(n, np.float64) for _ in range(4)]
    rl, _, kl, dl = camera_arrays(left)
    rr, _, kr, dr = camera_arrays(right)
    o1, o2 = np.asarray(left.centre, np.float64), np.asarray(right.centre, np.float64)
    pixels = (left_u, left_v, right_u, right_v)
    px = [np.ascontiguousarray(a, np.float64).reshape(-1) for a in pixels]
    triangulate_kernel(rl, kl, dl, rr, kr, dr, o1, o2, o1 - o2, point == "left", *px, *out)
    return out[0], out[1], out[2], out[3]


@dataclass(frozen=True)
class Plane:
    """z = a x + b y + c (world mm); ``normal`` is the unit normal pointing to +z."""

    a: float
    b: float
    c: float

    @property
    def normal(self) -> F64:
        """Unit normal (3,), +z component positive."""
        n = np.array([-self.a, -self.b, 1.0])
        return np.asarray(n / np.linalg.norm(n))

    def z(self, x: F64, y: F64) -> F64:
        """Plane height at world (x, y), mm."""
        return np.asarray(self.a * x + self.b * y + self.c)

    def tilt_deg(self) -> float:
        """Angle between the plane's normal and world +z, degrees."""
        return float(np.degrees(np.arccos(self.normal[2])))


def fit_plane(points: F64, *, iterations: int = 3, clip_sigma: float = 3.0) -> Plane:
    """Least-squares plane through (N, 3) points, refitted without > ``clip_sigma`` outliers."""
    p = points[np.all(np.isfinite(points), axis=1)]
    if len(p) < 3:
        raise ValueError("a plane needs at least 3 points")
    keep = np.ones(len(p), bool)
    coef = np.zeros(3)
    for _ in range(iterations):
        a = np.column_stack([p[keep, 0], p[keep, 1], np.ones(int(keep.sum()))])
        coef, *_ = np.linalg.lstsq(a, p[keep, 2], rcond=None)
        res = p[:, 2] - (coef[0] * p[:, 0] + coef[1] * p[:, 1] + coef[2])
        sd = float(np.std(res[keep])) or 1.0
        keep = np.abs(res) <= clip_sigma * sd
    return Plane(float(coef[0]), float(coef[1]), float(coef[2]))
