"""The tile routine: which frames each camera captures at one gantry position.

Fringe direction naming: ``"v"`` fringes are vertical stripes, their phase
runs along the projector's columns u; ``"h"`` fringes are horizontal
stripes, their phase runs along the projector's rows v. The projected
intensity is ``I = A + B cos(2π x / period + 2π step / n_steps)`` with ``x``
the projector coordinate (u or v, pixel centres at integers) and
``A = B = 0.5`` of full white.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from processing.virtual_rig.errors import RenderError

Direction = Literal["h", "v"]
CameraName = Literal["left", "right", "gloss"]
FrameKind = Literal["fringe", "color", "gloss", "dark"]


@dataclass(frozen=True)
class PatternSet:
    """Fringe patterns: one period (projector px) and one step count per frequency."""

    periods: tuple[float, ...]
    steps: tuple[int, ...]
    directions: tuple[Direction, ...] = ("h", "v")

    def __post_init__(self) -> None:
        if len(self.periods) != len(self.steps) or not self.periods:
            raise RenderError("PatternSet needs one step count per period, and at least one period")
        if any(p <= 0 for p in self.periods) or any(s < 3 for s in self.steps):
            raise RenderError("fringe periods must be > 0 px and step counts >= 3")
        if not self.directions or any(d not in ("h", "v") for d in self.directions):
            raise RenderError("fringe directions must be 'h' and/or 'v'")

    @classmethod
    def paper(cls) -> PatternSet:
        """The paper's routine: one frequency (16 px period), 6 phase steps, both directions."""
        return cls(periods=(16.0,), steps=(6,))

    @classmethod
    def multi_frequency(cls) -> PatternSet:
        """Three frequencies × 4 steps for temporal unwrapping.

        The coarsest period (800 px) spans the whole projector, so its phase is
        absolute; each finer period is 8 and then 6.25 times finer.
        """
        return cls(periods=(800.0, 100.0, 16.0), steps=(4, 4, 4))


@dataclass(frozen=True)
class FrameSpec:
    """One frame of the routine and the settings it was taken with."""

    name: str
    camera: CameraName
    kind: FrameKind
    direction: Direction | None = None
    period_px: float | None = None
    step: int | None = None
    n_steps: int | None = None
    polarizer_deg: float | None = None
    projector_on: bool = False
    led_level: float = 0.0
    exposure_s: float = 0.04

    def metadata(self, *, sensor_bits: int) -> dict[str, object]:
        """What the archive stores with the frame (all keys always present); bits: the rig's."""
        return {
            "name": self.name,
            "camera": self.camera,
            "kind": self.kind,
            "exposure_s": self.exposure_s,
            "polarizer_deg": self.polarizer_deg,
            "led_level": self.led_level,
            "projector_on": self.projector_on,
            "pattern_direction": self.direction,
            "pattern_period_px": self.period_px,
            "pattern_step": self.step,
            "pattern_n_steps": self.n_steps,
            "sensor_bits": sensor_bits,
            "simulated": True,
        }


@dataclass(frozen=True)
class Exposures:
    """Exposure time per frame kind, seconds (f/8, ISO 100 on the D800E)."""

    fringe_s: float = 0.04
    color_s: float = 0.04
    gloss_s: float = 0.1
    dark_s: float = 0.04
    #: Extra fringe sets, as multiples of ``fringe_s`` (exposure brackets, e.g. ``(8.0,)``).
    fringe_brackets: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        times = (self.fringe_s, self.color_s, self.gloss_s, self.dark_s)
        if any(not t > 0.0 for t in times):
            raise RenderError(f"exposure times must be > 0 s, got {times}")
        b = self.fringe_brackets
        if any(not m > 1.0 for m in b) or len(set(b)) != len(b):
            raise RenderError(f"fringe brackets must be distinct multipliers > 1, got {b}")


_STEREO: tuple[CameraName, ...] = ("left", "right")
_ALL: tuple[CameraName, ...] = ("left", "right", "gloss")


def _period_tag(period: float) -> str:
    return f"{period:g}".replace(".", "p")


def bracket_tag(multiplier: float) -> str:
    """Frame-name suffix of an exposure bracket (8 → "_x8", 2.5 → "_x2.5")."""
    return f"_x{multiplier:g}"


def tile_routine(
    patterns: PatternSet,
    *,
    polarizer_angles: tuple[float, ...] = (0.0, 90.0),
    exposures: Exposures | None = None,
    dark_frames: bool = False,
) -> tuple[FrameSpec, ...]:
    """The frames of one tile, in capture order.

    First one white-lit colour frame per 3D camera (they meter the tile's
    fringe exposure, ``processing.exposure``); then, for each projected pattern,
    both 3D cameras expose together (left frame, then right) at ``fringe_s``;
    then the whole fringe set again for each bracket multiplier ``m`` of
    ``exposures.fringe_brackets``, at ``fringe_s × m``, named with the suffix
    ``_x{m:g}``; then one gloss frame per polariser angle (LED panel on,
    projector off). The paper's routine (``PatternSet.paper()``, angles 0° and
    90°, no brackets) gives 2 + 24 + 2 = 28 frames. ``dark_frames`` adds one
    dark frame per camera at the end.
    """
    ex = exposures or Exposures()
    frames: list[FrameSpec] = []
    for cam in _STEREO:
        frames.append(
            FrameSpec(
                name=f"{cam}_color",
                camera=cam,
                kind="color",
                projector_on=True,
                exposure_s=ex.color_s,
            )
        )
    for multiplier in (1.0, *ex.fringe_brackets):
        suffix = "" if multiplier == 1.0 else bracket_tag(multiplier)
        for direction in patterns.directions:
            for period, n in zip(patterns.periods, patterns.steps, strict=True):
                for step in range(n):
                    for cam in _STEREO:
                        frames.append(
                            FrameSpec(
                                name=f"{cam}_fringe_{direction}_p{_period_tag(period)}_s{step}"
                                + suffix,
                                camera=cam,
                                kind="fringe",
                                direction=direction,
                                period_px=float(period),
                                step=step,
                                n_steps=n,
                                projector_on=True,
                                exposure_s=ex.fringe_s * multiplier,
                            )
                        )
    for angle in polarizer_angles:
        frames.append(
            FrameSpec(
                name=f"gloss_pol{_period_tag(angle)}",
                camera="gloss",
                kind="gloss",
                polarizer_deg=float(angle),
                led_level=1.0,
                exposure_s=ex.gloss_s,
            )
        )
    if dark_frames:
        for cam in _ALL:
            frames.append(
                FrameSpec(name=f"{cam}_dark", camera=cam, kind="dark", exposure_s=ex.dark_s)
            )
    names = [f.name for f in frames]
    if len(set(names)) != len(names):
        raise RenderError("tile routine has duplicate frame names (repeated period or angle?)")
    return tuple(frames)
