"""Calibrate a rig from an archive's calibration frames: cameras, flat fields, colour, projector.

``solve_calibration(archive, options)`` reads only the archive (never the
truth beside a simulated one) and returns a ``CalibrationSolution``;
``write_solution`` turns it into the calibration file and its flat fields.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from processing.archive.manifest_builder import utc_now
from processing.archive.reader import Archive
from processing.archive.writer import software_tag
from processing.calibration.calibration_file import (
    CalibrationFile,
    CameraEntry,
    ColorEntry,
    FlatFieldEntry,
    ProjectorEntry,
    RigEntry,
    SourceEntry,
    StereoEntry,
    flat_file_name,
    matrix3,
    vector3,
    write_calibration,
    write_flat_field,
)
from processing.calibration.cameras import (
    CameraSolveOptions,
    Intrinsics,
    StereoPair,
    calibrate_intrinsics,
    stereo_extrinsics,
)
from processing.calibration.chart_pose import chart_offset_px, locate_chart, refine_rig_pose
from processing.calibration.charuco import CharucoView, detect_charuco
from processing.calibration.color_correction import (
    CHART_NAME,
    ChartPatch,
    ColorFit,
    fit_color_matrix,
    reference_patches,
    sample_patches,
)
from processing.calibration.errors import CalibrationInputError, DetectionError
from processing.calibration.flat_field import FlatField, fit_flat_field, reflectance_image
from processing.calibration.frame_index import (
    INDEX_NAME,
    CalibrationIndex,
    load_frame,
    read_index,
)
from processing.calibration.rig_match import geometry_digest
from processing.calibration.world_frame import WorldFrameMethod, poses_in_world
from processing.virtual_rig.rig import CameraModel, Rig

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]

CAMERAS = ("left", "right", "gloss")
COLOR_CAMERAS = ("left", "right")


class CalibrationOptions(BaseModel):
    """Choices of ``solve_calibration``; unknown keys are refused."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    cameras: CameraSolveOptions = CameraSolveOptions()
    world_frame: WorldFrameMethod = "chart"
    flat_view_pose: int = Field(default=0, ge=0)
    board_thickness_mm: float = Field(default=0.0, ge=0)
    flat_degree: int = Field(default=4, ge=0, le=8)
    flat_floor: float = Field(default=0.05, gt=0, le=1)
    patch_sample_mm: float = Field(default=5.0, gt=0)


@dataclass(frozen=True, eq=False)
class CameraSolution:
    """One camera: lens, world pose (stage at (0, 0)) and the views it was solved from."""

    name: str
    size: tuple[int, int]
    intrinsics: Intrinsics
    R: np.ndarray
    t: np.ndarray
    views: int


@dataclass(frozen=True, eq=False)
class CalibrationSolution:
    """Everything solved, before it is written."""

    archive: Archive
    manifest_sha256: str
    black_level_dn: float
    options: CalibrationOptions
    cameras: dict[str, CameraSolution]
    stereo: dict[tuple[str, str], StereoPair]
    flats: dict[str, tuple[FlatField, str, str, float | None]]  # key -> (flat, camera, frame, pol)
    colors: dict[str, tuple[ColorFit, str]]  # camera -> (fit, frame)
    chart_rms_px: float | None = None


def _views(
    folder: Path, index: CalibrationIndex, camera: str, black: float, min_corners: int
) -> tuple[list[CharucoView], tuple[int, int]]:
    if index.charuco_board is None:
        raise CalibrationInputError(f"{folder / 'calibration.json'}: no charuco_board")
    views = []
    size = (0, 0)
    for entry in index.frames_of("charuco", camera):
        image = load_frame(folder, entry)
        if image.ndim != 2:
            raise CalibrationInputError(f"{folder / entry.file}: ChArUco frame is not (H, W)")
        size = (int(image.shape[1]), int(image.shape[0]))
        view = detect_charuco(
            image,
            index.charuco_board,
            pose_index=entry.pose_index,
            black_level_dn=black,
            min_corners=min_corners,
        )
        if view is not None:
            views.append(view)
    if size == (0, 0):
        raise CalibrationInputError(f"{folder}: no ChArUco frames of camera {camera}")
    return views, size


