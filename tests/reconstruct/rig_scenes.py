"""SIMULATED tiles for the reconstruction tests: the virtual rig renders them in memory.

Paintings are cut small (just the tile's footprint, 0.2 mm maps) so that a
1/16 render takes seconds. Tests that use the true rig's geometry say so: they
measure the reconstruction alone; ``test_process_cli`` runs the calibrated path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from processing.reconstruct.geometry import TileGeometry
from processing.reconstruct.height import FringeSet, SensorParams
from processing.reconstruct.height_grid import FULL_PIXEL_MM, GridSpec, tile_grid
from processing.synthetic.paintings import PaintingKind, make_painting
from processing.virtual_rig import PatternSet, perturbed_rig, render_tile, tile_routine
from processing.virtual_rig.painting import PaintingTruth
from processing.virtual_rig.rig import Rig

U16 = npt.NDArray[np.uint16]


@dataclass(frozen=True, eq=False)
class Scene:
    """One rendered tile (stage at (0, 0)) with the truth and the as-built rig."""

    truth: PaintingTruth
    rig: Rig
    frames: dict[str, U16]
    fringes: FringeSet

    @property
    def geometry(self) -> TileGeometry:
        """The as-built (true) geometry: isolates reconstruction from calibration."""
        return TileGeometry.from_rig(self.rig)

    @property
    def sensor(self) -> SensorParams:
        """The rendering sensor's constants (binned at reduced presets), as a calibration gives."""
        s = self.rig.sensor
        return SensorParams(
            black_level_dn=s.black_level_dn,
            saturation_dn=s.max_dn,
            gain_e_per_dn=s.gain_e_per_dn,
            read_noise_e=s.read_noise_e,
        )

    def grid(self) -> GridSpec:
        """The tile's grid for this preset."""
        g = self.geometry
        return tile_grid((g.left, g.right, g.gloss), pixel_mm=FULL_PIXEL_MM / self.rig.preset.scale)

    def frame(self, name: str) -> U16:
        """Frame ``name`` (the FrameSource callable reconstruction takes)."""
        return self.frames[name]


def painting(kind: PaintingKind, seed: int = 5) -> PaintingTruth:
    """A painting covering one tile's footprint, centred on the world origin."""
    return make_painting(kind, size_mm=(250.0, 150.0), pixel_mm=0.2, seed=seed).moved_to(
        -125.0, -75.0
    )


def cliff_painting(height_um: float) -> PaintingTruth:
    """Flat painting with one raised rectangular block (vertical walls): a relief cliff."""
    base = painting("flat")
    h = np.zeros_like(base.height_um)
    rows, cols = h.shape
    h[rows // 3 : 2 * rows // 3, int(cols * 0.45) : int(cols * 0.6)] = height_um
    return PaintingTruth(
        albedo=base.albedo,
        height_um=h.astype(np.float32),
        specular=base.specular,
        roughness=base.roughness,
        pixel_mm=base.pixel_mm,
        name="cliff",
        origin_x_mm=base.origin_x_mm,
        origin_y_mm=base.origin_y_mm,
    )


def render_scene(
    truth: PaintingTruth,
    *,
    preset: str = "sixteenth",
    patterns: str = "paper",
    polarizer_angles: tuple[float, ...] = (0.0, 90.0),
    noise: bool = False,
    seed: int = 3,
) -> Scene:
    """Render every frame of the tile routine at stage (0, 0) with the as-built rig."""
    rig = perturbed_rig(preset, seed=1)
    ps = PatternSet.paper() if patterns == "paper" else PatternSet.multi_frequency()
    routine = tile_routine(ps, polarizer_angles=polarizer_angles)
    frames = {
        s.name: f
        for s, f in render_tile(truth, rig, (0.0, 0.0), routine, seed=seed, noise=noise, workers=2)
    }
    return Scene(truth, rig, frames, FringeSet(ps.periods, ps.steps))
