"""The virtual rig's geometry: pinhole cameras, projector, LED panel, polarisers, presets.

World frame: painting plane z = 0, +z towards the rig, x to the painting's
right, y towards its bottom, millimetres (see ``docs/virtual-rig.md``). With x
right and y down as seen from the rig, +z towards the rig makes this frame
left-handed, so every world→camera matrix ``R`` here has determinant −1 (it
is orthogonal, ``R⁻¹ = Rᵀ``). ``PinholeModel.opencv_pose`` gives the proper
rotation OpenCV expects, for the right-handed frame (x, y, −z) in which a
ChArUco board lying on the painting has its object points.

Rig poses are given with the gantry at stage (0, 0): the tile centre is then
the world origin. ``Rig.at_stage`` moves the whole rig for another tile.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal, TypeVar

import numpy as np
import numpy.typing as npt

from processing.virtual_rig.errors import RenderError
from processing.virtual_rig.optics import brewster_angle_rad
from processing.virtual_rig.sensor import SensorModel

F64 = npt.NDArray[np.float64]

#: Nikon D800E sensor and Nikkor PC-E 85 mm lens (paper, section 3.1).
FULL_SENSOR_PX = (7424, 4924)
D800E_PITCH_UM = 4.88
LENS_FOCAL_MM = 85.0
#: 3D cameras: ±12° either side of the normal, 510 mm to the tile centre.
STEREO_HALF_ANGLE_DEG = 12.0
STEREO_DISTANCE_MM = 510.0
#: Gloss module: camera and panel at Brewster's angle, 450 mm (paper, k = 450 mm).
GLOSS_DISTANCE_MM = 450.0
PROJECTOR_PX = (800, 600)
PROJECTOR_DISTANCE_MM = 500.0
PROJECTOR_FOCAL_PX = 1800.0  # 800 × 600 px cover 222 × 167 mm at 500 mm
REFRACTIVE_INDEX = 1.495


@dataclass(frozen=True)
class Preset:
    """A render resolution: ``scale`` multiplies the sensor pixel counts and K.

    The field of view (about 181 × 120 mm for the 3D cameras) does not change;
    the virtual pixels get larger. The projector keeps its 800 × 600 pixels at
    every preset (its fringes stay several camera pixels wide even at 1/16).
    A virtual pixel is ``binning`` × ``binning`` D800E pixels and collects their
    photo-electrons (``SensorModel.binned``).
    """

    name: str
    scale: float

    @property
    def binning(self) -> float:
        """D800E pixels per virtual pixel along each axis, ``1 / scale``."""
        return 1.0 / self.scale

    @classmethod
    def full(cls) -> Preset:
        """7424 × 4924, the D800E."""
        return cls("full", 1.0)

    @classmethod
    def eighth(cls) -> Preset:
        """928 × 615."""
        return cls("eighth", 1.0 / 8.0)

    @classmethod
    def sixteenth(cls) -> Preset:
        """464 × 307."""
        return cls("sixteenth", 1.0 / 16.0)

    @classmethod
    def named(cls, name: str) -> Preset:
        """The preset called ``name`` ("full", "eighth" or "sixteenth")."""
        for p in (cls.full(), cls.eighth(), cls.sixteenth()):
            if p.name == name:
                return p
        raise RenderError(f"unknown preset {name!r}: use full, eighth or sixteenth")

    def sensor_px(self) -> tuple[int, int]:
        """(width, height) of a camera at this preset."""
        w, h = FULL_SENSOR_PX
        return math.floor(w * self.scale), math.floor(h * self.scale)


@dataclass(frozen=True, eq=False)
class PinholeModel:
    """A pinhole with OpenCV lens distortion; ``x_cam = R x_world + t``.

    Pixel coordinates follow OpenCV: (u, v) = (column, row), pixel centres at
    integers, (0, 0) the centre of the top-left pixel.
    """

    name: str
    width: int
    height: int
    K: F64
    dist: F64  # (k1, k2, p1, p2, k3), OpenCV order
    R: F64
    t: F64

    @property
    def centre(self) -> F64:
        """Optical centre in world coordinates, mm (3,)."""
        return np.asarray(-self.R.T @ self.t)

    @property
    def optical_axis(self) -> F64:
        """Unit viewing direction in world coordinates (3,)."""
        return np.asarray(self.R[2])

    def project(self, points_world: npt.ArrayLike) -> F64:
        """Pixel coordinates (N, 2) of world points (N, 3), with distortion."""
        p = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        xc = p @ self.R.T + self.t
        xn = xc[:, 0] / xc[:, 2]
        yn = xc[:, 1] / xc[:, 2]
        xd, yd = distort_normalised(xn, yn, self.dist)
        u = self.K[0, 0] * xd + self.K[0, 1] * yd + self.K[0, 2]
        v = self.K[1, 1] * yd + self.K[1, 2]
        return np.stack([u, v], axis=1)

    def normalised_rays(self, pixels: npt.ArrayLike) -> tuple[F64, F64]:
        """Undistorted normalised image coordinates (x_n, y_n) of pixels (N, 2)."""
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        yd = (px[:, 1] - self.K[1, 2]) / self.K[1, 1]
        xd = (px[:, 0] - self.K[0, 2] - self.K[0, 1] * yd) / self.K[0, 0]
        return undistort_normalised(xd, yd, self.dist)

    def rays(self, pixels: npt.ArrayLike) -> tuple[F64, F64]:
        """World rays through pixels (N, 2): origins (N, 3) and unit directions (N, 3)."""
        xn, yn = self.normalised_rays(pixels)
        d_cam = np.stack([xn, yn, np.ones_like(xn)], axis=1)
        d = d_cam @ self.R  # R^T d_cam, row-wise
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        origins = np.broadcast_to(self.centre, d.shape).copy()
        return origins, d

    def opencv_pose(self) -> tuple[F64, F64]:
        """(rvec, tvec) for OpenCV, mapping the right-handed frame (x, y, −z) to the camera."""
        import cv2  # here, not at the top: the edge's scan path imports this module

        r_proper = self.R @ np.diag([1.0, 1.0, -1.0])
        rvec, _ = cv2.Rodrigues(r_proper)
        return np.asarray(rvec, dtype=np.float64).reshape(3), self.t.copy()

    def footprint_mm(self) -> float:
        """Size of one pixel on a plane at the tile centre, perpendicular to the axis, mm."""
        depth = float(np.linalg.norm(self.centre))
        return depth / float(self.K[0, 0])


@dataclass(frozen=True, eq=False)
class CameraModel(PinholeModel):
    """A camera: pinhole geometry plus the lens's f-number and transmission."""

    pixel_pitch_um: float = D800E_PITCH_UM
    focal_length_mm: float = LENS_FOCAL_MM
    f_number: float = 8.0
    lens_transmission: float = 0.9


