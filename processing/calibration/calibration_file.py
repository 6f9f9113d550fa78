"""The calibration file: one JSON document plus one float32 TIFF per flat field beside it.

``calibration.json`` holds every camera's intrinsics, distortion and world
pose, the stereo extrinsics, the colour matrices with their per-patch
ΔE2000, the projector's parameters, the reprojection errors, where it came
from (the archive's manifest SHA-256) and what it fits (preset, nominal rig
digest, image sizes). Flat fields are ``flat_<key>.tiff`` beside it, each
listed with its SHA-256. Every object refuses unknown keys; every read
checks the format version and the flat fields' digests.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt
import tifffile
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from processing.archive.digest import write_atomic
from processing.calibration.errors import CalibrationFileError
from processing.calibration.flat_field import FlatField

FORMAT = "paintscan-calibration"
FORMAT_VERSION = 1
Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
Vector3 = tuple[float, float, float]
CameraName = Literal["left", "right", "gloss"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CameraEntry(_Strict):
    """One calibrated camera: ``x_cam = R x_world + t`` with the stage at (0, 0)."""

    name: CameraName
    width_px: int = Field(gt=0)
    height_px: int = Field(gt=0)
    camera_matrix_px: Matrix3
    distortion_k1_k2_p1_p2_k3: tuple[float, float, float, float, float]
    rotation_world_to_camera: Matrix3
    translation_world_to_camera_mm: Vector3
    reprojection_rms_px: float = Field(ge=0)
    charuco_views: int = Field(ge=0)


class StereoEntry(_Strict):
    """Rigid motion between two cameras: ``x_to = R x_from + t`` (mm)."""

    from_camera: CameraName
    to_camera: CameraName
    rotation: Matrix3
    translation_mm: Vector3
    reprojection_rms_px: float = Field(ge=0)
    views: int = Field(ge=0)


class FlatFieldEntry(_Strict):
    """A flat field file beside the calibration file."""

    key: str = Field(pattern=r"^[a-z0-9_]+$")
    camera: CameraName
    polarizer_deg: float | None = None
    file: str
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    shape: tuple[int, int, int]
    peak_dn_per_s: tuple[float, ...]
    floor: float = Field(gt=0, le=1)
    source_frame: str


class ColorEntry(_Strict):
    """Colour correction of one camera's reflectance RGB."""

    camera: CameraName
    chart: str
    matrix_camera_to_xyz_d50: Matrix3
    matrix_camera_to_linear_srgb: Matrix3
    delta_e2000: dict[str, float]
    mean_delta_e2000: float
    max_delta_e2000: float
    source_frame: str


class ProjectorEntry(_Strict):
    """The fringe projector: what was solved and what was taken from the manifest."""

    width_px: int = Field(gt=0)
    height_px: int = Field(gt=0)
    pattern_set: str
    periods_px: tuple[float, ...]
    steps: tuple[int, ...]
    directions: tuple[Literal["h", "v"], ...]
    phase_model: str
    response: Literal["linear"]
    pose_source: Literal["nominal"]
    camera_matrix_px: Matrix3
    rotation_world_to_projector: Matrix3
    translation_world_to_projector_mm: Vector3


class SourceEntry(_Strict):
    """The archive the calibration was made from."""

    archive: str
    scan_id: str
    manifest_sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    calibration_frames_sha256: str | None = None
    simulated: bool


class RigEntry(_Strict):
    """What a calibration fits: the preset and the nominal rig it refines."""

    preset: str
    nominal_geometry_sha256: str = Field(pattern=r"^[0-9a-f]{64}$")


class CalibrationFile(_Strict):
    """The whole calibration of one rig (``calibration.json``)."""

    format: Literal["paintscan-calibration"] = "paintscan-calibration"
    format_version: Literal[1] = 1
    created_utc: str
    paintscan: str
    source: SourceEntry
    rig: RigEntry
    black_level_dn: float = Field(ge=0)
    world_frame: Literal["chart", "flat_view", "nominal"]
    chart_reprojection_rms_px: float | None = None
    flat_view_pose: int | None = None
    cameras: tuple[CameraEntry, ...]
    stereo: tuple[StereoEntry, ...]
    flat_fields: tuple[FlatFieldEntry, ...]
    color: tuple[ColorEntry, ...]
    projector: ProjectorEntry

    def camera(self, name: str) -> CameraEntry:
        """The entry of camera ``name`` (``CalibrationFileError`` if absent)."""
        for c in self.cameras:
            if c.name == name:
                return c
        raise CalibrationFileError(f"calibration has no camera {name!r}")

    def flat_field_entry(self, key: str) -> FlatFieldEntry:
        """The flat field called ``key`` (e.g. "left", "gloss_pol0")."""
        for f in self.flat_fields:
            if f.key == key:
                return f
        raise CalibrationFileError(f"calibration has no flat field {key!r}")

    def color_entry(self, camera: str) -> ColorEntry:
        """The colour correction of ``camera``."""
        for c in self.color:
            if c.camera == camera:
                return c
        raise CalibrationFileError(f"calibration has no colour correction for camera {camera!r}")


