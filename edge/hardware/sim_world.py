"""What the SIMULATED cameras look at: a synthetic painting under the as-built virtual rig.

The cameras ride on the gantry, so the scene depends on where the carriage is:
the runner tells the world the position the controller reports after each move
(open-loop steppers only know their step count). Rendering runs in worker
threads; one tile's scene and per-camera buffers are cached while it is current.
"""

from __future__ import annotations

import threading
import zlib
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from edge.config import ScanConfig
from processing.synthetic.paintings import FULL_PIXEL_MM, make_painting
from processing.virtual_rig.painting import PaintingTruth
from processing.virtual_rig.render import (
    TileScene,
    gloss_buffers,
    prepare_scene,
    render_frame,
    stereo_buffers,
)
from processing.virtual_rig.rig import Preset, Rig, perturbed_rig
from processing.virtual_rig.routine import FrameSpec
from processing.virtual_rig.shading import GlossBuffers, StereoBuffers


class SimulatedWorld:
    """A SIMULATED painting hung on the frame and the as-built rig that scans it."""

    def __init__(self, truth: PaintingTruth, rig: Rig, *, seed: int, noise: bool) -> None:
        self.truth, self.rig, self.seed, self.noise = truth, rig, seed, noise
        self.stage_mm: tuple[float, float] = (0.0, 0.0)
        self._lock = threading.Lock()
        # Two tiles are rendered at once (one downloading while the next exposes).
        self._scenes: dict[tuple[float, float], TileScene] = {}
        self._buffers: dict[tuple[tuple[float, float], str], StereoBuffers | GlossBuffers] = {}

    @classmethod
    def from_config(cls, cfg: ScanConfig, preset: Preset) -> SimulatedWorld:
        """The painting of ``cfg.simulation`` at the size and place of ``cfg.painting``."""
        p, s = cfg.painting, cfg.simulation
        truth = make_painting(
            s.painting,
            size_mm=(p.width_mm, p.height_mm),
            pixel_mm=FULL_PIXEL_MM / preset.scale,
            seed=s.seed,
        ).moved_to(p.origin_x_mm, p.origin_y_mm)
        if s.uniform_albedo is not None or s.albedo_scale != 1.0:  # darker or lighter
            albedo = truth.albedo
            if s.uniform_albedo is not None:
                albedo = np.full_like(albedo, s.uniform_albedo)
            albedo = np.minimum(albedo * np.float32(s.albedo_scale), np.float32(1.0))
            truth = replace(truth, albedo=albedo.astype(np.float32))
        return cls(truth, perturbed_rig(preset, s.seed), seed=s.seed, noise=s.noise)

    def _scene_at(self, stage: tuple[float, float]) -> TileScene:
        scene = self._scenes.get(stage)
        if scene is None:
            while len(self._scenes) >= 2:  # forget the oldest tile
                old = next(iter(self._scenes))
                del self._scenes[old]
                self._buffers = {k: v for k, v in self._buffers.items() if k[0] != old}
            scene = self._scenes[stage] = prepare_scene(self.truth, self.rig, stage)
        return scene

    def _buffer(
        self, stage: tuple[float, float], scene: TileScene, camera: str
    ) -> StereoBuffers | GlossBuffers:
        buf = self._buffers.get((stage, camera))
        if buf is None:
            buf = gloss_buffers(scene) if camera == "gloss" else stereo_buffers(scene, camera)
            self._buffers[(stage, camera)] = buf
        return buf

    def render(
        self, spec: FrameSpec, stage: tuple[float, float], exposure_s: float, attempt_key: int
    ) -> npt.NDArray[np.uint16]:
        """The raw frame ``spec`` exposed for ``exposure_s`` with the carriage at ``stage``.

        Blocking (numpy); call it from a worker thread.
        """
        with self._lock:
            scene = self._scene_at(stage)
            buf = None if spec.kind == "dark" else self._buffer(stage, scene, spec.camera)
        seed = zlib.crc32(f"{self.seed}:{stage[0]:.3f}:{stage[1]:.3f}:{attempt_key}".encode())
        return render_frame(
            replace(spec, exposure_s=exposure_s), scene.rig, buf, seed=seed, noise=self.noise
        )