@dataclass(frozen=True, eq=False)
class ProjectorModel(PinholeModel):
    """The fringe projector, modelled as an inverse camera.

    ``irradiance_lux`` is the full-white irradiance on a plane perpendicular
    to the axis at ``reference_distance_mm`` (9 klux in the paper, after its
    polariser). ``defocus_sigma_px`` is the Gaussian blur of the slight defocus,
    in projector pixels.
    """

    defocus_sigma_px: float = 1.2
    irradiance_lux: float = 9000.0
    reference_distance_mm: float = PROJECTOR_DISTANCE_MM


@dataclass(frozen=True, eq=False)
class LedPanel:
    """The gloss module's diffused LED panel: a uniform Lambertian rectangle.

    ``falloff`` selects how the mirrored panel's radiance depends on the
    light path: ``"inverse_square_mirror_path"`` scales the specular term by
    ``((k + m) / (k_j + m_j))²`` relative to the design path at the tile
    centre, as the paper's correction assumes; ``"radiance_conserving"`` is
    what an ideal Lambertian panel gives (a mirror image keeps its radiance).
    """

    centre_mm: F64
    normal: F64  # unit, from the panel towards the painting
    u_axis: F64  # unit, in the panel plane (along world y at design)
    size_mm: tuple[float, float] = (280.0, 280.0)
    luminance_cd_m2: float = 5000.0
    design_path_mm: float = 2 * GLOSS_DISTANCE_MM
    falloff: Literal["inverse_square_mirror_path", "radiance_conserving"] = (
        "inverse_square_mirror_path"
    )

    @property
    def v_axis(self) -> F64:
        """Second in-plane unit axis, orthogonal to ``u_axis`` and ``normal``."""
        v = np.cross(self.normal, self.u_axis)
        return np.asarray(v / np.linalg.norm(v))

    def corners(self) -> F64:
        """The four corners in world mm (4, 3), in order around the rectangle."""
        hu, hv = self.size_mm[0] / 2.0, self.size_mm[1] / 2.0
        u, v, c = self.u_axis, self.v_axis, self.centre_mm
        return np.stack(
            [c - hu * u - hv * v, c + hu * u - hv * v, c + hu * u + hv * v, c - hu * u + hv * v]
        )


@dataclass(frozen=True)
class Polarizer:
    """A linear polariser: principal transmittances and the zero offset of its mount.

    ``k1`` is the transmittance along the axis, ``k2`` across it (the
    extinction leak; ``k1/k2`` ≈ 400 for a good glass polariser).
    ``offset_deg`` is the as-built error of the mount's 0° mark.
    """

    k1: float = 0.88
    k2: float = 0.0022
    offset_deg: float = 0.0


