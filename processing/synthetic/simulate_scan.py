"""A whole SIMULATED scan of a synthetic painting: archive(s) plus ground truth beside them.

For each requested rotation of the painting this renders the calibration frames
and every tile with the virtual rig's *true* (perturbed) rig, writes them into a
scan archive whose manifest carries only the *nominal* rig, and writes the truth
(maps, true rig, true stage positions, true calibration-target poses) into
``<archive>.truth/``.

Simulated hardware, stated plainly: the stage lands within a Gaussian error of
sigma ``STAGE_REPEATABILITY_MM`` of the commanded position and reports the
commanded position (open-loop steppers only know their step count); firmware
timestamps come from a simulated controller clock that advances by each
exposure, a fixed camera readout and a fixed move time.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, cast

import numpy as np
import numpy.typing as npt
import tifffile
import tomli_w

from processing.archive.digest import fsync_dir, path_digest, write_atomic
from processing.archive.errors import ArchiveError
from processing.archive.manifest_builder import build_manifest, utc_now
from processing.archive.models import (
    CalibrationRef,
    FirmwareEvent,
    FrameMeta,
    FringeExposureRecord,
    Painting,
    PatternSetRef,
    TileCapture,
)
from processing.archive.tiling import PlannedTile, TileGrid, extent_covered, plan_tile_grid
from processing.archive.truth import TrueTile, truth_dir_for, write_truth
from processing.archive.writer import ArchiveWriter, software_tag
from processing.exposure import ExposurePolicy
from processing.meter_mask import PaintingRect, policy_meter_masks
from processing.synthetic import metering as tile_metering
from processing.synthetic.paintings import FULL_PIXEL_MM, PaintingKind, make_painting
from processing.virtual_rig.calibration import CalibrationKind, CalibrationSet, render_calibration
from processing.virtual_rig.contact_sheet import contact_sheet
from processing.virtual_rig.painting import PaintingTruth
from processing.virtual_rig.render import render_tile
from processing.virtual_rig.rig import Preset, Rig, nominal_rig, perturbed_rig
from processing.virtual_rig.rig_file import rig_to_dict
from processing.virtual_rig.routine import Exposures, FrameSpec, PatternSet

#: The paper's tile: "the cameras capture an area of roughly 180 x 100 mm".
TILE_FOOTPRINT_MM = (180.0, 100.0)
STAGE_REPEATABILITY_MM = 0.02
MOVE_TIME_MS = 4000.0
READOUT_MS = 600.0
#: Margin between the frame's origin and the painting at any rotation, mm.
FRAME_MARGIN_MM = 20.0
CALIBRATION_KINDS: tuple[CalibrationKind, ...] = ("charuco", "spectralon", "colorchecker_sg")

Progress = Callable[[str, int, int], None]
Rotation = Literal[0, 90, 180, 270]


@dataclass(frozen=True)
class SimulationRequest:
    """What to simulate. ``tiles`` is (columns, rows) at rotation 0."""

    out: Path
    preset: str = "eighth"
    painting: PaintingKind = "sunflowers"
    size_mm: tuple[float, float] | None = None
    tiles: tuple[int, int] | None = None
    overlap: float = 0.3
    rotations: tuple[int, ...] = (0,)
    patterns: Literal["paper", "multi"] = "paper"
    polarizer_angles: tuple[float, ...] = (0.0, 90.0)
    seed: int = 0
    workers: int = 1
    noise: bool = True
    charuco_poses: int = 9
    contact_sheet: bool = True
    #: "metered": each tile's fringe exposure and brackets from its colour frames, as the
    #: edge does (``processing.exposure``); "fixed": the nominal 0.04 s, no brackets.
    exposure: Literal["fixed", "metered"] = "metered"
    exposure_policy: ExposurePolicy = field(default_factory=ExposurePolicy)


@dataclass(frozen=True)
class ScanWritten:
    """One archive written by the simulator."""

    rotation_deg: int
    archive: Path
    truth: Path
    grid: tuple[int, int]
    frames: int
    bytes: int
    contact_sheet: Path | None
    #: SIMULATED controller clock over the whole scan: moves, exposures, readouts, s.
    capture_s: float = 0.0
    #: Sum of every frame's exposure time, s (the light dose's on-time).
    exposure_s: float = 0.0
    #: Tiles whose metering asked for an exposure bracket.
    bracketed_tiles: int = 0


@dataclass(frozen=True)
class SimulationSummary:
    """Everything the simulator wrote."""

    painting_size_mm: tuple[float, float]
    pixel_mm: float
    scans: tuple[ScanWritten, ...]


def painting_size(req: SimulationRequest) -> tuple[float, float]:
    """The painting's (width, height) mm: as asked, or what the requested tiles cover."""
    if req.size_mm is not None:
        return req.size_mm
    cols, rows = req.tiles or (2, 2)
    tw, th = TILE_FOOTPRINT_MM
    return extent_covered(cols, tw, req.overlap), extent_covered(rows, th, req.overlap)


