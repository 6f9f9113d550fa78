"""One tile's capture as a list of steps (plain frozen dataclasses).

Fixed exposure (``capture.fringe_exposure = "fixed"``), in routine order:

1. ``Move`` to the tile centre (the firmware settles before it replies);
2. ``ProjectorPower`` on, the white-lit colour ``Expose``, then one ``Expose``
   per fringe pattern, both 3D cameras (mask 3) exposing together;
3. ``ProjectorPower`` off;
4. ``GlossSequence``: polarizer, LED and gloss-camera shutter run by the
   firmware's own ``SEQ`` (PROTOCOL.md 7.3).

Metered exposure (the default): ``Move``; projector on, the colour
``Expose``, projector off; the ``GlossSequence`` (the LED lights the
painting while the colour frames download); ``Meter`` (the fringe exposure
from the colour frames: ``processing.exposure``); projector on, the fringe
``Expose`` steps at the ``metered`` base exposure, then the bracket sets
(``bracket`` = the multiple of the base; taken only when the meter asks);
projector off. The projector is off while the colour frames download.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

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


ExposureMode = Literal["fixed", "metered"]


@dataclass(frozen=True)
class Expose:
    """Show ``pattern`` (a fringe FrameSpec's pattern, or white) and open shutters ``mask``.

    ``frames`` are the FrameSpecs taken by this exposure, one per camera in the mask.
    ``exposure`` is ``"metered"`` for a fringe exposure whose time the ``Meter`` step
    decides (``duration_ms`` is then the nominal one, a placeholder), and ``bracket``
    the multiple of the metered base of a bracket set (None for the base set).
    """

    frames: tuple[FrameSpec, ...]
    mask: int
    duration_ms: int
    exposure: ExposureMode = "fixed"
    bracket: float | None = None


@dataclass(frozen=True)
class Meter:
    """Wait for ``frames`` (the colour frames just taken) and meter the fringe exposure."""

    frames: tuple[FrameSpec, ...]


@dataclass(frozen=True)
class GlossSequence:
    """The gloss frames: for each angle, POL, LED on, SHUT C=4, LED off (one ``SEQ RUN``)."""

    frames: tuple[FrameSpec, ...]
    led_level: int
    duration_ms: int


Step = Move | ProjectorPower | Expose | Meter | GlossSequence


def _mask(frames: Sequence[FrameSpec]) -> int:
    m = 0
    for f in frames:
        m |= CAMERA_BIT[f.camera]
    return m


def tile_steps(
    routine: Sequence[FrameSpec],
    *,
    x_um: int,
    y_um: int,
    led_level: int,
    exposure: ExposureMode = "fixed",
) -> tuple[Step, ...]:
    """The steps of one tile for ``routine`` (``tile_routine`` order: colour, fringes, gloss).

    Consecutive frames of the left and right cameras with the same pattern share one
    exposure; the gloss frames become one firmware sequence. ``exposure="metered"``
    orders them as the module docstring says.
    """
    stereo = [f for f in routine if f.camera in ("left", "right")]
    gloss = tuple(f for f in routine if f.camera == "gloss" and f.kind == "gloss")
    others = [f for f in routine if f.camera == "gloss" and f.kind != "gloss"]
    if others:
        raise ValueError(f"gloss-camera frame {others[0].name!r} is not a gloss frame")
    gloss_steps: list[Step] = []
    if gloss:
        ms = max(1, round(gloss[0].exposure_s * 1000))
        gloss_steps.append(GlossSequence(gloss, led_level, ms))
    if exposure == "fixed":
        if any(bracket_of(f) is not None for f in stereo):
            raise ValueError("a fixed-exposure routine has no bracket frames")
        lit = _lit(_exposes(stereo, metered=False))
        return (Move(x_um, y_um), *lit, *gloss_steps)
    color = [f for f in stereo if f.kind == "color"]
    fringes = [f for f in stereo if f.kind == "fringe"]
    if not color or len(color) + len(fringes) != len(stereo):
        raise ValueError("a metered routine needs the colour frames and only fringes besides")
    return (
        Move(x_um, y_um),
        *_lit(_exposes(color, metered=False)),
        *gloss_steps,
        Meter(tuple(color)),
        *_lit(_exposes(fringes, metered=True)),
    )


def _lit(exposes: list[Expose]) -> list[Step]:
    """``exposes`` with the projector on around them."""
    return [ProjectorPower(True), *exposes, ProjectorPower(False)] if exposes else []


def _exposes(stereo: Sequence[FrameSpec], *, metered: bool) -> list[Expose]:
    out: list[Expose] = []
    i = 0
    while i < len(stereo):
        group = [stereo[i]]
        nxt = stereo[i + 1] if i + 1 < len(stereo) else None
        if nxt is not None and _same_pattern(stereo[i], nxt):
            group.append(nxt)
        ms = max(1, round(group[0].exposure_s * 1000))
        mode: ExposureMode = "metered" if metered else "fixed"
        out.append(Expose(tuple(group), _mask(group), ms, mode, bracket_of(group[0])))
        i += len(group)
    return out


_BRACKET = re.compile(r"_x([0-9]+(?:\.[0-9]+)?)$")


def bracket_of(spec: FrameSpec) -> float | None:
    """The bracket multiple of a fringe frame named ``..._x<m>``, or None (a base frame)."""
    m = _BRACKET.search(spec.name) if spec.kind == "fringe" else None
    return float(m.group(1)) if m else None


def exposed_at(step: Expose, base_s: float) -> Expose:
    """A metered ``step`` at the tile's base fringe exposure ``base_s`` (whole ms, as the
    firmware's ``SHUT D=`` counts); its frames carry the exposure they will get."""
    if step.exposure != "metered":
        return step
    return at_exposure(step, base_s * (step.bracket or 1.0))


def at_exposure(step: Expose, seconds: float) -> Expose:
    """``step`` (e.g. the colour exposure, retaken shorter) exposed for ``seconds``."""
    ms = max(1, round(seconds * 1000))
    frames = tuple(replace(f, exposure_s=ms / 1000) for f in step.frames)
    return replace(step, frames=frames, duration_ms=ms)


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