@dataclass(frozen=True, eq=False)
class Rig:
    """The whole scanner head: three cameras, the projector, the LED panel, the filters."""

    preset: Preset
    cam_left: CameraModel
    cam_right: CameraModel
    cam_gloss: CameraModel
    projector: ProjectorModel
    led_panel: LedPanel
    gloss_polarizer: Polarizer = field(default_factory=Polarizer)
    cross_polarizer: Polarizer = field(default_factory=Polarizer)
    sensor: SensorModel = field(default_factory=SensorModel)
    refractive_index: float = REFRACTIVE_INDEX

    def camera(self, name: str) -> CameraModel:
        """The camera called "left", "right" or "gloss"."""
        for cam in (self.cam_left, self.cam_right, self.cam_gloss):
            if cam.name == name:
                return cam
        raise RenderError(f"rig has no camera {name!r}: use left, right or gloss")

    def at_stage(self, stage_xy_mm: tuple[float, float]) -> Rig:
        """The rig moved by the gantry so that its tile centre is at (x, y, 0)."""
        s = np.array([stage_xy_mm[0], stage_xy_mm[1], 0.0])

        def move(m: PinholeModel) -> npt.NDArray[np.float64]:
            return np.asarray(m.t - m.R @ s)

        return replace(
            self,
            cam_left=replace(self.cam_left, t=move(self.cam_left)),
            cam_right=replace(self.cam_right, t=move(self.cam_right)),
            cam_gloss=replace(self.cam_gloss, t=move(self.cam_gloss)),
            projector=replace(self.projector, t=move(self.projector)),
            led_panel=replace(self.led_panel, centre_mm=self.led_panel.centre_mm + s),
        )


def distort_normalised(xn: F64, yn: F64, dist: F64) -> tuple[F64, F64]:
    """OpenCV's radial–tangential distortion of normalised coordinates."""
    k1, k2, p1, p2, k3 = (float(v) for v in dist)
    r2 = xn * xn + yn * yn
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = xn * radial + 2.0 * p1 * xn * yn + p2 * (r2 + 2.0 * xn * xn)
    yd = yn * radial + p1 * (r2 + 2.0 * yn * yn) + 2.0 * p2 * xn * yn
    return xd, yd


def undistort_normalised(xd: F64, yd: F64, dist: F64, iterations: int = 8) -> tuple[F64, F64]:
    """Invert ``distort_normalised`` by fixed-point iteration (converges for mild lenses)."""
    k1, k2, p1, p2, k3 = (float(v) for v in dist)
    xn, yn = xd.copy(), yd.copy()
    for _ in range(iterations):
        r2 = xn * xn + yn * yn
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2.0 * p1 * xn * yn + p2 * (r2 + 2.0 * xn * xn)
        dy = p1 * (r2 + 2.0 * yn * yn) + 2.0 * p2 * xn * yn
        xn = (xd - dx) / radial
        yn = (yd - dy) / radial
    return xn, yn


def look_at(centre: F64, target: F64) -> F64:
    """World→camera matrix for a camera at ``centre`` looking at ``target``.

    Camera x follows world +x and camera y world +y as closely as the viewing
    direction allows (the image shows the painting upright, not mirrored).
    """
    z = target - centre
    z = z / np.linalg.norm(z)
    ex = np.array([1.0, 0.0, 0.0])
    ey = np.array([0.0, 1.0, 0.0])
    x = ex - (ex @ z) * z
    x /= np.linalg.norm(x)
    y = ey - (ey @ z) * z - (ey @ x) * x
    y /= np.linalg.norm(y)
    return np.stack([x, y, z])


def _camera(name: str, preset: Preset, centre: F64, distance_mm: float) -> CameraModel:
    w, h = preset.sensor_px()
    image_distance_mm = 1.0 / (1.0 / LENS_FOCAL_MM - 1.0 / distance_mm)
    f_px = image_distance_mm / (D800E_PITCH_UM * 1e-3) * preset.scale
    K = np.array([[f_px, 0.0, (w - 1) / 2.0], [0.0, f_px, (h - 1) / 2.0], [0.0, 0.0, 1.0]])
    R = look_at(centre, np.zeros(3))
    return CameraModel(
        name=name,
        width=w,
        height=h,
        K=K,
        dist=np.array([0.05, -0.1, 0.0, 0.0, 0.0]),
        R=R,
        t=-R @ centre,
        pixel_pitch_um=D800E_PITCH_UM / preset.scale,
    )


