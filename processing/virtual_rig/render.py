"""Render one tile of the virtual scan: every frame of the routine, as raw sensor codes.

Geometry and light transport are computed once per camera per tile
(``shading.py``), in row chunks, optionally on several threads; each frame
is then a cheap combination of those buffers followed by the sensor model.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from processing.virtual_rig.errors import RenderError
from processing.virtual_rig.painting import PaintingTruth
from processing.virtual_rig.rig import CameraModel, Rig
from processing.virtual_rig.routine import FrameSpec
from processing.virtual_rig.sensor import expose, frame_rng
from processing.virtual_rig.shading import GlossBuffers, StereoBuffers, fill_gloss, fill_stereo
from processing.virtual_rig.surface import SurfaceMaps, shadow_map, surface_maps

F32 = npt.NDArray[np.float32]
U16 = npt.NDArray[np.uint16]

#: Rows per chunk. Fixed (not derived from ``workers``) so that the noise, drawn
#: per chunk, is identical for any worker count.
CHUNK_ROWS = 96
#: Margin around the cameras' footprints kept from the painting, mm (shadows, parallax).
CROP_MARGIN_MM = 4.0


def fringe_modulation(period_px: float, defocus_sigma_px: float) -> float:
    """Contrast left of a pixelated sinusoid after the projector's pixels and defocus.

    The box of one projector pixel multiplies the fringe's modulation by
    sinc(1/period), a Gaussian defocus of σ px by exp(−2π²σ²/period²).
    """
    return float(
        np.sinc(1.0 / period_px) * math.exp(-2.0 * math.pi**2 * defocus_sigma_px**2 / period_px**2)
    )


def _chunks(height: int) -> list[tuple[int, int, int]]:
    return [
        (i, r0, min(r0 + CHUNK_ROWS, height)) for i, r0 in enumerate(range(0, height, CHUNK_ROWS))
    ]


def _run(fn: Callable[[int, int, int], None], height: int, workers: int) -> None:
    jobs = _chunks(height)
    if workers <= 1:
        for job in jobs:
            fn(*job)
        return
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for _ in pool.map(lambda j: fn(*j), jobs):
            pass


def footprint_bounds(
    cams: Sequence[CameraModel], z_max_mm: float
) -> tuple[float, float, float, float]:
    """World (x0, y0, x1, y1) mm seen by ``cams`` between z = 0 and z = z_max_mm."""
    xs: list[float] = []
    ys: list[float] = []
    for cam in cams:
        g = np.linspace(0.0, 1.0, 9)
        u, v = np.meshgrid(g * (cam.width - 1), g * (cam.height - 1))
        _, d = cam.rays(np.stack([u.ravel(), v.ravel()], axis=1))
        c = cam.centre
        for z in (0.0, z_max_mm):
            t = (z - c[2]) / d[:, 2]
            xs.extend(c[0] + t * d[:, 0])
            ys.extend(c[1] + t * d[:, 1])
    m = CROP_MARGIN_MM
    return min(xs) - m, min(ys) - m, max(xs) + m, max(ys) + m


@dataclass(frozen=True, eq=False)
class TileScene:
    """One tile's painting crop, rig and shadow maps: everything frames are made from."""

    rig: Rig
    maps: SurfaceMaps
    projector_shadow: F32
    panel_shadow: F32


def prepare_scene(truth: PaintingTruth, rig: Rig, stage_xy_mm: tuple[float, float]) -> TileScene:
    """Move ``rig`` to the stage position, crop the painting and cast its shadows."""
    r = rig.at_stage(stage_xy_mm)
    z_max = float(truth.height_um.max()) * 1e-3
    bounds = footprint_bounds((r.cam_left, r.cam_right, r.cam_gloss), z_max)
    footprint = min(c.footprint_mm() for c in (r.cam_left, r.cam_right, r.cam_gloss))
    maps = surface_maps(truth, bounds, footprint_mm=footprint)
    return TileScene(
        rig=r,
        maps=maps,
        projector_shadow=shadow_map(maps, r.projector.centre),
        panel_shadow=shadow_map(maps, r.led_panel.centre_mm),
    )


