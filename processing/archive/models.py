"""Typed records of the scan archive: manifest.json, tile.json and frame metadata.

Every model refuses unknown keys. The JSON Schema shipped beside this module
(``manifest.schema.json``) is generated from ``Manifest`` and checked against it
by the tests, so the two never drift apart.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

FORMAT_NAME = "paintscan-scan-archive"
FORMAT_VERSION = 1

Camera = Literal["left", "right", "gloss"]
FrameKind = Literal["fringe", "color", "gloss", "dark"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FrameMeta(_Strict):
    """What one frame is: stored in tile.json and in the TIFF's ImageDescription."""

    name: str = Field(min_length=1, description="unique in the tile, e.g. left_fringe_h_p16_s3")
    camera: Camera
    kind: FrameKind
    direction: Literal["h", "v"] | None = None
    period_px: float | None = Field(default=None, description="fringe period, projector px")
    step: int | None = Field(default=None, ge=0)
    n_steps: int | None = Field(default=None, ge=1)
    polarizer_deg: float | None = None
    projector_on: bool
    led_level: float = Field(ge=0.0, le=1.0)
    exposure_s: float = Field(gt=0.0)
    bits: int = Field(
        ge=8, le=16, description="the sensor's code width (the rig's SensorModel.bits)"
    )
    simulated: bool

    @classmethod
    def from_spec(cls, spec: Any, *, simulated: bool, bits: int) -> FrameMeta:
        """From a ``processing.virtual_rig.routine.FrameSpec`` (or anything with its fields).

        ``bits`` is the capturing sensor's (``rig.sensor.bits``): 14 for the
        D800E, 16 for the virtual rig's binned presets (quarter-DN codes).
        """
        return cls(
            name=spec.name,
            camera=spec.camera,
            kind=spec.kind,
            direction=spec.direction,
            period_px=None if spec.period_px is None else float(spec.period_px),
            step=spec.step,
            n_steps=spec.n_steps,
            polarizer_deg=None if spec.polarizer_deg is None else float(spec.polarizer_deg),
            projector_on=bool(spec.projector_on),
            led_level=float(spec.led_level),
            exposure_s=float(spec.exposure_s),
            bits=bits,
            simulated=simulated,
        )


class PlannedFrame(_Strict):
    """A frame every tile must hold, with its array shape (rows, cols[, 3]) and dtype."""

    meta: FrameMeta
    shape: tuple[int, ...] = Field(min_length=2, max_length=3)
    dtype: Literal["uint16"] = "uint16"
    optional: bool = Field(
        default=False,
        description="an exposure-bracket fringe frame: held only by tiles whose metering "
        "asked for its bracket (tile.json capture.fringe_exposure.brackets)",
    )


class Painting(_Strict):
    """The painting as hung: size, position of its top-left corner on the frame, rotation."""

    name: str
    width_mm: float = Field(gt=0)
    height_mm: float = Field(gt=0)
    origin_x_mm: float
    origin_y_mm: float
    rotation_deg: Literal[0, 90, 180, 270] = 0


class RigRef(_Strict):
    """The nominal (design) rig, as the keys of rig.py's TOML file; never the as-built truth."""

    preset: str | None = None
    geometry: dict[str, Any]

    def sensor_max_dn(self, bits: int) -> int:
        """The sensor's saturation code: ``geometry.sensor.max_dn``, else ``2**bits - 1``.

        Rig keys written before 17 Dec 2026 have no ``max_dn``; their sensors
        clipped at ``2**bits - 1``.
        """
        sensor = self.geometry.get("sensor")
        value = sensor.get("max_dn") if isinstance(sensor, dict) else None
        return int(value) if isinstance(value, int) else (1 << bits) - 1


class CalibrationRef(_Strict):
    """Where the calibration lives and its digest (see ``digest.path_digest``)."""

    kind: Literal["frames", "file"]
    path: str = Field(description="relative to the archive root, or absolute")
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")


class GridTile(_Strict):
    """A planned tile: id, grid position, capture order and stage position of its centre."""

    id: str = Field(pattern=r"^r\d{2,}_c\d{2,}$")
    row: int = Field(ge=0)
    col: int = Field(ge=0)
    index: int = Field(ge=0)
    x_mm: float
    y_mm: float


class Grid(_Strict):
    """The tile grid (serpentine capture order)."""

    rows: int = Field(ge=1)
    cols: int = Field(ge=1)
    tile_width_mm: float = Field(gt=0)
    tile_height_mm: float = Field(gt=0)
    overlap: float = Field(ge=0, lt=1)
    order: Literal["serpentine"] = "serpentine"
    tiles: tuple[GridTile, ...]


class PatternSetRef(_Strict):
    """The fringe patterns: period (projector px) and steps per frequency, directions."""

    name: str
    periods_px: tuple[float, ...]
    steps: tuple[int, ...]
    directions: tuple[Literal["h", "v"], ...]


