"""One tile of a scan archive → its maps (height, color, gloss, masks, quality, valid).

``TileCalibration`` is what processing needs from the calibration: the
calibrated cameras (``TileGeometry``), the colour corrections and the sensor
constants. ``load_tile_calibration`` builds it from a calibration file and
refuses one that does not match the archive. ``process_tile`` runs one tile;
``write_tile`` puts its maps in the tile-maps format (``docs/tile-maps.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt
import tifffile

from processing.archive.errors import ArchiveError
from processing.archive.reader import Archive, TileView
from processing.reconstruct.errors import (
    CalibrationMismatchError,
    FrameInputError,
    ReconstructError,
)
from processing.reconstruct.geometry import TileGeometry
from processing.reconstruct.gloss import design_path_mm, normalise_min_max
from processing.reconstruct.gloss_step import tile_gloss
from processing.reconstruct.height import (
    FrameSource,
    FringeSet,
    HeightResult,
    SensorParams,
    fringe_set_from_names,
    quality_from_sigma,
    reconstruct_height,
)
from processing.reconstruct.height_grid import FULL_PIXEL_MM, GridSpec, sample_camera_map, tile_grid
from processing.reconstruct.options import ProcessOptions
from processing.reconstruct.smoothing import denoise_height, grid_neighbour_correlation
from processing.tile_maps import TileMaps, TileMapsInfo, write_tile_maps

F32 = npt.NDArray[np.float32]
BoolArray = npt.NDArray[np.bool_]
GLOSS_NORMALISED_FILE = "gloss_normalised.tif"
GLOSS_PER_PIXEL_FILE = "gloss_per_pixel.tif"


@dataclass(frozen=True, eq=False)
class ColorCorrection:
    """One camera's flat field and camera → linear sRGB matrix."""

    flat: object  # processing.calibration.flat_field.FlatField (imported lazily)
    matrix_to_linear_srgb: npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class TileCalibration:
    """What tile reconstruction takes from the calibration (stage at (0, 0))."""

    geometry: TileGeometry
    sensor: SensorParams
    color_left: ColorCorrection | None
    source: str


def load_tile_calibration(archive: Archive, path: Path) -> TileCalibration:
    """The calibration file at ``path`` for ``archive``; mismatches raise, naming the file."""
    from processing.calibration.calibration_file import load_flat_field, read_calibration
    from processing.calibration.errors import CalibrationError
    from processing.calibration.rig_match import calibrated_rig, check_calibration_matches

    try:
        cal = read_calibration(path)
        check_calibration_matches(cal, archive.manifest, where=str(path))
        rig = calibrated_rig(cal, archive.nominal_rig())
        entry = cal.color_entry("left")
        flat = load_flat_field(path, cal, "left")
    except CalibrationError as exc:
        raise CalibrationMismatchError(str(exc)) from exc
    sensor = SensorParams(
        black_level_dn=cal.black_level_dn,
        saturation_dn=rig.sensor.max_dn,
        gain_e_per_dn=rig.sensor.gain_e_per_dn,
        read_noise_e=rig.sensor.read_noise_e,
    )
    color = ColorCorrection(flat, np.asarray(entry.matrix_camera_to_linear_srgb, np.float64))
    return TileCalibration(TileGeometry.from_rig(rig), sensor, color, str(path))


def default_calibration_path(archive: Archive) -> Path:
    """The manifest's calibration file, else ``<archive>.calibration/calibration.json``."""
    ref = archive.manifest.calibration
    if ref is not None and ref.kind == "file":
        p = archive.calibration_path()
        if p is not None:
            return p
    return archive.root.with_name(archive.root.name + ".calibration") / "calibration.json"


@dataclass(frozen=True, eq=False)
class TileProducts:
    """Everything reconstructed for one tile, on ``height.grid``, (rows, cols[, 3]).

    ``gloss`` is the corrected gloss after denoise (``ProcessOptions.gloss_denoise_mm``)
    and infill of masked pixels, relative; ``gloss_uninfilled`` before infill;
    ``gloss_per_pixel`` before denoise and infill (each pixel's own corrected value,
    NaN where not measured); ``gloss_normalised`` min–max normalised over
    the unmasked pixels; ``mask_infilled`` every pixel whose gloss was infilled
    (normal, shadow, mirror lobe off the panel, lobe cut by an unresolved normal,
    correction undefined);
    ``color_linear`` linear sRGB reflectance (None without a colour calibration).
    """

    tile_id: str
    stage_mm: tuple[float, float]
    stage_commanded_mm: tuple[float, float]
    stage_reported_mm: tuple[float, float] | None
    height: HeightResult
    gloss: F32
    gloss_uninfilled: F32
    gloss_per_pixel: F32
    gloss_normalised: F32
    mask_normal: BoolArray
    mask_shadow: BoolArray
    mask_infilled: BoolArray
    color_linear: F32 | None