def stereo_buffers(scene: TileScene, camera: str, workers: int = 1) -> StereoBuffers:
    """The projector-lit buffers of the 3D camera "left" or "right"."""
    cam = scene.rig.camera(camera)
    buf = StereoBuffers.empty(cam)
    _run(
        lambda _i, r0, r1: fill_stereo(
            buf, cam, scene.rig, scene.maps, scene.projector_shadow, r0, r1
        ),
        cam.height,
        workers,
    )
    return buf


def gloss_buffers(scene: TileScene, workers: int = 1) -> GlossBuffers:
    """The LED-lit buffers of the gloss camera."""
    cam = scene.rig.cam_gloss
    buf = GlossBuffers.empty(cam)
    _run(
        lambda _i, r0, r1: fill_gloss(buf, cam, scene.rig, scene.maps, scene.panel_shadow, r0, r1),
        cam.height,
        workers,
    )
    return buf


def _frame_illuminance(
    spec: FrameSpec, rig: Rig, buf: StereoBuffers | GlossBuffers | None, r0: int, r1: int
) -> F32:
    """Sensor-plane lux of rows r0:r1 of one frame, before the sensor."""
    cam = rig.camera(spec.camera)
    if spec.kind == "dark":
        shape = (r1 - r0, cam.width) if spec.camera != "gloss" else (r1 - r0, cam.width, 3)
        return np.zeros(shape, dtype=np.float32)
    if isinstance(buf, StereoBuffers):
        if not spec.projector_on:  # nothing else lights the 3D cameras' view
            return np.zeros(
                buf.diffuse[r0:r1].shape[:2] if spec.kind == "fringe" else buf.diffuse[r0:r1].shape,
                np.float32,
            )
        if spec.kind == "fringe":
            assert spec.period_px is not None and spec.step is not None and spec.n_steps is not None
            coord = buf.proj_u[r0:r1] if spec.direction == "v" else buf.proj_v[r0:r1]
            mod = fringe_modulation(spec.period_px, rig.projector.defocus_sigma_px)
            phase = np.float32(2.0 * np.pi / spec.period_px) * coord + np.float32(
                2.0 * np.pi * spec.step / spec.n_steps
            )
            pattern = np.float32(0.5) + np.float32(0.5 * mod) * np.cos(phase)
            return (buf.diffuse[r0:r1, :, 1] + buf.specular[r0:r1]) * pattern
        if spec.kind == "color":
            return buf.diffuse[r0:r1] + buf.specular[r0:r1, :, None]
    if isinstance(buf, GlossBuffers) and spec.kind == "gloss":
        pol = rig.gloss_polarizer
        psi = np.float32(math.radians((spec.polarizer_deg or 0.0) + pol.offset_deg))
        c2 = np.cos(psi - buf.s_angle[r0:r1]) ** 2
        t_s = pol.k1 * c2 + pol.k2 * (1.0 - c2)
        t_p = pol.k1 * (1.0 - c2) + pol.k2 * c2
        spec_lux = buf.spec_s[r0:r1] * t_s + buf.spec_p[r0:r1] * t_p
        diffuse = buf.diffuse[r0:r1] * np.float32(0.5 * (pol.k1 + pol.k2))
        return np.asarray(
            (diffuse + spec_lux[..., None]) * np.float32(spec.led_level), dtype=np.float32
        )
    raise RenderError(
        f"frame {spec.name!r}: kind {spec.kind!r} cannot be taken by camera {spec.camera!r}"
    )


def render_frame(
    spec: FrameSpec,
    rig: Rig,
    buf: StereoBuffers | GlossBuffers | None,
    *,
    seed: int,
    noise: bool = True,
    workers: int = 1,
) -> U16:
    """One raw frame from a camera's buffers: (H, W) for fringes, (H, W, 3) otherwise."""
    cam = rig.camera(spec.camera)
    mono = spec.kind == "fringe" or (spec.kind == "dark" and spec.camera != "gloss")
    out = np.empty((cam.height, cam.width) if mono else (cam.height, cam.width, 3), dtype=np.uint16)

    def one(i: int, r0: int, r1: int) -> None:
        lux = _frame_illuminance(spec, rig, buf, r0, r1)
        rng = frame_rng(seed, spec.name, i) if noise else None
        out[r0:r1] = expose(lux, spec.exposure_s, rig.sensor, rng)

    _run(one, cam.height, workers)
    return out


