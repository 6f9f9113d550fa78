"""The simulator's metered capture: plan the routine, meter each tile as the edge does.

The manifest plans the nominal routine with the exposure bracket's frames
marked optional; each tile's colour frames (rendered first, at the nominal
colour exposure) meter its fringe exposure with ``processing.exposure``, and
its fringes are then rendered at the metered base exposure, plus the bracket
where the metering asks for one. ``processing.meter_mask.policy_meter_masks``
gives the meter the pixels that image the painting (the edge does the same,
docs/edge.md).
SIMULATED: the colour frames are not retaken when they clip (the edge retakes
them; the virtual paintings do not clip).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
import numpy.typing as npt

from processing.archive.errors import TilingError
from processing.archive.tiling import TileGrid
from processing.exposure import ExposurePolicy, FringeExposure, meter_fringe_exposure
from processing.meter_mask import (
    NoPaintingInViewError,
    PaintingRect,
    check_views_hold_painting,
)
from processing.virtual_rig.rig import Rig, SensorModel
from processing.virtual_rig.routine import Exposures, FrameSpec, PatternSet, tile_routine

ExposureMode = Literal["fixed", "metered"]


def planned_routine(
    patterns: PatternSet,
    polarizer_angles: tuple[float, ...],
    mode: ExposureMode,
    policy: ExposurePolicy,
    nominal: Exposures | None = None,
) -> tuple[tuple[FrameSpec, ...], frozenset[str]]:
    """The manifest's routine and the names of its optional (bracket) frames.

    Fixed: the nominal routine, nothing optional. Metered: the nominal routine
    with the policy's bracket set (nominal exposure × ratio), which is optional.
    """
    ex = nominal or Exposures()
    if mode == "fixed" or not policy.brackets_enabled:
        return tile_routine(patterns, polarizer_angles=polarizer_angles, exposures=ex), frozenset()
    with_bracket = replace(ex, fringe_brackets=(policy.bracket_ratio,))
    routine = tile_routine(patterns, polarizer_angles=polarizer_angles, exposures=with_bracket)
    base = {s.name for s in tile_routine(patterns, polarizer_angles=polarizer_angles, exposures=ex)}
    return routine, frozenset(s.name for s in routine if s.name not in base)


@dataclass
class MeteredTileRender:
    """The render state of one metered tile: what to render first, the metering, the rest.

    ``masks`` (one per 3D camera, in the colour frames' order, from
    ``processing.meter_mask``) restrict the meter to the painting; None meters the
    whole frame. ``rest_of_routine`` fills in ``result`` and ``routine``.
    """

    patterns: PatternSet
    polarizer_angles: tuple[float, ...]
    policy: ExposurePolicy
    sensor: SensorModel
    nominal: Exposures = field(default_factory=Exposures)
    masks: tuple[npt.NDArray[np.bool_], ...] | None = None
    result: FringeExposure | None = None
    routine: tuple[FrameSpec, ...] = ()

    def first_frames(self) -> tuple[FrameSpec, ...]:
        """The colour frames that meter the tile (the routine's first frames)."""
        r = tile_routine(
            self.patterns, polarizer_angles=self.polarizer_angles, exposures=self.nominal
        )
        return tuple(s for s in r if s.kind == "color")

    def rest_of_routine(
        self, colour: Sequence[tuple[FrameSpec, npt.NDArray[np.uint16]]]
    ) -> tuple[FrameSpec, ...]:
        """Meter from the rendered colour frames; return the fringe and gloss frames to render."""
        frames = [img for spec, img in colour if spec.kind == "color"]
        self.result = meter_fringe_exposure(
            frames,
            exposure_s=colour[0][0].exposure_s,
            nominal_fringe_s=self.nominal.fringe_s,
            black_level_dn=self.sensor.black_level_dn,
            max_dn=self.sensor.max_dn,
            policy=self.policy,
            masks=self.masks,
        )
        ex = replace(
            self.nominal, fringe_s=self.result.base_s, fringe_brackets=self.result.brackets
        )
        self.routine = tile_routine(
            self.patterns, polarizer_angles=self.polarizer_angles, exposures=ex
        )
        return tuple(s for s in self.routine if s.kind != "color")


def check_tiles_see_painting(
    rig: Rig, grid: TileGrid, painting: PaintingRect, policy: ExposurePolicy
) -> None:
    """Refuse (``TilingError``, naming the tile) a grid with a tile that would meter no
    painting; nothing to check when the policy meters the whole frame."""
    if policy.painting_margin_mm is None:
        return
    stages = ((t.tile_id, (t.x_mm, t.y_mm)) for t in grid.tiles)
    try:
        check_views_hold_painting(rig, stages, painting, margin_mm=policy.painting_margin_mm)
    except NoPaintingInViewError as exc:
        raise TilingError(f"metering (painting_margin_mm): {exc}") from None
