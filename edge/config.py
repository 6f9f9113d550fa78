"""The scan configuration: one TOML file, validated before anything moves.

Every table refuses unknown keys (pydantic ``extra="forbid"``) and every
impossible value (a painting larger than the frame, an overlap of 100 %) is
refused with a message naming the key. ``load_scan_config`` turns pydantic's
errors into one ``ConfigError`` line: ``<file>: <key>: <what is wrong>``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from edge.mqtt.config import MqttConfig
from processing.config_errors import key_problems
from processing.exposure import DEFAULT_PAINTING_MARGIN_MM


class ConfigError(Exception):
    """The scan config cannot be used; the message names the file and key."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


#: Render resolutions: the virtual rig's presets plus ``tiny`` (1/64, for tests only).
PresetName = Literal["full", "eighth", "sixteenth", "tiny"]
PRESET_SCALES: dict[str, float] = {
    "full": 1.0,
    "eighth": 1 / 8,
    "sixteenth": 1 / 16,
    "tiny": 1 / 64,
}


class RigSection(_Strict):
    """The gantry and the scanner head.

    ``frame_*_mm`` is the travel of the X/Y gantry (the painting must fit in it);
    ``tile_*_mm`` the footprint of one tile on the painting (the paper: about
    180 x 100 mm); ``preset`` the camera resolution of the rig model.
    """

    preset: PresetName = "full"
    frame_width_mm: float = Field(default=1300.0, gt=0, le=2000.0)
    frame_height_mm: float = Field(default=1300.0, gt=0, le=2000.0)
    tile_width_mm: float = Field(default=180.0, gt=0)
    tile_height_mm: float = Field(default=100.0, gt=0)
    vmax_mm_s: float = Field(default=150.0, ge=1.0, le=250.0)
    accel_mm_s2: float = Field(default=500.0, ge=10.0, le=5000.0)
    settle_ms: int = Field(default=300, ge=0, le=10_000)
    polarizer_deg_s: float = Field(default=180.0, gt=0, description="POL speed of the firmware")


class EmulatorSection(_Strict):
    """Start the Python twin (SIMULATED controller) instead of opening a real port."""

    kind: Literal["twin"] = "twin"
    speed: float = Field(default=1.0, gt=0, le=1000.0)
    workdir: Path | None = None


class DeviceSection(_Strict):
    """The controller: a serial ``port``, or ``[device.emulator]``; exactly one.

    ``time_scale`` is 1 for a real board; for an emulator started elsewhere with
    ``--speed N`` give N, so heartbeats and simulated camera timing keep pace.
    """

    port: str | None = None
    time_scale: float = Field(default=1.0, gt=0, le=1000.0)
    emulator: EmulatorSection | None = None
    timeout_s: float = Field(default=0.5, gt=0, le=60)
    retries: int = Field(default=3, ge=0, le=20)
    heartbeat_ms: int = Field(default=2000, ge=100, le=60_000)
    reconnect_attempts: int = Field(default=5, ge=0, le=1000)
    reconnect_wait_s: float = Field(default=1.0, ge=0, le=600)

    @model_validator(mode="after")
    def _one_source(self) -> DeviceSection:
        if (self.port is None) == (self.emulator is None):
            raise ValueError("give exactly one of device.port and [device.emulator]")
        if self.emulator is not None and self.time_scale != 1.0:
            raise ValueError("device.time_scale is for a port; [device.emulator] has speed")
        return self


class SimulatedCameraFaults(_Strict):
    """SIMULATED camera faults, for fault tests: hang on the n-th download (1-based)."""

    hang_on_download: int | None = Field(default=None, ge=1)
    camera: Literal["left", "right", "gloss"] = "left"


class CameraSection(_Strict):
    """The three cameras: ``simulated`` (rendered by the virtual rig) or ``gphoto2``.

    ``download_mb_s`` and ``readout_ms`` set the simulated cameras' timing
    (a D800E over USB 2: about 20 MB/s, 0.6 s readout); ``timeout_s`` is the
    hard limit of one download (real time, a hung camera is killed after it),
    counted from when the camera's previous download is over: a camera sends
    one frame at a time, and a frame queued behind others is not late.
    """

    kind: Literal["simulated", "gphoto2"] = "simulated"
    left: str | None = Field(default=None, description="gphoto2 port of the left 3D camera")
    right: str | None = None
    gloss: str | None = None
    timeout_s: float = Field(default=30.0, gt=0, le=600)
    download_mb_s: float = Field(default=20.0, gt=0)
    readout_ms: float = Field(default=600.0, ge=0)
    faults: SimulatedCameraFaults = SimulatedCameraFaults()

    @model_validator(mode="after")
    def _ports(self) -> CameraSection:
        if self.kind == "gphoto2" and None in (self.left, self.right, self.gloss):
            raise ValueError("gphoto2 cameras need cameras.left, cameras.right and cameras.gloss")
        return self