def _solve_cameras(
    folder: Path, index: CalibrationIndex, nominal: Rig, opts: CalibrationOptions
) -> tuple[dict[str, CameraSolution], dict[tuple[str, str], StereoPair]]:
    black = nominal.sensor.black_level_dn
    views: dict[str, list[CharucoView]] = {}
    intr: dict[str, Intrinsics] = {}
    sizes: dict[str, tuple[int, int]] = {}
    for cam in CAMERAS:
        views[cam], sizes[cam] = _views(folder, index, cam, black, opts.cameras.min_corners)
        nom = nominal.camera(cam)
        k_guess = nom.K.copy()
        k_guess[0, 2], k_guess[1, 2] = (sizes[cam][0] - 1) / 2, (sizes[cam][1] - 1) / 2
        intr[cam] = calibrate_intrinsics(
            views[cam],
            sizes[cam],
            K_guess=k_guess,
            dist_guess=nom.dist,
            options=opts.cameras,
            camera=cam,
        )
    stereo = {
        ("left", other): stereo_extrinsics(
            views["left"], views[other], intr["left"], intr[other], names=("left", other)
        )
        for other in ("right", "gloss")
    }
    relative = _relative(stereo)
    flat_pose = None
    if opts.world_frame == "flat_view":
        flat_pose = intr["left"].board_poses.get(opts.flat_view_pose)
        if flat_pose is None:
            raise DetectionError(
                f"{folder}: camera left did not find the board in the flat view "
                f"(pose {opts.flat_view_pose}) that defines the painting plane"
            )
    world = poses_in_world(
        relative,
        {c: nominal.camera(c).centre for c in CAMERAS},
        method=opts.world_frame,
        flat_board_pose=flat_pose,
        board_thickness_mm=opts.board_thickness_mm,
    )
    cams = {
        c: CameraSolution(c, sizes[c], intr[c], world[c][0], world[c][1], len(views[c]))
        for c in CAMERAS
    }
    return cams, stereo


def _relative(stereo: dict[tuple[str, str], StereoPair]) -> dict[str, tuple[F64, F64]]:
    rel: dict[str, tuple[F64, F64]] = {"left": (np.eye(3), np.zeros(3))}
    rel.update({b: (p.R, p.t) for (_, b), p in stereo.items()})
    return rel


def _model(nominal: Rig, s: CameraSolution) -> CameraModel:
    return replace(nominal.camera(s.name), K=s.intrinsics.K, dist=s.intrinsics.dist, R=s.R, t=s.t)


def _chart_patches(folder: Path, index: CalibrationIndex) -> tuple[ChartPatch, ...]:
    if not index.colorchecker_sg:
        raise CalibrationInputError(f"{folder / 'calibration.json'}: no colorchecker_sg patches")
    return reference_patches({p.name: p.nominal_centre_mm for p in index.colorchecker_sg})


def _chart_reflectance(
    folder: Path, index: CalibrationIndex, cam: str, flat: FlatField, black: float
) -> tuple[F32, str]:
    entries = index.frames_of("colorchecker_sg", cam)
    if not entries:
        raise CalibrationInputError(f"{folder}: no ColorChecker SG frame of camera {cam}")
    e = entries[0]
    refl = reflectance_image(
        load_frame(folder, e), flat, black_level_dn=black, exposure_s=e.exposure_s
    )
    return refl, e.name


def _refine_on_chart(
    folder: Path,
    index: CalibrationIndex,
    black: float,
    cams: dict[str, CameraSolution],
    stereo: dict[tuple[str, str], StereoPair],
    flats: dict[str, tuple[FlatField, str, str, float | None]],
    nominal: Rig,
) -> tuple[dict[str, CameraSolution], float]:
    patches = _chart_patches(folder, index)
    models = {c: _model(nominal, s) for c, s in cams.items()}
    views = {}
    for cam in COLOR_CAMERAS:
        refl, name = _chart_reflectance(folder, index, cam, flats[cam][0], black)
        try:
            views[cam] = locate_chart(refl, models[cam], patches)
        except cv2.error as exc:
            raise DetectionError(f"{folder}: {name}: chart not located ({exc.err})") from exc
        if len(views[cam].world_mm) < 12:
            raise DetectionError(f"{folder}: {name}: chart not located (too few patches)")
    relative = _relative(stereo)
    r_ref, t_ref, rms = refine_rig_pose(views, models, relative, "left")
    out = {}
    for c, s in cams.items():
        r_rel, t_rel = relative[c]
        out[c] = replace(s, R=r_rel @ r_ref, t=r_rel @ t_ref + t_rel)
    return out, rms