#: Called once the routine given to ``render_tile`` is rendered, with those frames;
#: returns the frames to render next with the same scene (e.g. fringes at a metered exposure).
Continuation = Callable[[Sequence[tuple[FrameSpec, U16]]], Sequence[FrameSpec]]


def render_tile(
    truth: PaintingTruth,
    rig: Rig,
    stage_xy_mm: tuple[float, float],
    routine: Sequence[FrameSpec],
    *,
    seed: int,
    noise: bool = True,
    workers: int = 1,
    then: Continuation | None = None,
) -> Iterator[tuple[FrameSpec, U16]]:
    """Render every frame of ``routine`` for the tile centred at ``stage_xy_mm``.

    Parameters
    ----------
    truth : PaintingTruth
        The painting, hung in world coordinates (its origin in mm).
    rig : Rig
        The as-built rig (``perturbed_rig``), poses with the stage at (0, 0).
    stage_xy_mm : (x, y)
        Gantry position: world x/y of the tile centre, mm.
    routine : sequence of FrameSpec
        Usually ``tile_routine(...)``.
    seed : int
        Noise seed; the same seed gives identical bytes.
    noise : bool
        False renders the noise-free expectation (still quantised).
    workers : int
        Threads over row chunks; the output does not depend on it.
    then : callable or None
        Called with the frames of ``routine`` once they are all yielded; the frames
        it returns are rendered next from the same scene and buffers (a metered
        capture: colour frames first, fringes at the exposure they call for).

    Yields
    ------
    (FrameSpec, uint16 array)
        In routine order; raw codes 0..``rig.sensor.max_dn`` including its black level,
        (H, W) for fringe frames (green channel), (H, W, 3) for colour and gloss frames.
    """
    if workers < 1:
        raise RenderError(f"workers must be >= 1, got {workers}")
    _check_cameras(routine)
    scene = prepare_scene(truth, rig, stage_xy_mm)
    cache: dict[str, StereoBuffers | GlossBuffers] = {}
    first: list[tuple[FrameSpec, U16]] = []
    # Buffers are freed after a camera's last frame; with a continuation, only in it.
    yield from _render_frames(
        scene, routine, cache, seed, noise, workers, free=then is None, keep=first if then else None
    )
    if then is not None:
        rest = then(first)
        first.clear()
        _check_cameras(rest)
        yield from _render_frames(scene, rest, cache, seed, noise, workers, free=True, keep=None)


def _check_cameras(routine: Sequence[FrameSpec]) -> None:
    for spec in routine:
        if spec.camera not in ("left", "right", "gloss"):
            raise RenderError(f"frame {spec.name!r}: unknown camera {spec.camera!r}")


def _render_frames(
    scene: TileScene,
    routine: Sequence[FrameSpec],
    cache: dict[str, StereoBuffers | GlossBuffers],
    seed: int,
    noise: bool,
    workers: int,
    *,
    free: bool,
    keep: list[tuple[FrameSpec, U16]] | None,
) -> Iterator[tuple[FrameSpec, U16]]:
    last_use = {spec.camera: i for i, spec in enumerate(routine)}
    for i, spec in enumerate(routine):
        buf: StereoBuffers | GlossBuffers | None = None
        if spec.kind != "dark":
            if spec.camera not in cache:
                cache[spec.camera] = (
                    gloss_buffers(scene, workers)
                    if spec.camera == "gloss"
                    else stereo_buffers(scene, spec.camera, workers)
                )
            buf = cache[spec.camera]
        frame = render_frame(spec, scene.rig, buf, seed=seed, noise=noise, workers=workers)
        if free and last_use[spec.camera] == i:
            cache.pop(spec.camera, None)  # free a camera's buffers after its last frame
        if keep is not None:
            keep.append((spec, frame))
        yield spec, frame
