"""Calibration frames of the virtual rig: ChArUco views, a Spectralon frame, a ColorChecker SG.

ChArUco boards are drawn by OpenCV (``cv2.aruco.CharucoBoard.generateImage``)
into a texture and ray-cast through each camera's true model onto the
board's plane, so OpenCV's detector and calibration recover the true
intrinsics and poses. The Spectralon and ColorChecker frames are flat
paintings rendered by the tile renderer itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import colour
import cv2
import numpy as np
import numpy.typing as npt

from processing.virtual_rig.errors import RenderError
from processing.virtual_rig.optics import polygon_vector_irradiance
from processing.virtual_rig.painting import PaintingTruth
from processing.virtual_rig.render import render_tile
from processing.virtual_rig.rig import CameraModel, Rig
from processing.virtual_rig.routine import Exposures, FrameSpec
from processing.virtual_rig.sensor import expose, frame_rng, sensor_illuminance_per_luminance
from processing.virtual_rig.shading import pixel_rays

F64 = npt.NDArray[np.float64]
U16 = npt.NDArray[np.uint16]
CalibrationKind = Literal["charuco", "spectralon", "colorchecker_sg"]

SPECTRALON_ALBEDO = 0.99
COLORCHECKER_NAME = "ColorCheckerSG - After November 2014"
#: The ColorChecker SG (14 × 10 patches) scaled to fit one tile: 11 mm pitch, 9 mm patches.
SG_PITCH_MM = 11.0
SG_PATCH_MM = 9.0
SG_SURROUND_ALBEDO = 0.18


@dataclass(frozen=True)
class CharucoSpec:
    """A ChArUco board: what OpenCV needs to detect it and its size in mm."""

    squares_x: int = 12
    squares_y: int = 8
    square_mm: float = 14.0
    marker_mm: float = 10.5
    dictionary: str = "DICT_5X5_250"

    def opencv_board(self) -> cv2.aruco.CharucoBoard:
        """The board as ``cv2.aruco.CharucoBoard`` (object points in mm, origin top-left)."""
        dic = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y), self.square_mm, self.marker_mm, dic
        )

    @property
    def size_mm(self) -> tuple[float, float]:
        """(width, height) of the board, mm."""
        return self.squares_x * self.square_mm, self.squares_y * self.square_mm


@dataclass(frozen=True, eq=False)
class CalibrationFrame:
    """One calibration image, with its (SIMULATED) ground truth for tests.

    ``board_to_world`` is the true 4×4 pose of the target's frame (origin at the
    board's top-left corner, x along its squares, y down them) in world mm;
    reconstruction must not read it.
    """

    name: str
    camera: str
    kind: CalibrationKind
    pose_index: int
    image: U16
    exposure_s: float
    polarizer_deg: float | None
    board_to_world: F64


@dataclass(frozen=True)
class ColorCheckerPatch:
    """One ColorChecker SG patch: reference xyY (D50), linear-sRGB albedo, world centre."""

    name: str
    xyy_d50: tuple[float, float, float]
    albedo_rgb: tuple[float, float, float]
    centre_mm: tuple[float, float]


@dataclass(frozen=True, eq=False)
class CalibrationSet:
    """The frames of one calibration kind, with the target's definition."""

    kind: CalibrationKind
    frames: tuple[CalibrationFrame, ...]
    board: CharucoSpec | None = None
    patches: tuple[ColorCheckerPatch, ...] = ()


def _pose(rx_deg: float, ry_deg: float, rz_deg: float, centre: F64, spec: CharucoSpec) -> F64:
    rot, _ = cv2.Rodrigues(np.radians([rx_deg, ry_deg, rz_deg]))
    w, h = spec.size_mm
    origin = centre - rot @ np.array([w / 2, h / 2, 0.0])
    m = np.eye(4)
    m[:3, :3] = rot
    m[:3, 3] = origin
    return m