def _flat_fields(
    folder: Path, index: CalibrationIndex, black: float, opts: CalibrationOptions
) -> dict[str, tuple[FlatField, str, str, float | None]]:
    out: dict[str, tuple[FlatField, str, str, float | None]] = {}
    for cam in CAMERAS:
        entries = index.frames_of("spectralon", cam)
        if not entries:
            raise CalibrationInputError(f"{folder}: no Spectralon frame of camera {cam}")
        for e in entries:
            key = cam if e.polarizer_deg is None else f"{cam}_pol{e.polarizer_deg:g}"
            flat = fit_flat_field(
                load_frame(folder, e),
                black_level_dn=black,
                exposure_s=e.exposure_s,
                degree=opts.flat_degree,
                floor=opts.flat_floor,
            )
            out[key] = (flat, cam, e.name, e.polarizer_deg)
    return out


def _colors(
    folder: Path,
    index: CalibrationIndex,
    black: float,
    cams: dict[str, CameraSolution],
    flats: dict[str, tuple[FlatField, str, str, float | None]],
    nominal: Rig,
    opts: CalibrationOptions,
) -> dict[str, tuple[ColorFit, str]]:
    patches = _chart_patches(folder, index)
    out = {}
    for cam in COLOR_CAMERAS:
        refl, name = _chart_reflectance(folder, index, cam, flats[cam][0], black)
        model = _model(nominal, cams[cam])
        offset = chart_offset_px(refl, model, patches)
        rgb = sample_patches(refl, model, patches, sample_mm=opts.patch_sample_mm, offset_px=offset)
        try:
            fit = fit_color_matrix(rgb, patches)
        except ValueError as exc:
            raise DetectionError(f"{folder}: {name}: {exc}") from exc
        out[cam] = (fit, name)
    return out


def solve_calibration(
    archive: Archive, options: CalibrationOptions | None = None
) -> CalibrationSolution:
    """Solve the whole calibration from the archive's calibration frames.

    Raises ``CalibrationInputError`` (frames missing or unreadable) and
    ``DetectionError`` (targets not found well enough), each naming the file.
    """
    opts = options or CalibrationOptions()
    ref = archive.manifest.calibration
    folder = archive.calibration_path()
    if ref is None or folder is None:
        raise CalibrationInputError(f"{archive.root / 'manifest.json'}: calibration is null")
    if ref.kind != "frames":
        raise CalibrationInputError(
            f"{archive.root / 'manifest.json'}: calibration.kind is {ref.kind!r}; "
            "calibrating needs a folder of calibration frames"
        )
    index = read_index(folder)
    nominal = archive.nominal_rig()
    _check_code_width(folder, index, nominal)
    black = nominal.sensor.black_level_dn
    cams, stereo = _solve_cameras(folder, index, nominal, opts)
    flats = _flat_fields(folder, index, black, opts)
    chart_rms = None
    if opts.world_frame == "chart":
        cams, chart_rms = _refine_on_chart(folder, index, black, cams, stereo, flats, nominal)
    colors = _colors(folder, index, black, cams, flats, nominal, opts)
    manifest_sha = hashlib.sha256((archive.root / "manifest.json").read_bytes()).hexdigest()
    return CalibrationSolution(
        archive=archive,
        manifest_sha256=manifest_sha,
        black_level_dn=black,
        options=opts,
        cameras=cams,
        stereo=stereo,
        flats=flats,
        colors=colors,
        chart_rms_px=chart_rms,
    )


def _check_code_width(folder: Path, index: CalibrationIndex, nominal: Rig) -> None:
    """The frames must be in the archive sensor's codes: its black level and gain apply."""
    bits = nominal.sensor.bits
    for f in index.frames:
        if f.bits != bits:
            raise CalibrationInputError(
                f"{folder / INDEX_NAME}: frame {f.name} holds {f.bits}-bit codes, the "
                f"archive's sensor (manifest.json rig.geometry.sensor) {bits}-bit"
            )


