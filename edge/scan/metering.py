"""A tile's metered fringe exposure: from its verified colour frames, journaled before use.

The ``Meter`` step (edge/plan/tile_program.py) waits for the tile's colour
frames (downloaded and verified by the tile's stream, not yet written), meters
them with ``processing.exposure.meter_fringe_exposure`` (which samples every
``sample_step``-th row and column, so a full 7424 x 4924 x 3 frame costs a
fraction of a second) on the pixels that image the painting
(``processing.meter_mask.policy_meter_masks``, built while the colour frames
download) and, when more than ``capture.color_clip_fraction`` of a colour frame
is saturated, takes the colour frames again shorter (at the metered exposure, at most half the last
one: a clipped percentile understates the brightness) and meters those. The
result is journaled (``metered``) before the first fringe exposure, so a later
attempt at the same tile (after a fault or ``kill -9`` and ``--resume``)
reuses it: the tile keeps one exposure whichever attempt completes it. It goes
into tile.json (``capture.fringe_exposure``, with the share of the frame
metered), the JSON-lines log and the MQTT state.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable, Mapping, Sequence
from dataclasses import dataclass, replace

from edge.config import CaptureSection
from edge.hardware.interfaces import CapturedFrame
from edge.journal import Journal
from processing.exposure import (
    ExposurePolicy,
    FringeExposure,
    meter_fringe_exposure,
    record_number,
)
from processing.meter_mask import BoolMask
from processing.virtual_rig.rig import SensorModel

#: Journal log kind of a tile's metering.
METERED = "metered"

#: Takes the colour frames again for ``seconds``; returns their verified frames.
Retake = Callable[[float], Awaitable[Sequence[CapturedFrame]]]


@dataclass(frozen=True)
class TileMetering:
    """How one tile's fringes are exposed, and what the metering saw.

    ``color_s`` is the exposure of the colour frames kept (shorter than the plan's
    after a retake); ``attempt`` the attempt whose colour frames were metered;
    ``meter_s`` the wall time of the metering computation.
    """

    exposure: FringeExposure
    color_s: float
    color_retakes: int
    attempt: int
    reused: bool = False
    meter_s: float = 0.0

    def record(self) -> dict[str, object]:
        """The journal's and tile.json's form (the keys of ``FringeExposure.record``, plus
        the edge's: ``color_s``, ``color_retakes``, ``metered_attempt``, ``reused``)."""
        return {
            **self.exposure.record(),
            "color_s": self.color_s,
            "color_retakes": self.color_retakes,
            "metered_attempt": self.attempt,
            "reused": self.reused,
        }

    @classmethod
    def from_record(cls, data: Mapping[str, object]) -> TileMetering:
        """Back from ``record`` (a journaled metering); ``ValueError`` names a bad key."""

        def number(key: str) -> float:
            return record_number(key, data.get(key), record="journaled metering")

        return cls(
            exposure=FringeExposure.from_record(data),
            color_s=number("color_s"),
            color_retakes=int(number("color_retakes")),
            attempt=int(number("metered_attempt")),
            reused=True,
        )


def whole_ms(fe: FringeExposure) -> FringeExposure:
    """``fe`` with its base exposure rounded to the firmware's whole milliseconds (so every
    bracket, a whole multiple, is exact too); the metered level follows."""
    base = max(1, round(fe.base_s * 1000)) / 1000
    return replace(fe, base_s=base, metered_fraction=fe.metered_fraction * base / fe.base_s)


def journaled_metering(journal: Journal, tile_id: str) -> TileMetering | None:
    """The latest metering journaled for ``tile_id`` (by any attempt), or None."""
    found = None
    for _, tid, data in journal.entries(METERED):
        if tid == tile_id:
            found = data
    return None if found is None else TileMetering.from_record(found)


async def meter_tile(
    frames: Sequence[CapturedFrame],
    *,
    color_s: float,
    capture: CaptureSection,
    policy: ExposurePolicy,
    sensor: SensorModel,
    attempt: int,
    retake: Retake,
    masks: Sequence[BoolMask] | None = None,
) -> TileMetering:
    """Meter ``frames`` (the verified colour frames, exposed ``color_s``), retaking them
    shorter while clipped (at most ``capture.color_retakes`` times); ``masks`` (one per
    frame, ``policy_meter_masks``) are the pixels metered, None the whole frames."""
    retakes = 0
    spent = 0.0
    while True:
        t0 = time.perf_counter()
        fe = await asyncio.to_thread(
            meter_fringe_exposure,
            [f.image for f in frames],
            exposure_s=color_s,
            nominal_fringe_s=capture.fringe_s,
            black_level_dn=sensor.black_level_dn,
            max_dn=sensor.max_dn,
            policy=policy,
            masks=masks,
        )
        spent += time.perf_counter() - t0
        fe = whole_ms(fe)
        shorter = round(min(fe.base_s, color_s / 2) * 1000) / 1000
        if (
            fe.clipped_fraction <= capture.color_clip_fraction
            or retakes >= capture.color_retakes
            or shorter < 0.001
        ):
            return TileMetering(fe, color_s, retakes, attempt, meter_s=spent)
        del frames  # the clipped frames are let go before the retake arrives
        frames = await retake(shorter)
        color_s, retakes = shorter, retakes + 1