class ProjectorSection(_Strict):
    """The fringe projector: ``simulated`` or ``kmsdrm`` (pygame-ce, no X server)."""

    kind: Literal["simulated", "kmsdrm"] = "simulated"
    display: int = Field(default=0, ge=0)
    latency_ms: float = Field(default=50.0, ge=0, description="pattern to light on the painting")


class PaintingSection(_Strict):
    """The painting as hung: size and its top-left corner in gantry coordinates, mm."""

    name: str = Field(min_length=1, max_length=200)
    width_mm: float = Field(gt=0)
    height_mm: float = Field(gt=0)
    origin_x_mm: float = Field(ge=0)
    origin_y_mm: float = Field(ge=0)


class SimulationSection(_Strict):
    """What the SIMULATED cameras see: a synthetic painting (processing.synthetic)."""

    painting: Literal["sunflowers", "astronaut", "flat"] = "flat"
    seed: int = Field(default=0, ge=0)
    noise: bool = True
    # SIMULATED only, for paintings darker or brighter than the photograph (metering
    # tests): a uniform grey albedo instead of the photograph's, and/or the albedo times
    # albedo_scale (clipped to 1).
    uniform_albedo: float | None = Field(default=None, gt=0, le=1)
    albedo_scale: float = Field(default=1.0, gt=0, le=10)
    # Render a SIMULATED calibration session (ChArUco, Spectralon, ColorChecker SG)
    # into the archive before the first tile, so the archive can be processed.
    calibration_frames: bool = False


class CaptureSection(_Strict):
    """The tile routine: fringe patterns, polarizer angles and exposures (seconds).

    ``fringe_exposure = "metered"`` (the default) meters each tile from its
    colour frames (``processing.exposure``): the fringes are exposed so the
    brightest passage reaches ``target_fraction`` of full scale (within
    ``fringe_s`` x [``min_gain``, ``max_gain``]), and taken again
    ``bracket_ratio`` times longer when more than ``bracket_dark_fraction`` of
    the view stays dark; a colour frame with more than ``color_clip_fraction``
    of its pixels saturated is taken again shorter. ``"fixed"`` exposes every
    fringe frame for ``fringe_s`` (no metering, no brackets). With
    ``meter_painting_only`` (the default) a tile meters only the pixels that image
    the ``[painting]`` rectangle at least ``meter_margin_mm`` in from its edge, not
    the black beyond it (``processing.meter_mask``).
    """

    patterns: Literal["paper", "multi"] = "paper"
    polarizer_deg: tuple[float, ...] = (0.0, 90.0)
    fringe_s: float = Field(default=0.04, gt=0, le=30)
    color_s: float = Field(default=0.04, gt=0, le=30)
    gloss_s: float = Field(default=0.1, gt=0, le=30)
    led_level: int = Field(default=255, ge=1, le=255)
    exposure_tolerance: float = Field(default=0.02, gt=0, lt=1)
    fringe_exposure: Literal["metered", "fixed"] = "metered"
    target_fraction: float = Field(default=0.85, gt=0, le=1)
    percentile: float = Field(default=99.9, gt=0, le=100)
    max_gain: float = Field(default=8.0, ge=1, le=64)
    min_gain: float = Field(default=0.125, gt=0, le=1)
    bracket_ratio: float = Field(default=8.0, ge=1, le=64, description="1 disables brackets")
    bracket_dark_fraction: float = Field(default=0.02, ge=0, le=1)
    color_clip_fraction: float = Field(default=0.001, ge=0, le=1)
    color_retakes: int = Field(default=2, ge=0, le=5)
    meter_painting_only: bool = True
    meter_margin_mm: float = Field(default=DEFAULT_PAINTING_MARGIN_MM, ge=0, le=100)

    @property
    def metered(self) -> bool:
        """True when each tile's fringe exposure is metered from its colour frames."""
        return self.fringe_exposure == "metered"

    @property
    def brackets(self) -> tuple[float, ...]:
        """The bracket multipliers a metered tile may take (the plan's worst case)."""
        return (self.bracket_ratio,) if self.metered and self.bracket_ratio > 1 else ()

    @property
    def longest_fringe_s(self) -> float:
        """The longest fringe exposure any tile may get, s (``fringe_s`` when fixed)."""
        if not self.metered:
            return self.fringe_s
        return self.fringe_s * self.max_gain * max((1.0, *self.brackets))

    @model_validator(mode="after")
    def _angles(self) -> CaptureSection:
        if not self.polarizer_deg:
            raise ValueError("capture.polarizer_deg needs at least one angle")
        if any(not 0.0 <= a < 360.0 for a in self.polarizer_deg):
            raise ValueError("capture.polarizer_deg: angles must be in [0, 360)")
        if len(set(self.polarizer_deg)) != len(self.polarizer_deg):
            raise ValueError("capture.polarizer_deg: angles must differ")
        if len(self.polarizer_deg) * 4 > 24:
            raise ValueError("capture.polarizer_deg: at most 6 angles fit the firmware's SEQ")
        if not float(self.bracket_ratio).is_integer():
            raise ValueError(
                "capture.bracket_ratio must be a whole number (the firmware counts whole ms)"
            )
        if self.longest_fringe_s > 30:
            raise ValueError(
                f"capture: the longest metered fringe exposure, fringe_s x max_gain x "
                f"bracket_ratio = {self.longest_fringe_s:g} s, exceeds 30 s"
            )
        return self