def _projector(archive: Archive) -> ProjectorEntry:
    p = archive.nominal_rig().projector
    pats = archive.manifest.capture.patterns
    return ProjectorEntry(
        width_px=p.width,
        height_px=p.height,
        pattern_set=pats.name,
        periods_px=pats.periods_px,
        steps=pats.steps,
        directions=pats.directions,
        phase_model=(
            "I = 1/2 + m/2 cos(2 pi x / period + 2 pi step / n_steps); x = projector column "
            "(direction v) or row (direction h), pixel centres at integers; phase 0 at x = 0"
        ),
        response="linear",
        pose_source="nominal",
        camera_matrix_px=matrix3(p.K),
        rotation_world_to_projector=matrix3(p.R),
        translation_world_to_projector_mm=vector3(p.t),
    )


def build_file(solution: CalibrationSolution, flat_sha: dict[str, str]) -> CalibrationFile:
    """The calibration file's document for ``solution`` (flat-field digests given)."""
    a = solution.archive
    cameras = []
    for c in CAMERAS:
        s = solution.cameras[c]
        cameras.append(
            CameraEntry(
                name=c,  # type: ignore[arg-type]
                width_px=s.size[0],
                height_px=s.size[1],
                camera_matrix_px=matrix3(s.intrinsics.K),
                distortion_k1_k2_p1_p2_k3=tuple(float(v) for v in s.intrinsics.dist),  # type: ignore[arg-type]
                rotation_world_to_camera=matrix3(s.R),
                translation_world_to_camera_mm=vector3(s.t),
                reprojection_rms_px=s.intrinsics.rms_px,
                charuco_views=s.views,
            )
        )
    stereo = [
        StereoEntry(
            from_camera=k[0],  # type: ignore[arg-type]
            to_camera=k[1],  # type: ignore[arg-type]
            rotation=matrix3(p.R),
            translation_mm=vector3(p.t),
            reprojection_rms_px=p.rms_px,
            views=p.n_views,
        )
        for k, p in solution.stereo.items()
    ]
    flats = [
        FlatFieldEntry(
            key=key,
            camera=cam,  # type: ignore[arg-type]
            polarizer_deg=pol,
            file=flat_file_name(key),
            sha256=flat_sha[key],
            shape=(flat.relative.shape[0], flat.relative.shape[1], flat.relative.shape[2]),
            peak_dn_per_s=tuple(float(v) for v in flat.peak_dn_per_s),
            floor=flat.floor,
            source_frame=frame,
        )
        for key, (flat, cam, frame, pol) in solution.flats.items()
    ]
    colors = [
        ColorEntry(
            camera=cam,  # type: ignore[arg-type]
            chart=CHART_NAME,
            matrix_camera_to_xyz_d50=matrix3(fit.matrix_xyz_d50),
            matrix_camera_to_linear_srgb=matrix3(fit.matrix_linear_srgb),
            delta_e2000={n: float(d) for n, d in zip(fit.names, fit.delta_e2000, strict=True)},
            mean_delta_e2000=fit.mean_delta_e,
            max_delta_e2000=fit.max_delta_e,
            source_frame=frame,
        )
        for cam, (fit, frame) in solution.colors.items()
    ]
    return CalibrationFile(
        created_utc=utc_now(),
        paintscan=software_tag(),
        source=SourceEntry(
            archive=str(a.root.resolve()),
            scan_id=a.manifest.scan_id,
            manifest_sha256=solution.manifest_sha256,
            calibration_frames_sha256=(
                a.manifest.calibration.sha256 if a.manifest.calibration else None
            ),
            simulated=a.manifest.simulated,
        ),
        rig=RigEntry(
            preset=a.manifest.rig.preset or a.nominal_rig().preset.name,
            nominal_geometry_sha256=geometry_digest(a.manifest.rig.geometry),
        ),
        black_level_dn=solution.black_level_dn,
        world_frame=solution.options.world_frame,
        chart_reprojection_rms_px=solution.chart_rms_px,
        flat_view_pose=(
            solution.options.flat_view_pose if solution.options.world_frame == "flat_view" else None
        ),
        cameras=tuple(cameras),
        stereo=tuple(stereo),
        flat_fields=tuple(flats),
        color=tuple(colors),
        projector=_projector(a),
    )


def write_solution(solution: CalibrationSolution, path: Path) -> CalibrationFile:
    """Write the flat fields and then ``path`` (the JSON); return the document written."""
    path.parent.mkdir(parents=True, exist_ok=True)
    shas = {
        key: write_flat_field(path.parent / flat_file_name(key), flat)
        for key, (flat, *_) in solution.flats.items()
    }
    doc = build_file(solution, shas)
    write_calibration(path, doc)
    return doc