def plan_for(truth: PaintingTruth, req: SimulationRequest) -> TileGrid:
    """The tile grid over the painting as hung for this rotation."""
    w, h = truth.size_mm
    forced = req.tiles if truth.rotation_deg in (0, 180) else None
    return plan_tile_grid(
        x0_mm=truth.origin_x_mm,
        y0_mm=truth.origin_y_mm,
        width_mm=w,
        height_mm=h,
        tile_width_mm=TILE_FOOTPRINT_MM[0],
        tile_height_mm=TILE_FOOTPRINT_MM[1],
        overlap=req.overlap,
        cols=None if forced is None else forced[0],
        rows=None if forced is None else forced[1],
    )


def planned_shape(spec: FrameSpec, rig: Rig) -> tuple[int, ...]:
    """Array shape of a frame: (H, W) for fringes and 3D-camera darks, else (H, W, 3)."""
    cam = rig.camera(spec.camera)
    mono = spec.kind == "fringe" or (spec.kind == "dark" and spec.camera != "gloss")
    return (cam.height, cam.width) if mono else (cam.height, cam.width, 3)


def _pattern_set(name: str) -> PatternSet:
    return PatternSet.paper() if name == "paper" else PatternSet.multi_frequency()


def _firmware_events(routine: Sequence[FrameSpec], t0_ms: float) -> tuple[FirmwareEvent, ...]:
    """Events a controller would report for the routine (SIMULATED clock)."""
    t = t0_ms + MOVE_TIME_MS
    events = [FirmwareEvent(kind="move_done", t_ms=t)]
    led_on = False
    for spec in routine:
        if spec.kind == "gloss":
            events.append(FirmwareEvent(kind="polarizer_at", t_ms=t, value=spec.polarizer_deg))
            if not led_on:
                events.append(FirmwareEvent(kind="led_on", t_ms=t, value=spec.led_level))
                led_on = True
        elif led_on:
            events.append(FirmwareEvent(kind="led_off", t_ms=t))
            led_on = False
        if spec.projector_on:
            events.append(FirmwareEvent(kind="projector_pattern", t_ms=t, frame=spec.name))
        events.append(FirmwareEvent(kind="exposure_start", t_ms=t, frame=spec.name))
        t += spec.exposure_s * 1000.0
        events.append(FirmwareEvent(kind="exposure_end", t_ms=t, frame=spec.name))
        t += READOUT_MS
    if led_on:
        events.append(FirmwareEvent(kind="led_off", t_ms=t))
    return tuple(events)