class _Frames:
    """Frame access that names the tile and the file on every failure."""

    def __init__(self, tile: TileView, calibration: TileCalibration) -> None:
        self.tile = tile
        g = calibration.geometry
        self.shapes = {
            "left": (g.left.height, g.left.width),
            "right": (g.right.height, g.right.width),
            "gloss": (g.gloss.height, g.gloss.width),
        }

    def __call__(self, name: str) -> npt.NDArray[np.uint16]:
        tid = self.tile.tile_id
        try:
            entry = self.tile.entry(name)
        except ArchiveError as exc:
            raise FrameInputError(f"tile {tid}: frame {name!r} missing from tile.json") from exc
        where = f"tile {tid}: {self.tile.path / entry.file}"
        try:
            arr = self.tile.frame(name)
        except (ArchiveError, OSError, ValueError) as exc:
            raise FrameInputError(f"{where}: cannot be used ({exc})") from exc
        expect = self.shapes[entry.meta.camera]
        if tuple(arr.shape[:2]) != expect:
            raise FrameInputError(
                f"{where}: frame is {arr.shape[1]} x {arr.shape[0]} px, the calibrated "
                f"{entry.meta.camera} camera is {expect[1]} x {expect[0]}"
            )
        return arr

    def exposure_s(self, name: str) -> float:
        return float(self.tile.entry(name).meta.exposure_s)


def fringe_set(archive: Archive, tile: TileView) -> FringeSet:
    """The archive's pattern set, checked against the tile's frames (with its exposure brackets)."""
    p = archive.manifest.capture.patterns
    names = [e.meta.name for e in tile.record.frames]
    exposures = {e.meta.name: e.meta.exposure_s for e in tile.record.frames}
    try:
        return fringe_set_from_names(names, p.periods_px, p.steps, exposures)
    except FrameInputError as exc:
        raise FrameInputError(f"tile {tile.tile_id}: {exc}") from exc


def process_tile(
    archive: Archive,
    tile_id: str,
    calibration: TileCalibration,
    options: ProcessOptions | None = None,
) -> TileProducts:
    """Reconstruct one tile of an archive (raises ``ReconstructError`` naming tile and file)."""
    try:
        tile = archive.tile(tile_id)
    except ArchiveError as exc:
        raise FrameInputError(str(exc)) from exc
    frames = _Frames(tile, calibration)
    cap = tile.record.capture
    angles = tuple(
        float(e.meta.polarizer_deg)
        for e in tile.record.frames
        if e.meta.kind == "gloss" and e.meta.polarizer_deg is not None
    )
    color_exposure = frames.exposure_s("left_color") if calibration.color_left else None
    products = reconstruct_tile(
        frames,
        tile_id=tile_id,
        fringes=fringe_set(archive, tile),
        polarizer_angles=angles,
        stage_mm=cap.stage_reported_mm or cap.stage_commanded_mm,
        calibration=calibration,
        options=options,
        color_exposure_s=color_exposure,
    )
    return replace(
        products,
        stage_commanded_mm=cap.stage_commanded_mm,
        stage_reported_mm=cap.stage_reported_mm,
    )


def reconstruct_tile(
    frames: FrameSource,
    *,
    tile_id: str,
    fringes: FringeSet,
    polarizer_angles: tuple[float, ...],
    stage_mm: tuple[float, float],
    calibration: TileCalibration,
    options: ProcessOptions | None = None,
    color_exposure_s: float | None = None,
) -> TileProducts:
    """Reconstruct one tile from its frames (``frames``: name → raw uint16 array).

    Parameters
    ----------
    frames : callable name → (H, W) or (H, W, 3) uint16
    tile_id : for messages
    fringes : the pattern set's fringe frames
    polarizer_angles : gloss frames present (degrees; 0 and 90 needed, 45 used if present)
    stage_mm : stage position of the tile (reported, else commanded), mm
    calibration : TileCalibration (stage at (0, 0))
    color_exposure_s : exposure of ``left_color`` (needed with a colour calibration)
    """
    opts = options or ProcessOptions()
    if 0.0 not in polarizer_angles or 90.0 not in polarizer_angles:
        raise FrameInputError(f"tile {tile_id}: gloss frames at 0° and 90° are needed")
    geo = calibration.geometry.at_stage(stage_mm)
    scale = calibration.geometry.preset_scale
    pixel_mm = FULL_PIXEL_MM / scale
    grid = tile_grid((geo.left, geo.right, geo.gloss), pixel_mm=pixel_mm)
    height = reconstruct_height(
        frames,
        fringes,
        geo,
        grid,
        sensor=calibration.sensor,
        unwrap=opts.unwrap,
        smoothing_px=opts.phase_smoothing_full_px * scale,
        threads=opts.threads,
    )
    gm = tile_gloss(
        frames,
        polarizer_angles,
        height,
        geo,
        grid,
        black_level_dn=calibration.sensor.black_level_dn,
        gain_e_per_dn=calibration.sensor.gain_e_per_dn,
        design_path_mm=design_path_mm(geo, stage_mm),
        options=opts,
        saturation_dn=calibration.sensor.saturation_dn,
    )
    color = None
    if calibration.color_left is not None:
        if color_exposure_s is None:
            raise FrameInputError(f"tile {tile_id}: exposure of left_color unknown")
        color = _color(frames, calibration, color_exposure_s, geo, grid, height.z_um)
    if opts.height_denoise_above_um is not None:  # the height map only: gloss used the raw one
        height = denoised_height(
            height,
            opts.height_denoise_above_um,
            opts.phase_smoothing_full_px * scale,
            threads=opts.threads,
        )
    return TileProducts(
        tile_id=tile_id,
        stage_mm=(float(stage_mm[0]), float(stage_mm[1])),
        stage_commanded_mm=(float(stage_mm[0]), float(stage_mm[1])),
        stage_reported_mm=None,
        height=height,
        gloss=gm.gloss,
        gloss_uninfilled=gm.gloss_uninfilled,
        gloss_per_pixel=gm.gloss_per_pixel,
        gloss_normalised=normalise_min_max(gm.gloss, ~gm.mask_infilled & height.valid),
        mask_normal=gm.mask_normal,
        mask_shadow=gm.mask_shadow,
        mask_infilled=gm.mask_infilled,
        color_linear=color,
    )