def sha256_file(path: Path) -> str:
    """SHA-256 of a file, hex."""
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def flat_file_name(key: str) -> str:
    """File name of flat field ``key`` beside the calibration file."""
    return f"flat_{key}.tiff"


def write_flat_field(path: Path, flat: FlatField) -> str:
    """Write a flat field's relative response as float32 TIFF (zlib); return its SHA-256."""
    tifffile.imwrite(
        path,
        flat.relative.astype(np.float32),
        photometric="rgb" if flat.relative.shape[2] == 3 else "minisblack",
        compression="zlib",
        description=json.dumps({"paintscan_flat_field": {"floor": flat.floor}}),
        metadata=None,
    )
    return sha256_file(path)


def write_calibration(path: Path, calibration: CalibrationFile) -> None:
    """Write ``calibration.json`` atomically (the flat fields must already be beside it)."""
    for f in calibration.flat_fields:
        if not (path.parent / f.file).is_file():
            raise CalibrationFileError(f"{path.parent / f.file}: flat field missing")
    text = calibration.model_dump_json(indent=2) + "\n"
    write_atomic(path, text.encode())


def read_calibration(path: Path | str) -> CalibrationFile:
    """Read and validate a calibration file; errors name the file and the key."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CalibrationFileError(f"{path}: cannot be read ({exc.strerror})") from exc
    try:
        head = json.loads(raw)
    except ValueError as exc:
        raise CalibrationFileError(f"{path}: not JSON ({exc})") from exc
    if isinstance(head, dict) and head.get("format") == FORMAT:
        version = head.get("format_version")
        if version != FORMAT_VERSION:
            raise CalibrationFileError(
                f"{path}: key format_version: {version!r} is not a version this reader knows "
                f"({FORMAT_VERSION})"
            )
    try:
        return CalibrationFile.model_validate(head)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"]) or "<root>"
        raise CalibrationFileError(f"{path}: key {key}: {err['msg']}") from exc


def load_flat_field(path: Path | str, calibration: CalibrationFile, key: str) -> FlatField:
    """Flat field ``key`` of the calibration file at ``path``, checked against its digest."""
    entry = calibration.flat_field_entry(key)
    file = Path(path).parent / entry.file
    if not file.is_file():
        raise CalibrationFileError(f"{file}: flat field {key!r} missing")
    if sha256_file(file) != entry.sha256:
        raise CalibrationFileError(f"{file}: SHA-256 differs from the calibration file")
    try:
        rel = np.asarray(tifffile.imread(file))
    except (OSError, ValueError, tifffile.TiffFileError) as exc:
        raise CalibrationFileError(f"{file}: not a readable TIFF ({exc})") from exc
    if rel.ndim == 2:
        rel = rel[..., None]
    if rel.dtype != np.float32 or tuple(rel.shape) != entry.shape:
        raise CalibrationFileError(
            f"{file}: {rel.dtype} {rel.shape}, calibration says float32 {entry.shape}"
        )
    return FlatField(
        relative=rel,
        peak_dn_per_s=np.asarray(entry.peak_dn_per_s, dtype=np.float64),
        floor=entry.floor,
    )


def matrix3(m: npt.ArrayLike) -> Matrix3:
    """A 3 × 3 array as nested tuples for the file."""
    a = np.asarray(m, dtype=np.float64).reshape(3, 3)
    return (
        (float(a[0, 0]), float(a[0, 1]), float(a[0, 2])),
        (float(a[1, 0]), float(a[1, 1]), float(a[1, 2])),
        (float(a[2, 0]), float(a[2, 1]), float(a[2, 2])),
    )


def vector3(v: npt.ArrayLike) -> Vector3:
    """A 3-vector as a tuple for the file."""
    a = np.asarray(v, dtype=np.float64).reshape(3)
    return float(a[0]), float(a[1]), float(a[2])