class LightSection(_Strict):
    """Illuminance on the painting while each light is on, its footprint, and a budget.

    Dose is kept per ``cell_mm`` square of the painting, in lux·hours. With
    ``budget_lux_h`` set, a tile that would take any cell above it is not started.
    """

    led_lux: float = Field(default=2000.0, ge=0)
    projector_lux: float = Field(default=1000.0, ge=0)
    led_footprint_mm: tuple[float, float] = (300.0, 200.0)
    projector_footprint_mm: tuple[float, float] = (222.0, 167.0)
    cell_mm: float = Field(default=10.0, gt=0)
    budget_lux_h: float | None = Field(default=None, gt=0)


class OutputSection(_Strict):
    """Where the archive goes; ``reserve_tiles`` of free space are kept at every tile."""

    folder: Path
    reserve_tiles: int = Field(default=2, ge=0, le=1000)
    max_attempts: int = Field(default=3, ge=1, le=100)


class ScanConfig(_Strict):
    """The whole ``paintscan scan`` configuration."""

    rig: RigSection = RigSection()
    device: DeviceSection
    cameras: CameraSection = CameraSection()
    projector: ProjectorSection = ProjectorSection()
    painting: PaintingSection
    simulation: SimulationSection = SimulationSection()
    overlap: float = Field(default=0.3, ge=0.0, lt=1.0)
    capture: CaptureSection = CaptureSection()
    light: LightSection = LightSection()
    output: OutputSection
    mqtt: MqttConfig | None = None

    @model_validator(mode="after")
    def _fits(self) -> ScanConfig:
        p, r = self.painting, self.rig
        if p.origin_x_mm + p.width_mm > r.frame_width_mm:
            raise ValueError(
                f"painting: {p.width_mm} mm wide at x={p.origin_x_mm} mm does not fit the "
                f"{r.frame_width_mm} mm frame (rig.frame_width_mm)"
            )
        if p.origin_y_mm + p.height_mm > r.frame_height_mm:
            raise ValueError(
                f"painting: {p.height_mm} mm high at y={p.origin_y_mm} mm does not fit the "
                f"{r.frame_height_mm} mm frame (rig.frame_height_mm)"
            )
        if self.cameras.kind == "simulated" and self.projector.kind != "simulated":
            raise ValueError("simulated cameras need projector.kind = 'simulated'")
        return self

    @property
    def simulated(self) -> bool:
        """True when any part of the rig is simulated (the archive then says so)."""
        return self.cameras.kind == "simulated" or self.device.emulator is not None


def parse_scan_config(text: str, *, source: str = "<config>") -> ScanConfig:
    """Validate TOML text; ``ConfigError`` names ``source``, the key and the problem."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    try:
        return ScanConfig.model_validate(data)
    except ValidationError as exc:
        first = key_problems(exc)[0]  # one line: the first problem
        what = "unknown key" if first.unknown else first.message
        raise ConfigError(f"{source}: {first.key}: {what}") from None


def load_scan_config(path: Path) -> ScanConfig:
    """Read and validate the scan config at ``path``."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    cfg = parse_scan_config(text, source=str(path))
    folder = cfg.output.folder
    if not folder.is_absolute():
        # Relative output folders are relative to the config file, not the cwd.
        cfg = cfg.model_copy(
            update={"output": cfg.output.model_copy(update={"folder": path.parent / folder})}
        )
    return cfg