def denoised_height(
    height: HeightResult, above_um: float, phase_smoothing_px: float, *, threads: int = 1
) -> HeightResult:
    """``height`` after ``denoise_height`` of its pixels with σ > ``above_um`` (σ, quality too).

    ``phase_smoothing_px`` (camera px) sets the correlation of neighbouring cells' noise.
    """
    z, s = denoise_height(
        height.z_um,
        height.sigma_um,
        height.valid,
        sigma_px=1.0,
        above_um=above_um,
        neighbour_correlation=grid_neighbour_correlation(phase_smoothing_px),
        threads=threads,
    )
    return replace(height, z_um=z, sigma_um=s, quality=quality_from_sigma(s, height.valid))


def _color(
    frames: FrameSource,
    calibration: TileCalibration,
    exposure_s: float,
    geo: TileGeometry,
    grid: GridSpec,
    z_um: F32,
) -> F32:
    from processing.calibration.flat_field import FlatField
    from processing.reconstruct.color import corrected_color

    cc = calibration.color_left
    assert cc is not None and isinstance(cc.flat, FlatField)
    img = corrected_color(
        frames("left_color"),
        flat=cc.flat,
        matrix=cc.matrix_to_linear_srgb,
        black_level_dn=calibration.sensor.black_level_dn,
        exposure_s=exposure_s,
    )
    return sample_camera_map(img, geo.left, grid, z_um * np.float32(1e-3))


def write_tile(
    folder: Path,
    products: TileProducts,
    *,
    row: int,
    col: int,
    simulated: bool,
    write_exr: bool = True,
) -> None:
    """Write one tile's maps in the tile-maps format, plus ``gloss_normalised.tif`` and
    ``gloss_per_pixel.tif`` (the corrected gloss before denoise and infill, NaN = not measured).
    """
    if products.color_linear is None:
        raise ReconstructError(f"tile {products.tile_id}: no colour calibration, cannot write")
    h = products.height
    g = h.grid
    info = TileMapsInfo(
        tile_id=products.tile_id,
        row=row,
        col=col,
        stage_commanded_mm=products.stage_commanded_mm,
        stage_reported_mm=products.stage_reported_mm,
        pixel_mm=g.pixel_mm,
        shape=(g.rows, g.cols),
        origin_mm=(g.origin_x_mm, g.origin_y_mm),
        color_dtype="float32",
        simulated=simulated,
        units={
            "color_linear": "reflectance, linear sRGB (float32: 1 = white)",
            "height_um": "um above the calibrated painting plane z = 0",
            "gloss": "relative (corrected, denoised, masked pixels infilled)",
            "quality": "0-1 = 1/(1 + (sigma_height / 10 um)^2)",
        },
    )
    maps = TileMaps(
        info=info,
        color_linear=np.nan_to_num(products.color_linear, nan=0.0).astype(np.float32),
        height_um=h.z_um.astype(np.float32),
        gloss=products.gloss.astype(np.float32),
        mask_normal=products.mask_normal.astype(np.uint8),
        mask_shadow=products.mask_shadow.astype(np.uint8),
        quality=h.quality.astype(np.float32),
        valid=h.valid.astype(np.uint8),
        mask_infilled=products.mask_infilled.astype(np.uint8),
    )
    folder.mkdir(parents=True, exist_ok=True)
    per_cm = 10.0 / g.pixel_mm
    extra = (
        (GLOSS_NORMALISED_FILE, products.gloss_normalised, "0-1 (min-max over unmasked pixels)"),
        (
            GLOSS_PER_PIXEL_FILE,
            products.gloss_per_pixel,
            "relative (corrected, per pixel: not denoised, not infilled; NaN = not measured)",
        ),
    )
    for name, image, unit in extra:
        tifffile.imwrite(
            folder / name,
            image.astype(np.float32),
            bigtiff=True,
            tile=(256, 256),
            compression="zlib",
            resolution=(per_cm, per_cm),
            resolutionunit="CENTIMETER",
            metadata={"unit": unit, "pixel_mm": g.pixel_mm},
        )
    write_tile_maps(folder, maps, exr=write_exr)  # tile.json last: the tile is done
