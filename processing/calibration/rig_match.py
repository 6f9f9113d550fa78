"""Whether a calibration belongs to an archive, and the calibrated cameras as rig objects."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from typing import Any

import numpy as np

from processing.archive.models import Manifest
from processing.calibration.calibration_file import CalibrationFile
from processing.calibration.errors import CalibrationMismatchError
from processing.virtual_rig.rig import CameraModel, Rig


def geometry_digest(geometry: dict[str, Any]) -> str:
    """SHA-256 of the nominal rig's keys as canonical JSON (sorted keys, no spaces)."""
    text = json.dumps(geometry, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def _planned_sizes(manifest: Manifest) -> dict[str, tuple[int, int]]:
    sizes: dict[str, tuple[int, int]] = {}
    for f in manifest.capture.frames:
        sizes.setdefault(f.meta.camera, (f.shape[1], f.shape[0]))
    return sizes


def calibration_mismatches(calibration: CalibrationFile, manifest: Manifest) -> list[str]:
    """Every way the calibration does not fit the archive, one phrase each (empty: it fits)."""
    problems = []
    preset = manifest.rig.preset
    if preset is not None and preset != calibration.rig.preset:
        problems.append(f"preset: calibration {calibration.rig.preset!r}, archive {preset!r}")
    digest = geometry_digest(manifest.rig.geometry)
    if digest != calibration.rig.nominal_geometry_sha256:
        problems.append(
            "rig: the archive's nominal rig (manifest.json rig.geometry) is not the one "
            "the calibration was made for"
        )
    names = {c.name for c in calibration.cameras}
    for cam, (w, h) in sorted(_planned_sizes(manifest).items()):
        if cam not in names:
            problems.append(f"camera {cam}: not in the calibration")
            continue
        c = calibration.camera(cam)
        if (c.width_px, c.height_px) != (w, h):
            problems.append(
                f"camera {cam}: image size {c.width_px} x {c.height_px} in the calibration, "
                f"{w} x {h} in the archive's frames"
            )
    return problems


def check_calibration_matches(
    calibration: CalibrationFile, manifest: Manifest, *, where: str
) -> None:
    """Raise ``CalibrationMismatchError`` naming every difference (``where``: the file)."""
    problems = calibration_mismatches(calibration, manifest)
    if problems:
        raise CalibrationMismatchError(
            f"{where}: does not match archive {manifest.scan_id}: " + "; ".join(problems)
        )


def camera_model(calibration: CalibrationFile, name: str, nominal: Rig) -> CameraModel:
    """The calibrated camera as a ``CameraModel``; uncalibrated lens data from ``nominal``."""
    e = calibration.camera(name)
    return replace(
        nominal.camera(name),
        width=e.width_px,
        height=e.height_px,
        K=np.asarray(e.camera_matrix_px, dtype=np.float64),
        dist=np.asarray(e.distortion_k1_k2_p1_p2_k3, dtype=np.float64),
        R=np.asarray(e.rotation_world_to_camera, dtype=np.float64),
        t=np.asarray(e.translation_world_to_camera_mm, dtype=np.float64),
    )


def calibrated_rig(calibration: CalibrationFile, nominal: Rig) -> Rig:
    """``nominal`` with its three cameras replaced by the calibrated ones (stage at (0, 0)).

    The projector, LED panel and polariser are the nominal ones: this
    calibration does not solve them (see ``docs/calibration.md``).
    """
    return replace(
        nominal,
        cam_left=camera_model(calibration, "left", nominal),
        cam_right=camera_model(calibration, "right", nominal),
        cam_gloss=camera_model(calibration, "gloss", nominal),
    )