class Capture(_Strict):
    """The capture settings, and the frames every tile holds."""

    patterns: PatternSetRef
    polarizer_deg: tuple[float, ...]
    led_level: float = Field(ge=0, le=1)
    exposures_s: dict[str, float]
    sensor_bits: int = Field(ge=8, le=16, description="every planned frame's meta.bits")
    frames: tuple[PlannedFrame, ...] = Field(min_length=1)
    fringe_exposure: Literal["fixed", "metered"] = Field(
        default="fixed",
        description="metered: each tile meters its own fringe exposure; the plan's fringe "
        "exposure_s are nominal (exposures_s.fringe times the bracket multiplier)",
    )

    @model_validator(mode="after")
    def _unique_names(self) -> Capture:
        names = [f.meta.name for f in self.frames]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"duplicate frame names in capture.frames: {', '.join(dup)}")
        other = [f.meta.name for f in self.frames if f.meta.bits != self.sensor_bits]
        if other:
            raise ValueError(
                f"capture.frames {', '.join(other[:3])}: meta.bits differs from "
                f"capture.sensor_bits {self.sensor_bits}"
            )
        return self

    def fits_plan(self, meta: FrameMeta, planned: PlannedFrame) -> bool:
        """``meta`` is the plan's, but for a metered capture's exposure of fringe and colour.

        (The edge retakes a clipped colour frame shorter; each frame's own
        ``exposure_s`` is the one it was taken with.)
        """
        if meta == planned.meta:
            return True
        return (
            self.fringe_exposure == "metered"
            and meta.kind in ("fringe", "color")
            and meta.model_copy(update={"exposure_s": planned.meta.exposure_s}) == planned.meta
        )

    def exposure_problem(
        self, frames: Sequence[FrameMeta], metering: FringeExposureRecord | None
    ) -> str | None:
        """Why a tile's fringe frames disagree with its metering record, else None.

        In a metered capture every fringe frame is exposed ``base_s / exposures_s.fringe``
        times its planned exposure, and a tile holds an optional (bracket) frame exactly
        when its record lists that frame's multiplier.
        """
        if self.fringe_exposure != "metered":
            return None
        nominal = self.exposures_s.get("fringe")
        if metering is None or not nominal:
            return "a metered capture needs capture.fringe_exposure and exposures_s.fringe"
        plan = {f.meta.name: f for f in self.frames}
        names = {m.name for m in frames}
        asked = {round(b, 6) for b in metering.brackets}
        offered = {round(f.meta.exposure_s / nominal, 6) for f in plan.values() if f.optional}
        if asked - offered:
            return f"brackets {sorted(asked - offered)} are not in the capture plan"
        for name, f in plan.items():
            if f.optional and (name in names) != (round(f.meta.exposure_s / nominal, 6) in asked):
                return f"bracket frame {name} present or absent against the tile's brackets"
        ratio = metering.base_s / nominal
        for m in frames:
            want = plan[m.name].meta.exposure_s * ratio if m.name in plan else m.exposure_s
            if m.kind == "fringe" and abs(m.exposure_s - want) > 1e-6 * want:
                return f"frame {m.name} exposed {m.exposure_s} s, metering says {want:.6g} s"
        return None


class Software(_Strict):
    """Versions of what made the archive."""

    paintscan: str
    python: str
    numpy: str
    tifffile: str
    firmware_version: str | None = None
    firmware_build: str | None = None


class Manifest(_Strict):
    """manifest.json: everything needed to reconstruct the scan except the frames."""

    format: Literal["paintscan-scan-archive"] = "paintscan-scan-archive"
    format_version: Literal[1] = 1
    scan_id: str
    created_utc: str
    simulated: bool
    painting: Painting
    rig: RigRef
    calibration: CalibrationRef | None = None
    grid: Grid
    capture: Capture
    software: Software

    def planned_frame(self, name: str) -> PlannedFrame | None:
        """The planned frame called ``name``, or None."""
        for f in self.capture.frames:
            if f.meta.name == name:
                return f
        return None


class FirmwareEvent(_Strict):
    """A timestamped event reported by the controller (e.g. exposure start, LED on)."""

    kind: str
    t_ms: float = Field(description="controller clock, ms since its boot")
    frame: str | None = None
    value: float | None = None


class FringeExposureRecord(_Strict):
    """A tile's metered fringe exposure (``processing.exposure.FringeExposure``)."""

    base_s: float = Field(gt=0.0, description="exposure of the base fringe set, s")
    brackets: tuple[float, ...] = Field(default=(), description="multiples of base_s")
    metered_fraction: float | None = Field(default=None, description="of full scale at base_s")
    dark_fraction: float | None = None
    clipped_fraction: float | None = None
    metered_share: float | None = Field(
        default=None, gt=0.0, le=1.0, description="of the frame metered (the painting only: < 1)"
    )


class TileCapture(_Strict):
    """What the capturer knows about a tile, given to ``ArchiveWriter.write_tile``."""

    stage_commanded_mm: tuple[float, float]
    stage_reported_mm: tuple[float, float] | None = None
    capture_start_utc: str
    capture_end_utc: str
    events: tuple[FirmwareEvent, ...] = ()
    attempt: int = Field(default=1, ge=1)
    fringe_exposure: FringeExposureRecord | None = None


class FrameEntry(_Strict):
    """One frame file in tile.json: file name, checksum, array layout and metadata."""

    file: str
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    bytes: int = Field(ge=0)
    shape: tuple[int, ...]
    dtype: str
    meta: FrameMeta


class TileRecord(_Strict):
    """tile.json: the tile's capture record; written last, inside the atomic rename."""

    format_version: Literal[1] = 1
    tile_id: str
    row: int
    col: int
    capture: TileCapture
    frames: tuple[FrameEntry, ...]


def manifest_json_schema() -> dict[str, Any]:
    """The JSON Schema of manifest.json, generated from ``Manifest``."""
    schema = Manifest.model_json_schema(mode="validation")
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["$id"] = "https://paintscan.example/schemas/manifest-v1.json"
    return schema