def nominal_rig(preset: Preset | str = "eighth") -> Rig:
    """The rig as designed: what an archive manifest carries.

    3D cameras ±12° in the x–z plane at 510 mm, projector on the normal at
    500 mm, gloss camera (−x) and LED panel (+x) at Brewster's angle
    arctan(1.495) = 56.22° (the paper's "56.3°"), both 450 mm from the tile centre.
    """
    p = Preset.named(preset) if isinstance(preset, str) else preset
    a = math.radians(STEREO_HALF_ANGLE_DEG)
    left = _camera(
        "left",
        p,
        np.array([-math.sin(a), 0.0, math.cos(a)]) * STEREO_DISTANCE_MM,
        STEREO_DISTANCE_MM,
    )
    right = _camera(
        "right",
        p,
        np.array([math.sin(a), 0.0, math.cos(a)]) * STEREO_DISTANCE_MM,
        STEREO_DISTANCE_MM,
    )
    tb = brewster_angle_rad(REFRACTIVE_INDEX)
    gloss = _camera(
        "gloss",
        p,
        np.array([-math.sin(tb), 0.0, math.cos(tb)]) * GLOSS_DISTANCE_MM,
        GLOSS_DISTANCE_MM,
    )
    pw, ph = PROJECTOR_PX
    pc = np.array([0.0, 0.0, PROJECTOR_DISTANCE_MM])
    pr = look_at(pc, np.zeros(3))
    projector = ProjectorModel(
        name="projector",
        width=pw,
        height=ph,
        K=np.array(
            [
                [PROJECTOR_FOCAL_PX, 0.0, (pw - 1) / 2.0],
                [0.0, PROJECTOR_FOCAL_PX, (ph - 1) / 2.0],
                [0, 0, 1.0],
            ]
        ),
        dist=np.zeros(5),
        R=pr,
        t=-pr @ pc,
    )
    lc = np.array([math.sin(tb), 0.0, math.cos(tb)]) * GLOSS_DISTANCE_MM
    panel = LedPanel(
        centre_mm=lc, normal=-lc / np.linalg.norm(lc), u_axis=np.array([0.0, 1.0, 0.0])
    )
    return Rig(
        preset=p,
        cam_left=left,
        cam_right=right,
        cam_gloss=gloss,
        projector=projector,
        led_panel=panel,
        sensor=SensorModel.binned(p.binning),
    )


def _rotation(rng: np.random.Generator, sigma_deg: float) -> F64:
    import cv2  # here, not at the top: the edge's scan path imports this module

    rvec = rng.normal(0.0, math.radians(sigma_deg), 3)
    m, _ = cv2.Rodrigues(rvec)
    return np.asarray(m, dtype=np.float64)


_P = TypeVar("_P", bound=PinholeModel)


def _perturb_pinhole(m: _P, rng: np.random.Generator, scale: float, lens: bool) -> _P:
    centre = m.centre + rng.normal(0.0, 1.0, 3)  # ~1 mm mounting error
    R = _rotation(rng, 0.3) @ m.R  # ~0.3° mounting error, keeps det(R) = -1
    K = m.K.copy()
    K[0, 0] *= 1.0 + rng.normal(0.0, 0.003)
    K[1, 1] = K[0, 0] * (1.0 + rng.normal(0.0, 1e-4))
    K[0, 2] += rng.normal(0.0, 12.0 * scale)
    K[1, 2] += rng.normal(0.0, 12.0 * scale)
    dist = m.dist.copy()
    if lens:
        dist += np.array(
            [
                rng.normal(0, 0.01),
                rng.normal(0, 0.02),
                rng.normal(0, 1e-4),
                rng.normal(0, 1e-4),
                0.0,
            ]
        )
    return replace(m, K=K, dist=dist, R=R, t=-R @ centre)


def perturbed_rig(preset: Preset | str, seed: int) -> Rig:
    """The "true" as-built rig: every pose and lens off the design by realistic amounts.

    Positions move by ~1 mm (σ), orientations by ~0.3°, focal lengths by
    0.3 %, principal points by ~12 full-resolution px, distortion slightly;
    the LED panel by ~2 mm and 0.5°, the polariser mount's zero by ~0.5°.
    Reconstruction must recover the poses from calibration frames.
    """
    base = nominal_rig(preset)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x716]))
    s = base.preset.scale
    left = _perturb_pinhole(base.cam_left, rng, s, True)
    right = _perturb_pinhole(base.cam_right, rng, s, True)
    gloss = _perturb_pinhole(base.cam_gloss, rng, s, True)
    proj = _perturb_pinhole(base.projector, rng, 1.0, False)
    rot = _rotation(rng, 0.5)
    normal = rot @ base.led_panel.normal
    u = rot @ base.led_panel.u_axis
    panel = replace(
        base.led_panel,
        centre_mm=base.led_panel.centre_mm + rng.normal(0.0, 2.0, 3),
        normal=normal,
        u_axis=u,
    )
    pol = replace(base.gloss_polarizer, offset_deg=float(rng.normal(0.0, 0.5)))
    return replace(
        base,
        cam_left=left,
        cam_right=right,
        cam_gloss=gloss,
        projector=proj,
        led_panel=panel,
        gloss_polarizer=pol,
    )