def _write_calibration(
    folder: Path, sets: Sequence[CalibrationSet], software: str, *, bits: int
) -> tuple[dict[str, object], list[dict[str, object]]]:
    """Calibration frames as 16-bit TIFF plus calibration.json; returns (index, truth poses)."""
    frames_index: list[dict[str, object]] = []
    poses: list[dict[str, object]] = []
    index: dict[str, object] = {"simulated": True, "frames": frames_index}
    for cs in sets:
        for f in cs.frames:
            rel = Path(cs.kind) / f.camera / f"{f.name}.tiff"
            path = folder / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            meta = {
                "name": f.name,
                "camera": f.camera,
                "kind": f.kind,
                "pose_index": f.pose_index,
                "exposure_s": f.exposure_s,
                "polarizer_deg": f.polarizer_deg,
                "bits": bits,
                "simulated": True,
            }
            tifffile.imwrite(
                path,
                f.image,
                photometric="rgb" if f.image.ndim == 3 else "minisblack",
                description=json.dumps({"paintscan_calibration_frame": meta}),
                metadata=None,
                software=software,
            )
            frames_index.append({"file": rel.as_posix(), **meta})
            poses.append({"name": f.name, "board_to_world": f.board_to_world.tolist()})
        if cs.board is not None:
            b = cs.board
            index["charuco_board"] = {
                "squares_x": b.squares_x,
                "squares_y": b.squares_y,
                "square_mm": b.square_mm,
                "marker_mm": b.marker_mm,
                "dictionary": b.dictionary,
            }
        if cs.patches:
            index["colorchecker_sg"] = [
                {"name": p.name, "xyY_d50": list(p.xyy_d50), "nominal_centre_mm": list(p.centre_mm)}
                for p in cs.patches
            ]
    write_atomic(folder / "calibration.json", (json.dumps(index, indent=2) + "\n").encode())
    fsync_dir(folder)
    return index, poses


def write_simulated_calibration(
    folder: Path,
    rig: Rig,
    *,
    seed: int,
    charuco_poses: int = 9,
    noise: bool = True,
    progress: Callable[[str, int, int], None] | None = None,
) -> list[dict[str, object]]:
    """Render a SIMULATED calibration session (ChArUco, Spectralon, ColorChecker SG).

    The frames are what ``rig`` (the as-built rig the scan's cameras use) would
    capture of the targets, written into ``folder`` with its calibration.json.
    Returns the true target poses, which belong in the truth folder only.
    """
    folder.mkdir(parents=True, exist_ok=True)
    sets = []
    for k, kind in enumerate(CALIBRATION_KINDS):
        if progress:
            progress(kind, k, len(CALIBRATION_KINDS))
        sets.append(
            render_calibration(
                rig, kind=kind, seed=seed + 7919 * k, n_poses=charuco_poses, noise=noise
            )
        )
    _, poses = _write_calibration(folder, sets, software_tag(), bits=rig.sensor.bits)
    return poses


