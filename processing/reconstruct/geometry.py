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

from processing.reconstruct.geometry_kernels import project_kernel, rays_kernel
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


def camera_arrays(camera: CameraModel) -> tuple[F64, F64, F64, F64]:
    """``camera``'s R (3, 3), t (3,), K (3, 3) and (k1, k2, p1, p2, k3) as float64 arrays.

    The shapes are checked here: the kernels do not check their indices.
    """
    arrays = (
        np.ascontiguousarray(camera.R, np.float64),
        np.ascontiguousarray(camera.t, np.float64).reshape(-1),
        np.ascontiguousarray(camera.K, np.float64),
        np.array([float(c) for c in camera.dist], np.float64),
    )
    if [a.shape for a in arrays] != [(3, 3), (3,), (3, 3), (5,)]:
        raise ValueError(f"camera_arrays: R, t, K, dist are {[a.shape for a in arrays]}")
    return arrays


def _flat64(*arrays: npt.ArrayLike) -> tuple[tuple[int, ...], list[F64]]:
    """The broadcast shape and each array as contiguous flat float64 (a copy only if needed)."""
    b = np.broadcast_arrays(*(np.asarray(a, np.float64) for a in arrays))
    return b[0].shape, [np.ascontiguousarray(a).reshape(-1) for a in b]


def project_xyz(
    camera: CameraModel, x: npt.ArrayLike, y: npt.ArrayLike, z: npt.ArrayLike
) -> tuple[F64, F64]:
    """Pixel coordinates (u, v) of world points, as ``camera.project`` but by components.

    The same pinhole and distortion model as ``CameraModel.project`` (results agree
    to 1e-12 px), one compiled pass without (N, 3) or per-operation temporaries
    (``geometry_kernels``; the former chunked NumPy form's bits, 8 times faster).

    Parameters
    ----------
    camera : CameraModel
    x, y, z : arrays of one shape (or broadcastable to it), world mm

    Returns
    -------
    u, v : float64 arrays of the broadcast shape, pixels (column, row)
    """
    shape, (xf, yf, zf) = _flat64(x, y, z)
    u = np.empty(xf.size, np.float64)
    v = np.empty(xf.size, np.float64)
    project_kernel(*camera_arrays(camera), xf, yf, zf, u, v)
    return u.reshape(shape), v.reshape(shape)


def ray_directions(
    camera: CameraModel, u: npt.ArrayLike, v: npt.ArrayLike, *, iterations: int = 8
) -> tuple[F64, F64, F64]:
    """Unit world directions of the rays through pixels (u, v), as ``camera.rays`` by components.

    The same fixed-point undistortion as ``CameraModel.normalised_rays`` (same
    iteration count; results agree to 1e-12), compiled in blocks of points
    (``geometry_kernels``; the former chunked NumPy form's bits, 4–5 times faster).
    The rays start at ``camera.centre``.

    Parameters
    ----------
    camera : CameraModel
    u, v : arrays of one shape, pixels (column, row)

    Returns
    -------
    dx, dy, dz : float64 arrays of that shape
    """
    shape, (uf, vf) = _flat64(u, v)
    out = [np.empty(uf.size, np.float64) for _ in range(3)]
    r, _, k, dist = camera_arrays(camera)
    rays_kernel(r, k, dist, int(iterations), uf, vf, *out)
    return out[0].reshape(shape), out[1].reshape(shape), out[2].reshape(shape)
