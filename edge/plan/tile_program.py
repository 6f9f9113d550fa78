"""One tile's capture as a list of steps (plain frozen dataclasses).

1. ``Move`` to the tile centre (the firmware settles before it replies);
2. ``ProjectorPower`` on, then one ``Expose`` per fringe pattern with both 3D
   cameras (mask 3) exposing together, then the white-lit colour ``Expose``;
3. ``ProjectorPower`` off;
4. ``GlossSequence``: polarizer, LED and gloss-camera shutter run by the
   firmware's own ``SEQ`` (PROTOCOL.md 7.3).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from processing.virtual_rig.routine import FrameSpec

#: Camera mask bits of PROTOCOL.md 7 (SHUT C=).
CAMERA_BIT = {"left": 1, "right": 2, "gloss": 4}


@dataclass(frozen=True)
class Move:
    """Absolute move of the gantry to the tile centre, µm."""

    x_um: int
    y_um: int


@dataclass(frozen=True)
class ProjectorPower:
    """The firmware's projector line (``PROJ ON=``): its light falls on the painting."""

    on: bool


@dataclass(frozen=True)
class Expose:
    """Show ``pattern`` (a fringe FrameSpec's pattern, or white) and open shutters ``mask``.

    ``frames`` are the FrameSpecs taken by this exposure, one per camera in the mask.
    """

    frames: tuple[FrameSpec, ...]
    mask: int
    duration_ms: int


@dataclass(frozen=True)
class GlossSequence:
    """The gloss frames: for each angle, POL, LED on, SHUT C=4, LED off (one ``SEQ RUN``)."""

    frames: tuple[FrameSpec, ...]
    led_level: int
    duration_ms: int


Step = Move | ProjectorPower | Expose | GlossSequence


def _mask(frames: Sequence[FrameSpec]) -> int:
    m = 0
    for f in frames:
        m |= CAMERA_BIT[f.camera]
    return m


def tile_steps(
    routine: Sequence[FrameSpec], *, x_um: int, y_um: int, led_level: int
) -> tuple[Step, ...]:
    """The steps of one tile for ``routine`` (``tile_routine`` order: fringes, colour, gloss).

    Consecutive frames of the left and right cameras with the same pattern share one
    exposure; the gloss frames become one firmware sequence.
    """
    steps: list[Step] = [Move(x_um, y_um)]
    stereo = [f for f in routine if f.camera in ("left", "right")]
    gloss = tuple(f for f in routine if f.camera == "gloss" and f.kind == "gloss")
    others = [f for f in routine if f.camera == "gloss" and f.kind != "gloss"]
    if others:
        raise ValueError(f"gloss-camera frame {others[0].name!r} is not a gloss frame")
    if stereo:
        steps.append(ProjectorPower(True))
        i = 0
        while i < len(stereo):
            group = [stereo[i]]
            nxt = stereo[i + 1] if i + 1 < len(stereo) else None
            if nxt is not None and _same_pattern(stereo[i], nxt):
                group.append(nxt)
            ms = max(1, round(group[0].exposure_s * 1000))
            steps.append(Expose(tuple(group), _mask(group), ms))
            i += len(group)
        steps.append(ProjectorPower(False))
    if gloss:
        ms = max(1, round(gloss[0].exposure_s * 1000))
        steps.append(GlossSequence(gloss, led_level, ms))
    return tuple(steps)


def _same_pattern(a: FrameSpec, b: FrameSpec) -> bool:
    return a.camera != b.camera and (a.kind, a.direction, a.period_px, a.step, a.exposure_s) == (
        b.kind,
        b.direction,
        b.period_px,
        b.step,
        b.exposure_s,
    )


def gloss_sequence_lines(seq: GlossSequence) -> list[tuple[str, ...]]:
    """The ``SEQ`` step arguments of a gloss sequence, in order (without CLR and RUN)."""
    lines: list[tuple[str, ...]] = []
    for f in seq.frames:
        lines.append(("POL", f"A={_deg(f.polarizer_deg or 0.0)}"))
        lines.append(("LED", f"L={seq.led_level}"))
        lines.append(("SHUT", "C=4", f"D={seq.duration_ms}"))
        lines.append(("LED", "L=0"))
    return lines


def _deg(a: float) -> str:
    text = f"{a:.3f}".rstrip("0").rstrip(".")
    return text or "0"