def _tee_for_sheet(
    frames: Iterator[tuple[FrameSpec, npt.NDArray[np.uint16]]],
    keep: list[tuple[FrameSpec, npt.NDArray[np.uint16]]] | None,
    max_width: int = 1200,
) -> Iterator[tuple[FrameSpec, npt.NDArray[np.uint16]]]:
    for spec, img in frames:
        if keep is not None:
            k = max(1, img.shape[1] // max_width)
            keep.append((spec, np.ascontiguousarray(img[::k, ::k])))
        yield spec, img


def _simulate_one(
    req: SimulationRequest,
    upright: PaintingTruth,
    rotation: int,
    archive: Path,
    progress: Progress | None,
) -> ScanWritten:
    truth = upright.rotated(rotation)
    preset = Preset.named(req.preset)
    nominal = nominal_rig(preset)
    # One as-built rig for the whole session: the same scanner scans every rotation.
    true_rig = perturbed_rig(preset, req.seed)
    grid = plan_for(truth, req)
    patterns = _pattern_set(req.patterns)
    exposures = Exposures()
    routine, optional = tile_metering.planned_routine(
        patterns, req.polarizer_angles, req.exposure, req.exposure_policy, exposures
    )
    bits = true_rig.sensor.bits
    metas = [FrameMeta.from_spec(s, simulated=True, bits=bits) for s in routine]
    metered = req.exposure == "metered"
    rect = PaintingRect(truth.origin_x_mm, truth.origin_y_mm, *truth.size_mm)
    if metered:  # before anything is written: every tile must meter some painting
        tile_metering.check_tiles_see_painting(nominal, grid, rect, req.exposure_policy)

    for folder in (archive, truth_dir_for(archive)):
        if folder.exists() and any(folder.iterdir()):
            raise ArchiveError(f"{folder}: already exists and is not empty")
    cal_dir = archive / "calibration"

    def cal_progress(kind: str, k: int, n: int) -> None:
        if progress:
            progress(f"rot{rotation:03d} calibration {kind}", k, n)

    poses = write_simulated_calibration(
        cal_dir,
        true_rig,
        seed=req.seed,
        charuco_poses=req.charuco_poses,
        noise=req.noise,
        progress=cal_progress,
    )

    manifest = build_manifest(
        painting=Painting(
            name=truth.name,
            width_mm=truth.size_mm[0],
            height_mm=truth.size_mm[1],
            origin_x_mm=truth.origin_x_mm,
            origin_y_mm=truth.origin_y_mm,
            rotation_deg=cast(Rotation, rotation),
        ),
        rig_geometry=rig_to_dict(nominal),
        rig_preset=preset.name,
        grid=grid,
        frames=[(m, planned_shape(s, nominal)) for m, s in zip(metas, routine, strict=True)],
        patterns=PatternSetRef(
            name=req.patterns,
            periods_px=patterns.periods,
            steps=patterns.steps,
            directions=patterns.directions,
        ),
        polarizer_deg=req.polarizer_angles,
        led_level=max((s.led_level for s in routine if s.kind == "gloss"), default=0.0),
        exposures_s={
            "fringe": exposures.fringe_s,
            "color": exposures.color_s,
            "gloss": exposures.gloss_s,
            "dark": exposures.dark_s,
        },
        simulated=True,
        calibration=CalibrationRef(kind="frames", path="calibration", sha256=path_digest(cal_dir)),
        fringe_exposure=req.exposure,
        optional_frames=optional,
    )
    writer = ArchiveWriter.create(archive, manifest)
    rng = np.random.default_rng([req.seed, rotation, 0x57A6E])
    true_tiles: list[TrueTile] = []
    sheet_frames: list[tuple[FrameSpec, npt.NDArray[np.uint16]]] = []
    n_frames = 0
    t_ms = 0.0
    exposure_total = 0.0
    bracketed = 0
    for planned in grid.tiles:
        if progress:
            progress(f"rot{rotation:03d} tile {planned.tile_id}", planned.index, len(grid.tiles))
        true_xy = _true_position(planned, rng)
        start = utc_now()
        # The edge meters with the nominal rig (its sensor constants, and its geometry for
        # the painting's masks at the commanded position); the as-built one is truth.
        metering = tile_metering.MeteredTileRender(
            patterns,
            req.polarizer_angles,
            req.exposure_policy,
            nominal.sensor,
            exposures,
            masks=policy_meter_masks(
                nominal, (planned.x_mm, planned.y_mm), rect, req.exposure_policy
            )
            if metered
            else None,
        )
        rendered = render_tile(
            truth,
            true_rig,
            true_xy,
            metering.first_frames() if metered else routine,
            seed=req.seed * 1_000_003 + rotation * 1009 + planned.index,
            noise=req.noise,
            workers=req.workers,
            then=metering.rest_of_routine if metered else None,
        )
        keep = sheet_frames if (planned.index == 0 and req.contact_sheet) else None
        with writer.begin_tile(planned.tile_id) as tile:
            for sp, img in _tee_for_sheet(rendered, keep):
                tile.add(FrameMeta.from_spec(sp, simulated=True, bits=bits), img)
            done = metering.routine if metered else routine
            events = _firmware_events(done, t_ms)
            result = metering.result
            tile.commit(
                TileCapture(
                    stage_commanded_mm=(planned.x_mm, planned.y_mm),
                    stage_reported_mm=(planned.x_mm, planned.y_mm),
                    capture_start_utc=start,
                    capture_end_utc=utc_now(),
                    events=events,
                    fringe_exposure=None
                    if result is None
                    else FringeExposureRecord.model_validate(result.record()),
                )
            )
        n_frames += len(done)
        exposure_total += sum(s.exposure_s for s in done)
        bracketed += bool(result is not None and result.brackets)
        t_ms = events[-1].t_ms
        true_tiles.append(TrueTile(planned.tile_id, (planned.x_mm, planned.y_mm), true_xy))
    if progress:
        progress(f"rot{rotation:03d} truth", len(grid.tiles), len(grid.tiles))
    truth_dir = write_truth(
        archive,
        truth,
        upright_size_mm=upright.size_mm,
        generator={"painting": req.painting, "seed": req.seed, "preset": preset.name},
        rig_toml=tomli_w.dumps(rig_to_dict(true_rig)).encode(),
        tiles=true_tiles,
    )
    write_atomic(truth_dir / "calibration_poses.json", (json.dumps(poses) + "\n").encode())
    sheet = None
    if sheet_frames:
        first = grid.tiles[0]
        tw, th = TILE_FOOTPRINT_MM
        crop = truth.cropped_mm(
            first.x_mm - tw / 2, first.y_mm - th / 2, first.x_mm + tw / 2, first.y_mm + th / 2
        )
        sheet = contact_sheet(
            sheet_frames,
            crop,
            truth_dir / f"contact_sheet_{first.tile_id}.png",
            black_level_dn=true_rig.sensor.black_level_dn,
            title=f"paintscan SIMULATED scan: {truth.name}, rotation {rotation} deg, "
            f"tile {first.tile_id}",
        )
    size = sum(p.stat().st_size for p in archive.rglob("*") if p.is_file())
    return ScanWritten(
        rotation_deg=rotation,
        archive=archive,
        truth=truth_dir_for(archive),
        grid=(grid.cols, grid.rows),
        frames=n_frames,
        bytes=size,
        contact_sheet=sheet,
        capture_s=t_ms / 1000.0,
        exposure_s=exposure_total,
        bracketed_tiles=bracketed,
    )


def _true_position(planned: PlannedTile, rng: np.random.Generator) -> tuple[float, float]:
    dx, dy = rng.normal(0.0, STAGE_REPEATABILITY_MM, 2)
    return planned.x_mm + float(dx), planned.y_mm + float(dy)


def simulate_scan(req: SimulationRequest, *, progress: Progress | None = None) -> SimulationSummary:
    """Render and write the whole simulated scan described by ``req``.

    One archive per rotation: ``OUT`` itself for a single rotation, else
    ``OUT/rot000``, ``OUT/rot090``, ...; each with ``<archive>.truth`` beside it.
    """
    preset = Preset.named(req.preset)
    pixel_mm = FULL_PIXEL_MM / preset.scale
    w, h = painting_size(req)
    # Refuse an impossible grid before spending time on the painting.
    plan_tile_grid(
        x0_mm=0.0,
        y0_mm=0.0,
        width_mm=w,
        height_mm=h,
        tile_width_mm=TILE_FOOTPRINT_MM[0],
        tile_height_mm=TILE_FOOTPRINT_MM[1],
        overlap=req.overlap,
        cols=None if req.tiles is None else req.tiles[0],
        rows=None if req.tiles is None else req.tiles[1],
    )
    if progress:
        progress("painting", 0, 1)
    upright = make_painting(req.painting, size_mm=(w, h), pixel_mm=pixel_mm, seed=req.seed)
    # Hang it so that its centre stays put and every rotation stays on the frame.
    half = max(upright.size_mm) / 2.0 + FRAME_MARGIN_MM
    upright = upright.moved_to(half - upright.size_mm[0] / 2.0, half - upright.size_mm[1] / 2.0)
    scans = []
    for rot in req.rotations:
        archive = req.out if len(req.rotations) == 1 else req.out / f"rot{rot:03d}"
        scans.append(_simulate_one(req, upright, rot, archive, progress))
    return SimulationSummary(
        painting_size_mm=upright.size_mm, pixel_mm=pixel_mm, scans=tuple(scans)
    )
