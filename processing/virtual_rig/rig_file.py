"""Rig files: every pose and lens of the virtual rig in TOML, with units in the key names.

``save_rig`` writes, ``load_rig`` reads and validates (unknown keys are
rejected, and each error names the file and the key).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from processing.virtual_rig.errors import RenderError, RigFileError
from processing.virtual_rig.rig import (
    CameraModel,
    LedPanel,
    PinholeModel,
    Polarizer,
    Preset,
    ProjectorModel,
    Rig,
    SensorModel,
)

SCHEMA = "paintscan.virtual-rig/1"

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Mat3 = Annotated[list[Vec3], Field(min_length=3, max_length=3)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class PinholeEntry(_Strict):
    """Keys shared by cameras and the projector."""

    width_px: int = Field(gt=0)
    height_px: int = Field(gt=0)
    fx_px: float = Field(gt=0)
    fy_px: float = Field(gt=0)
    cx_px: float
    cy_px: float
    skew_px: float = 0.0
    distortion_k1: float = 0.0
    distortion_k2: float = 0.0
    distortion_p1: float = 0.0
    distortion_p2: float = 0.0
    distortion_k3: float = 0.0
    rotation_world_to_camera: Mat3
    translation_world_to_camera_mm: Vec3


class CameraEntry(PinholeEntry):
    """A camera's keys."""

    pixel_pitch_um: float = Field(gt=0)
    focal_length_mm: float = Field(gt=0)
    f_number: float = Field(gt=0)
    lens_transmission: float = Field(gt=0, le=1)


class ProjectorEntry(PinholeEntry):
    """The projector's keys."""

    defocus_sigma_px: float = Field(ge=0)
    irradiance_lux: float = Field(gt=0)
    reference_distance_mm: float = Field(gt=0)


class LedPanelEntry(_Strict):
    """The LED panel's keys."""

    centre_mm: Vec3
    normal: Vec3
    u_axis: Vec3
    width_mm: float = Field(gt=0)
    height_mm: float = Field(gt=0)
    luminance_cd_m2: float = Field(gt=0)
    design_path_mm: float = Field(gt=0)
    falloff: Literal["inverse_square_mirror_path", "radiance_conserving"]


class PolarizerEntry(_Strict):
    """A polariser's keys."""

    k1: float = Field(gt=0, le=1)
    k2: float = Field(ge=0, le=1)
    offset_deg: float


class SensorEntry(_Strict):
    """The sensor's keys."""

    bits: int = Field(gt=0, le=16)
    gain_e_per_dn: float = Field(gt=0)
    read_noise_e: float = Field(ge=0)
    black_level_dn: float = Field(ge=0)
    full_well_e: float = Field(gt=0)
    electrons_per_lux_s: float = Field(gt=0)
    dark_current_e_per_s: float = Field(ge=0)
    #: Absent in files written before 17 Dec 2026, whose sensors clipped at 2**bits - 1.
    max_dn: int | None = Field(default=None, gt=0)


class CamerasEntry(_Strict):
    """The three cameras."""

    left: CameraEntry
    right: CameraEntry
    gloss: CameraEntry


class RigFile(_Strict):
    """The whole rig file."""

    schema_: Literal["paintscan.virtual-rig/1"] = Field(alias="schema")
    simulated: bool = True
    preset: str
    preset_scale: float = Field(gt=0, le=1)
    refractive_index: float = Field(gt=1)
    cameras: CamerasEntry
    projector: ProjectorEntry
    led_panel: LedPanelEntry
    gloss_polarizer: PolarizerEntry
    cross_polarizer: PolarizerEntry
    sensor: SensorEntry


def _pinhole_keys(m: PinholeModel) -> dict[str, object]:
    k1, k2, p1, p2, k3 = (float(v) for v in m.dist)
    return {
        "width_px": m.width,
        "height_px": m.height,
        "fx_px": float(m.K[0, 0]),
        "fy_px": float(m.K[1, 1]),
        "cx_px": float(m.K[0, 2]),
        "cy_px": float(m.K[1, 2]),
        "skew_px": float(m.K[0, 1]),
        "distortion_k1": k1,
        "distortion_k2": k2,
        "distortion_p1": p1,
        "distortion_p2": p2,
        "distortion_k3": k3,
        "rotation_world_to_camera": [[float(v) for v in row] for row in m.R],
        "translation_world_to_camera_mm": [float(v) for v in m.t],
    }


def _camera_keys(c: CameraModel) -> dict[str, object]:
    d = _pinhole_keys(c)
    d.update(
        pixel_pitch_um=c.pixel_pitch_um,
        focal_length_mm=c.focal_length_mm,
        f_number=c.f_number,
        lens_transmission=c.lens_transmission,
    )
    return d