def charuco_poses(n: int, seed: int, spec: CharucoSpec) -> list[F64]:
    """``n`` board poses: flat, then tilted up to ~25° about x and y, jittered by the seed."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xC4A]))
    tilts = [
        (0, 0, 0),
        (22, 0, 3),
        (-22, 0, -3),
        (0, 22, 5),
        (0, -22, -5),
        (16, 16, 8),
        (-16, 16, -8),
        (16, -16, 4),
        (-16, -16, -4),
    ]
    poses = []
    for i in range(n):
        rx, ry, rz = tilts[i % len(tilts)]
        jitter = rng.normal(0.0, 2.0, 3)
        centre = np.array([rng.normal(0.0, 8.0), rng.normal(0.0, 6.0), 0.0])
        poses.append(_pose(rx + jitter[0], ry + jitter[1], rz + jitter[2], centre, spec))
    return poses


def _board_texture(spec: CharucoSpec, px_per_mm: float) -> npt.NDArray[np.float32]:
    w, h = spec.size_mm
    img = spec.opencv_board().generateImage(
        (round(w * px_per_mm), round(h * px_per_mm)), marginSize=0, borderBits=1
    )
    return (0.04 + 0.86 * (img.astype(np.float32) / 255.0)).astype(
        np.float32
    )  # ink 4 %, paper 90 %


def render_plane_target(
    cam: CameraModel,
    rig: Rig,
    texture: npt.NDArray[np.float32],
    px_per_mm: float,
    board_to_world: F64,
) -> npt.NDArray[np.float32]:
    """Sensor lux (H, W) of a matte planar target seen by ``cam``.

    The target is lit by the projector's full white (3D cameras) or by the
    LED panel (gloss camera, unpolarised diffuse light through the analyser);
    outside the texture the target is black. Shadows are ignored (flat target).
    """
    rot, origin = board_to_world[:3, :3], board_to_world[:3, 3]
    normal = rot[:, 2]
    dirs, cos4 = pixel_rays(cam, 0, cam.height)
    c = cam.centre
    t = ((origin - c) @ normal) / (dirs @ normal)
    q = c + t[..., None] * dirs
    bx = (q - origin) @ rot[:, 0]
    by = (q - origin) @ rot[:, 1]
    albedo = cv2.remap(
        texture,
        (bx * px_per_mm - 0.5).astype(np.float32),
        (by * px_per_mm - 0.5).astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(0.0, 0.0, 0.0, 0.0),
    )
    facing = normal if normal[2] > 0 else -normal
    if cam.name == "gloss":
        panel = rig.led_panel
        to_c = panel.corners()[None, None] - q[..., None, :]
        phi = polygon_vector_irradiance(to_c)
        irr = panel.luminance_cd_m2 * np.clip(phi @ facing, 0.0, None)
        pol = rig.gloss_polarizer
    else:
        proj = rig.projector
        to_l = proj.centre - q
        dist = np.linalg.norm(to_l, axis=-1)
        ldir = to_l / dist[..., None]
        cos_axis = np.clip(-(ldir @ proj.optical_axis), 1e-3, 1.0)
        irr = (
            proj.irradiance_lux
            * (proj.reference_distance_mm / dist) ** 2
            / cos_axis**3
            * np.clip(ldir @ facing, 0, None)
        )
        pol = rig.cross_polarizer
    lum = albedo * irr / np.pi * 0.5 * (pol.k1 + pol.k2)
    return (lum * sensor_illuminance_per_luminance(cam) * cos4).astype(np.float32)


def _charuco(
    rig: Rig, seed: int, n_poses: int, noise: bool, cameras: tuple[str, ...]
) -> CalibrationSet:
    spec = CharucoSpec()
    ex = Exposures()
    footprint = min(rig.camera(c).footprint_mm() for c in cameras)
    # OpenCV draws the board on whole texels: a fractional count per square moves corners by
    # up to ½ texel (0.2 camera px at 1/16). A multiple of 28 also keeps the 3/4-square
    # markers and their 7 bit cells on whole texels.
    per_square = 28 * max(1, math.ceil(min(40.0, 2.5 / footprint) * spec.square_mm / 28))
    px_per_mm = per_square / spec.square_mm
    texture = _board_texture(spec, px_per_mm)
    sigma = 0.5 * footprint * px_per_mm
    if sigma > 0.5:
        texture = np.asarray(cv2.GaussianBlur(texture, (0, 0), sigma), dtype=np.float32)
    frames = []
    for i, pose in enumerate(charuco_poses(n_poses, seed, spec)):
        for name in cameras:
            cam = rig.camera(name)
            exposure = 4 * ex.gloss_s if name == "gloss" else ex.color_s  # matte board: no glints
            lux = render_plane_target(cam, rig, texture, px_per_mm, pose)
            frame_name = f"charuco_{name}_{i:02d}"
            rng = frame_rng(seed, frame_name, 0) if noise else None
            frames.append(
                CalibrationFrame(
                    name=frame_name,
                    camera=name,
                    kind="charuco",
                    pose_index=i,
                    image=expose(lux, exposure, rig.sensor, rng),
                    exposure_s=exposure,
                    polarizer_deg=90.0 if name == "gloss" else None,
                    board_to_world=pose,
                )
            )
    return CalibrationSet(kind="charuco", frames=tuple(frames), board=spec)


def colorchecker_patches() -> tuple[ColorCheckerPatch, ...]:
    """The 140 SG patches: colour-science's reference xyY (D50) → linear-sRGB albedo.

    xyY → XYZ under D50, Bradford-adapted to D65 and converted to linear
    sRGB: the albedo an ideal colorimetric camera white-balanced to the
    illuminant would record. Out-of-gamut components are clipped to [0, 1].
    Patches are laid out 14 columns (A–N) × 10 rows (1–10) at 11 mm pitch,
    centred on the tile.
    """
    chart = colour.CCS_COLOURCHECKERS[COLORCHECKER_NAME]
    d50 = np.asarray(chart.illuminant)
    patches = []
    for name, xyy in chart.data.items():
        col = ord(name[0]) - ord("A")
        row = int(name[1:]) - 1
        xyz = colour.xyY_to_XYZ(np.asarray(xyy))
        rgb = colour.XYZ_to_RGB(
            xyz,
            colour.RGB_COLOURSPACES["sRGB"],
            illuminant=d50,
            chromatic_adaptation_transform="Bradford",
            apply_cctf_encoding=False,
        )
        rgb = np.clip(rgb, 0.0, 1.0)
        centre = ((col - 6.5) * SG_PITCH_MM, (row - 4.5) * SG_PITCH_MM)
        patches.append(
            ColorCheckerPatch(
                name=name,
                xyy_d50=(float(xyy[0]), float(xyy[1]), float(xyy[2])),
                albedo_rgb=(float(rgb[0]), float(rgb[1]), float(rgb[2])),
                centre_mm=centre,
            )
        )
    return tuple(patches)


def _flat_truth(
    name: str, albedo: npt.NDArray[np.float32], pixel_mm: float, specular: float, roughness: float
) -> PaintingTruth:
    h, w = albedo.shape[:2]
    return PaintingTruth(
        albedo=albedo,
        height_um=np.zeros((h, w), np.float32),
        specular=np.full((h, w), specular, np.float32),
        roughness=np.full((h, w), roughness, np.float32),
        pixel_mm=pixel_mm,
        name=name,
        origin_x_mm=-w * pixel_mm / 2,
        origin_y_mm=-h * pixel_mm / 2,
    )


def _target_routine(cameras: tuple[str, ...]) -> tuple[FrameSpec, ...]:
    ex = Exposures()
    out: list[FrameSpec] = []
    for c in cameras:
        if c == "gloss":
            out += [
                FrameSpec(
                    name=f"gloss_pol{a:g}",
                    camera="gloss",
                    kind="gloss",
                    polarizer_deg=a,
                    led_level=1.0,
                    exposure_s=ex.gloss_s,
                )
                for a in (0.0, 90.0)
            ]
        else:
            out.append(
                FrameSpec(
                    name=f"{c}_color",
                    camera="left" if c == "left" else "right",
                    kind="color",
                    projector_on=True,
                    exposure_s=ex.color_s,
                )
            )
    return tuple(out)


def _flat_target(
    rig: Rig, kind: CalibrationKind, seed: int, noise: bool, cameras: tuple[str, ...]
) -> CalibrationSet:
    pixel = max(0.05, min(rig.camera(c).footprint_mm() for c in cameras) / 2.0)
    size = 320.0  # mm, covers every camera's field
    n = math.ceil(size / pixel)
    patches: tuple[ColorCheckerPatch, ...] = ()
    if kind == "spectralon":
        albedo = np.full((n, n, 3), SPECTRALON_ALBEDO, np.float32)
        truth = _flat_truth("spectralon", albedo, pixel, specular=0.0, roughness=1.0)
    else:
        patches = colorchecker_patches()
        albedo = np.full((n, n, 3), SG_SURROUND_ALBEDO, np.float32)
        xs = -n * pixel / 2 + (np.arange(n) + 0.5) * pixel
        for p in patches:
            cols = np.abs(xs - p.centre_mm[0]) <= SG_PATCH_MM / 2
            rows = np.abs(xs - p.centre_mm[1]) <= SG_PATCH_MM / 2
            albedo[np.ix_(rows, cols)] = np.asarray(p.albedo_rgb, np.float32)
        truth = _flat_truth(
            "colorchecker_sg", albedo, pixel, specular=0.35, roughness=0.15
        )  # semi-gloss
    frames = []
    for spec, img in render_tile(
        truth, rig, (0.0, 0.0), _target_routine(cameras), seed=seed, noise=noise
    ):
        frames.append(
            CalibrationFrame(
                name=f"{kind}_{spec.name}",
                camera=spec.camera,
                kind=kind,
                pose_index=0,
                image=img,
                exposure_s=spec.exposure_s,
                polarizer_deg=spec.polarizer_deg,
                board_to_world=np.eye(4),
            )
        )
    return CalibrationSet(kind=kind, frames=tuple(frames), patches=patches)


def render_calibration(
    rig: Rig,
    *,
    kind: CalibrationKind,
    seed: int,
    n_poses: int = 9,
    cameras: tuple[str, ...] = ("left", "right", "gloss"),
    noise: bool = True,
) -> CalibrationSet:
    """Render calibration frames of one kind with the rig at stage (0, 0).

    Parameters
    ----------
    rig : Rig
        The true (as-built) rig.
    kind : "charuco", "spectralon" or "colorchecker_sg"
        ChArUco: ``n_poses`` board poses, each seen by every camera (so stereo
        calibration has common views). Spectralon: a uniform 99 % white
        Lambertian panel. ColorChecker SG: the chart (scaled to one tile) with
        colour-science's reference data in ``patches``.
    seed : int
        Noise and pose-jitter seed.
    """
    for c in cameras:
        rig.camera(c)
    if kind == "charuco":
        return _charuco(rig, seed, n_poses, noise, cameras)
    if kind in ("spectralon", "colorchecker_sg"):
        return _flat_target(rig, kind, seed, noise, cameras)
    raise RenderError(
        f"unknown calibration kind {kind!r}: use charuco, spectralon or colorchecker_sg"
    )
