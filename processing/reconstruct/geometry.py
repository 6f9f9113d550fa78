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