def rig_to_dict(rig: Rig) -> dict[str, object]:
    """The rig as the plain dictionary that ``save_rig`` writes (also for manifests)."""
    p = rig.projector
    proj = _pinhole_keys(p)
    proj.update(
        defocus_sigma_px=p.defocus_sigma_px,
        irradiance_lux=p.irradiance_lux,
        reference_distance_mm=p.reference_distance_mm,
    )
    panel = rig.led_panel
    s = rig.sensor
    return {
        "schema": SCHEMA,
        "simulated": True,
        "preset": rig.preset.name,
        "preset_scale": rig.preset.scale,
        "refractive_index": rig.refractive_index,
        "cameras": {
            "left": _camera_keys(rig.cam_left),
            "right": _camera_keys(rig.cam_right),
            "gloss": _camera_keys(rig.cam_gloss),
        },
        "projector": proj,
        "led_panel": {
            "centre_mm": [float(v) for v in panel.centre_mm],
            "normal": [float(v) for v in panel.normal],
            "u_axis": [float(v) for v in panel.u_axis],
            "width_mm": panel.size_mm[0],
            "height_mm": panel.size_mm[1],
            "luminance_cd_m2": panel.luminance_cd_m2,
            "design_path_mm": panel.design_path_mm,
            "falloff": panel.falloff,
        },
        "gloss_polarizer": _polarizer_keys(rig.gloss_polarizer),
        "cross_polarizer": _polarizer_keys(rig.cross_polarizer),
        "sensor": {
            "bits": s.bits,
            "gain_e_per_dn": s.gain_e_per_dn,
            "read_noise_e": s.read_noise_e,
            "black_level_dn": s.black_level_dn,
            "full_well_e": s.full_well_e,
            "electrons_per_lux_s": s.electrons_per_lux_s,
            "dark_current_e_per_s": s.dark_current_e_per_s,
            "max_dn": s.max_dn,
        },
    }


def _polarizer_keys(p: Polarizer) -> dict[str, float]:
    return {"k1": p.k1, "k2": p.k2, "offset_deg": p.offset_deg}


def save_rig(rig: Rig, path: str | Path) -> None:
    """Write ``rig`` to a TOML file at ``path``."""
    Path(path).write_bytes(tomli_w.dumps(rig_to_dict(rig)).encode())


def _pinhole_args(e: PinholeEntry, name: str) -> dict[str, object]:
    R = np.array(e.rotation_world_to_camera, dtype=np.float64)
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise ValueError(f"{name}.rotation_world_to_camera is not orthogonal")
    return {
        "name": name,
        "width": e.width_px,
        "height": e.height_px,
        "K": np.array([[e.fx_px, e.skew_px, e.cx_px], [0.0, e.fy_px, e.cy_px], [0.0, 0.0, 1.0]]),
        "dist": np.array(
            [e.distortion_k1, e.distortion_k2, e.distortion_p1, e.distortion_p2, e.distortion_k3]
        ),
        "R": R,
        "t": np.array(e.translation_world_to_camera_mm, dtype=np.float64),
    }


def _camera(e: CameraEntry, name: str) -> CameraModel:
    return CameraModel(
        **_pinhole_args(e, name),  # type: ignore[arg-type]
        pixel_pitch_um=e.pixel_pitch_um,
        focal_length_mm=e.focal_length_mm,
        f_number=e.f_number,
        lens_transmission=e.lens_transmission,
    )


def _sensor(e: SensorEntry) -> SensorModel:
    keys = e.model_dump(exclude={"max_dn"})
    max_dn = (1 << e.bits) - 1 if e.max_dn is None else e.max_dn
    try:
        return SensorModel(**keys, max_dn=max_dn)
    except RenderError as exc:
        raise ValueError(f"sensor: {exc}") from None


def rig_from_dict(data: dict[str, object], *, source: str = "<dict>") -> Rig:
    """Validate a rig dictionary (as in a rig file or manifest) and build the ``Rig``."""
    try:
        f = RigFile.model_validate(data)
        p = f.projector
        unit = lambda v: np.asarray(v, dtype=np.float64) / np.linalg.norm(v)  # noqa: E731
        return Rig(
            preset=Preset(f.preset, f.preset_scale),
            cam_left=_camera(f.cameras.left, "left"),
            cam_right=_camera(f.cameras.right, "right"),
            cam_gloss=_camera(f.cameras.gloss, "gloss"),
            projector=ProjectorModel(
                **_pinhole_args(p, "projector"),  # type: ignore[arg-type]
                defocus_sigma_px=p.defocus_sigma_px,
                irradiance_lux=p.irradiance_lux,
                reference_distance_mm=p.reference_distance_mm,
            ),
            led_panel=LedPanel(
                centre_mm=np.array(f.led_panel.centre_mm, dtype=np.float64),
                normal=unit(f.led_panel.normal),
                u_axis=unit(f.led_panel.u_axis),
                size_mm=(f.led_panel.width_mm, f.led_panel.height_mm),
                luminance_cd_m2=f.led_panel.luminance_cd_m2,
                design_path_mm=f.led_panel.design_path_mm,
                falloff=f.led_panel.falloff,
            ),
            gloss_polarizer=Polarizer(**f.gloss_polarizer.model_dump()),
            cross_polarizer=Polarizer(**f.cross_polarizer.model_dump()),
            sensor=_sensor(f.sensor),
            refractive_index=f.refractive_index,
        )
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(x) for x in err["loc"])
        raise RigFileError(f"{source}: key {key}: {err['msg']}") from None
    except ValueError as exc:
        raise RigFileError(f"{source}: {exc}") from None


def load_rig(path: str | Path) -> Rig:
    """Read and validate a rig file; ``RigFileError`` names the file and the bad key."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as exc:
        raise RigFileError(f"{p}: cannot read rig file: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise RigFileError(f"{p}: not valid TOML: {exc}") from None
    return rig_from_dict(data, source=str(p))
