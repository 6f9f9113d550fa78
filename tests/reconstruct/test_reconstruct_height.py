"""Height of SIMULATED tiles against the virtual rig's truth (as-built geometry, 1/16 preset).

A 1/16 virtual pixel bins 16 × 16 D800E pixels (docs/virtual-rig.md): 256× the
photo-electrons, so its shot noise is 16× below a full-resolution pixel's, and
the frames' rounding to whole DN (1/12 DN², in the noise model) dominates where
the painting is dark. The accuracy bound at full resolution, with noise, is
measured by bench/reconstruct_tile.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from rig_scenes import Scene, cliff_painting, render_scene

from processing.reconstruct.evaluation import height_errors, height_truth_on_grid
from processing.reconstruct.height import HeightResult, UnwrapMethod, reconstruct_height
from processing.reconstruct.height_grid import GridSpec
from processing.reconstruct.masks import horizon_mask


def _run(scene: Scene, unwrap: UnwrapMethod = "auto") -> tuple[HeightResult, np.ndarray]:
    grid = scene.grid()
    res = reconstruct_height(
        scene.frame, scene.fringes, scene.geometry, grid, sensor=scene.sensor, unwrap=unwrap
    )
    # the surface the renderer drew, blurred with its own (finest camera's) footprint
    truth = height_truth_on_grid(scene.truth, scene.rig, grid)
    return res, truth


def _unseen(scene: Scene, truth_um: np.ndarray, grid: GridSpec) -> np.ndarray:
    """Grid points in the projector's shadow or hidden from a 3D camera (from the true relief)."""
    r = scene.rig
    out = np.zeros(truth_um.shape, bool)
    for light in (r.projector.centre, r.cam_left.centre, r.cam_right.centre):
        out |= horizon_mask(truth_um, grid, light)
    return out


def test_noise_free_height_rmse_is_within_10_um(sunflowers_clean: Scene) -> None:
    # Noise-free frames are still rounded, to a quarter DN at 1/16: where the painting
    # is darkest (the coffee cup) that still gives some µm. The noise model counts
    # the rounding, so those pixels have quality < 0.5 (σ > 10 µm). The bound holds on
    # the rest (87 % of this dark tile: 4.6 µm) and, since the binned presets keep a
    # quarter DN, on every valid pixel too (5.5 µm; 13.2 µm when rounded to whole DN).
    res, truth = _run(sunflowers_clean)
    good = res.valid & (res.quality >= 0.5)
    err = height_errors(res.z_um, truth, good, res.grid)
    every = height_errors(res.z_um, truth, res.valid, res.grid)
    print(f"noise-free 1/16, quality >= 0.5 ({good.mean():.0%}): {err}")
    print(f"noise-free 1/16, every valid pixel: rmse {every.rmse_um:.1f} um")
    assert good.mean() > 0.7
    assert err.rmse_um <= 10.0
    assert every.rmse_um <= 10.0
    assert abs(err.offset_um) < 5.0  # the true rig: no calibration offset


@pytest.mark.parametrize("fixture", ["sunflowers_clean", "sunflowers_noisy"])
def test_holes_outside_shadows_are_at_most_one_percent(
    request: pytest.FixtureRequest, fixture: str
) -> None:
    scene: Scene = request.getfixturevalue(fixture)
    res, truth = _run(scene)
    unseen = _unseen(scene, truth, res.grid)
    holes = ~res.valid & ~unseen
    print(f"{fixture}: holes {holes.mean():.4%} (unseen {unseen.mean():.4%})")
    assert holes.mean() <= 0.01
    assert np.isfinite(res.z_um).all()  # holes are filled, and flagged invalid


def test_quality_map_predicts_the_noisy_height_error(sunflowers_noisy: Scene) -> None:
    # Below σ ≈ 5 µm the error is a ~4 µm noise-free floor (the 0.4 mm grid against
    # the relief), not noise: the bins start where noise and rounding dominate.
    res, truth = _run(sunflowers_noisy)
    for lo, hi in ((5.0, 10.0), (10.0, 30.0), (30.0, 200.0)):
        m = res.valid & (res.sigma_um >= lo) & (res.sigma_um < hi)
        measured = float(np.sqrt(np.mean((res.z_um[m] - truth[m]) ** 2)))
        predicted = float(np.sqrt(np.mean(res.sigma_um[m] ** 2)))
        print(
            f"sigma {lo:.0f}-{hi:.0f} um: n={m.sum()} "
            f"measured {measured:.1f} predicted {predicted:.1f}"
        )
        assert m.sum() > 500
        assert 0.6 < measured / predicted < 1.6
    q = res.quality[res.valid]
    assert ((q >= 0) & (q <= 1)).all()


def test_temporal_unwrapping_survives_a_cliff_that_breaks_the_papers_unwrapping() -> None:
    # 12 mm cliff: the left camera's view of the projector jumps by > half a 16 px period.
    scene = render_scene(cliff_painting(12000.0), patterns="multi", noise=False)
    temporal, truth = _run(scene, unwrap="temporal")
    spatial, _ = _run(scene, unwrap="spatial")
    top = truth > 6000.0
    e_t = np.abs(temporal.z_um - truth)[top & temporal.valid]
    e_s = np.abs(spatial.z_um - truth)[top & spatial.valid]
    print(f"cliff top: temporal median {np.median(e_t):.1f} um, spatial {np.median(e_s):.1f} um")
    assert np.median(e_t) < 20.0
    assert np.median(e_s) > 1000.0 or spatial.valid[top].mean() < 0.5
