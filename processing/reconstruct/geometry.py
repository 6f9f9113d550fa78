"""The calibrated geometry reconstruction needs, independent of where it came from.

``TileGeometry`` holds the three cameras (pinhole + OpenCV distortion, world
frame of ``docs/virtual-rig.md``, poses with the stage at (0, 0)), the LED
panel and the gloss polariser. It is built from a calibration file in
production (``processing.reconstruct.tile_pipeline``) and from a rig object
(``from_rig``) in tests, where the rig may be the simulated truth.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from processing.virtual_rig.rig import CameraModel, LedPanel, Rig

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class TileGeometry:
    """Calibrated cameras, LED panel and polariser of the rig, world mm.

    Attributes
    ----------
    left, right, gloss : CameraModel
        ``x_cam = R x_world + t``; pixels (u, v) = (column, row).
    panel : LedPanel
        Centre, normal and extent of the gloss module's LED panel.
    polarizer_offset_deg : float
        Calibrated zero of the polariser mount (added to the commanded angle).
    polarizer_k1, polarizer_k2 : float
        Principal transmittances of the gloss polariser (Malus with leak).
    refractive_index : float
        Varnish index for the Fresnel factors (1.495, the paper's average).
    """

    left: CameraModel
    right: CameraModel
    gloss: CameraModel
    panel: LedPanel
    polarizer_offset_deg: float = 0.0
    polarizer_k1: float = 0.88
    polarizer_k2: float = 0.0022
    refractive_index: float = 1.495
    preset_scale: float = 1.0

    @classmethod
    def from_rig(cls, rig: Rig) -> TileGeometry:
        """The geometry of a rig object (nominal, calibrated or, in tests, the simulated truth)."""
        return cls(
            left=rig.cam_left,
            right=rig.cam_right,
            gloss=rig.cam_gloss,
            panel=rig.led_panel,
            polarizer_offset_deg=rig.gloss_polarizer.offset_deg,
            polarizer_k1=rig.gloss_polarizer.k1,
            polarizer_k2=rig.gloss_polarizer.k2,
            refractive_index=rig.refractive_index,
            preset_scale=rig.preset.scale,
        )

    def at_stage(self, stage_xy_mm: tuple[float, float]) -> TileGeometry:
        """The geometry with the gantry at stage (x, y): tile centre at world (x, y, 0)."""
        s = np.array([stage_xy_mm[0], stage_xy_mm[1], 0.0])

        def move(cam: CameraModel) -> CameraModel:
            return replace(cam, t=np.asarray(cam.t - cam.R @ s))

        return replace(
            self,
            left=move(self.left),
            right=move(self.right),
            gloss=move(self.gloss),
            panel=replace(self.panel, centre_mm=self.panel.centre_mm + s),
        )


#: Points per chunk in the per-pixel geometry below: the temporaries stay in the CPU cache
#: (16 384 float64: 128 KiB each; 65 536 spilled a 512 KiB L2: rays 40 %, projection 10 % slower).
CHUNK = 16384


def _chunks(n: int) -> range:
    return range(0, n, CHUNK)


def project_xyz(
    camera: CameraModel, x: npt.ArrayLike, y: npt.ArrayLike, z: npt.ArrayLike
) -> tuple[F64, F64]:
    """Pixel coordinates (u, v) of world points, as ``camera.project`` but by components.

    The same pinhole and distortion model as ``CameraModel.project`` (results agree
    to 1e-12 px), evaluated in cache-sized chunks without (N, 3) temporaries:
    about 6 times faster on the tens of millions of points of a full tile.

    Parameters
    ----------
    camera : CameraModel
    x, y, z : arrays of one shape (or broadcastable to it), world mm

    Returns
    -------
    u, v : float64 arrays of the broadcast shape, pixels (column, row)
    """
    xb, yb, zb = np.broadcast_arrays(
        np.asarray(x, np.float64), np.asarray(y, np.float64), np.asarray(z, np.float64)
    )
    shape = xb.shape
    xf, yf, zf = (np.ascontiguousarray(a).reshape(-1) for a in (xb, yb, zb))
    u = np.empty(xf.size, np.float64)
    v = np.empty(xf.size, np.float64)
    r, t, k = camera.R, camera.t, camera.K
    k1, k2, p1, p2, k3 = (float(c) for c in camera.dist)
    for i in _chunks(xf.size):
        a, b, c = xf[i : i + CHUNK], yf[i : i + CHUNK], zf[i : i + CHUNK]
        iz = 1.0 / (r[2, 0] * a + r[2, 1] * b + r[2, 2] * c + t[2])
        xn = (r[0, 0] * a + r[0, 1] * b + r[0, 2] * c + t[0]) * iz
        yn = (r[1, 0] * a + r[1, 1] * b + r[1, 2] * c + t[1]) * iz
        x2, y2, xy = xn * xn, yn * yn, xn * yn
        r2 = x2 + y2
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = xn * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x2)
        yd = yn * radial + p1 * (r2 + 2.0 * y2) + 2.0 * p2 * xy
        u[i : i + CHUNK] = k[0, 0] * xd + k[0, 1] * yd + k[0, 2]
        v[i : i + CHUNK] = k[1, 1] * yd + k[1, 2]
    return u.reshape(shape), v.reshape(shape)


def ray_directions(
    camera: CameraModel, u: npt.ArrayLike, v: npt.ArrayLike, *, iterations: int = 8
) -> tuple[F64, F64, F64]:
    """Unit world directions of the rays through pixels (u, v), as ``camera.rays`` by components.

    The same fixed-point undistortion as ``CameraModel.normalised_rays`` (same
    iteration count; results agree to 1e-12), chunked as ``project_xyz``. The
    rays start at ``camera.centre``.

    Parameters
    ----------
    camera : CameraModel
    u, v : arrays of one shape, pixels (column, row)

    Returns
    -------
    dx, dy, dz : float64 arrays of that shape
    """
    ub, vb = np.broadcast_arrays(np.asarray(u, np.float64), np.asarray(v, np.float64))
    shape = ub.shape
    uf, vf = (np.ascontiguousarray(a).reshape(-1) for a in (ub, vb))
    out = [np.empty(uf.size, np.float64) for _ in range(3)]
    r, k = camera.R, camera.K
    k1, k2, p1, p2, k3 = (float(c) for c in camera.dist)
    for i in _chunks(uf.size):
        yd = (vf[i : i + CHUNK] - k[1, 2]) / k[1, 1]
        xd = (uf[i : i + CHUNK] - k[0, 2] - k[0, 1] * yd) / k[0, 0]
        xn, yn = xd.copy(), yd.copy()
        for _ in range(iterations):
            x2, y2, xy = xn * xn, yn * yn, xn * yn
            r2 = x2 + y2
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            xn = (xd - (2.0 * p1 * xy + p2 * (r2 + 2.0 * x2))) / radial
            yn = (yd - (p1 * (r2 + 2.0 * y2) + 2.0 * p2 * xy)) / radial
        inv = 1.0 / np.sqrt(xn * xn + yn * yn + 1.0)
        for j in range(3):  # R^T (x_n, y_n, 1), normalised
            out[j][i : i + CHUNK] = (r[0, j] * xn + r[1, j] * yn + r[2, j]) * inv
    return out[0].reshape(shape), out[1].reshape(shape), out[2].reshape(shape)
