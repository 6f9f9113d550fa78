"""A clipped 90° gloss or colour sample gives the 0/90 photometric ratio nothing (SIMULATED)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rig_scenes import Scene

from processing.reconstruct.gloss_step import _photometric_slope_x
from processing.reconstruct.height_grid import sample_camera_map
from processing.reconstruct.photometric_normals import CALIBRATION_SIGMA_MM

#: Camera pixels of the clipped patch, (rows, cols): a glint near the frame's centre.
PATCH = (slice(140, 152), slice(220, 236))


def _slope(scene: Scene, frames: dict[str, np.ndarray], saturation_dn: float | None) -> np.ndarray:
    """The fused x-slope on flat heights (slope 0), every pixel usable."""
    grid = scene.grid()
    zero = np.zeros((grid.rows, grid.cols), np.float32)
    return _photometric_slope_x(
        frames.__getitem__,
        scene.geometry,
        grid,
        zero,
        zero,
        zero,
        np.ones(zero.shape, bool),
        black_level_dn=scene.rig.sensor.black_level_dn,
        gain_e_per_dn=scene.rig.sensor.gain_e_per_dn,
        saturation_dn=saturation_dn,
    )


# Unchecked, a clipped 90° patch reads as a step of the ratio (≥ 10° at its edges); a
# clipped colour patch less (its edges raise the albedo-edge variance), but still moves.
@pytest.mark.parametrize(
    ("frame", "camera", "false_deg_min"),
    [("gloss_pol90", "gloss", 5.0), ("left_color", "left", 0.5)],
)
def test_a_clipped_patch_keeps_the_heights_slope_and_nothing_else_moves(
    sunflowers_clean: Scene, frame: str, camera: str, false_deg_min: float
) -> None:
    scene = sunflowers_clean
    sat = scene.rig.sensor.max_dn
    frames = dict(scene.frames)
    assert all(int(frames[n].max()) < sat for n in ("gloss_pol90", "left_color"))  # none clipped
    clipped = frames[frame].copy()
    clipped[PATCH] = sat
    with_clip = frames | {frame: clipped}
    reference = _slope(scene, frames, sat)
    # No clipped pixel: the check changes no byte.
    assert np.array_equal(reference, _slope(scene, frames, None))
    grid = scene.grid()
    mark = np.zeros(clipped.shape[:2], np.float32)
    mark[PATCH] = 1.0
    cam = getattr(scene.geometry, camera)
    touched = sample_camera_map(mark, cam, grid, np.zeros((grid.rows, grid.cols), np.float32)) > 0
    assert touched.sum() > 20
    unchecked = _slope(scene, with_clip, None)
    checked = _slope(scene, with_clip, sat)
    false_deg = np.degrees(np.abs(np.arctan(unchecked[touched]) - np.arctan(reference[touched])))
    print(f"{frame}: {touched.sum()} samples touch the patch; unchecked false slope "
          f"max {false_deg.max():.1f} deg, {np.mean(false_deg > 2.0):.0%} over 2 deg")  # fmt: skip
    assert float(false_deg.max()) > false_deg_min  # unchecked: a false slope
    assert np.all(checked[touched] == 0.0)  # the heights' slope, exactly
    # Beyond the reach of the ratio's calibration low-pass (4 σ) and its 1-px gradient,
    # every pixel is the same as without the glint.
    reach = math.ceil(4.0 * CALIBRATION_SIGMA_MM / grid.pixel_mm) + 2
    rr, cc = np.nonzero(touched)
    near = np.zeros_like(touched)
    near[
        max(0, rr.min() - reach) : rr.max() + reach + 1,
        max(0, cc.min() - reach) : cc.max() + reach + 1,
    ] = True
    assert np.array_equal(checked[~near], reference[~near])
    assert (~near).sum() > 0.9 * near.size
