"""Session fixtures of the reconstruction tests: SIMULATED tiles rendered once (1/16 preset)."""

from __future__ import annotations

import pytest
from rig_scenes import Scene, painting, render_scene


@pytest.fixture(scope="session")
def sunflowers_clean() -> Scene:
    """Sunflowers-like relief, noise off, the paper's 28 frames."""
    return render_scene(painting("sunflowers"), noise=False)


@pytest.fixture(scope="session")
def sunflowers_noisy() -> Scene:
    """The same tile with the sensor's shot and read noise."""
    return render_scene(painting("sunflowers"), noise=True)


@pytest.fixture(scope="session")
def astronaut_clean() -> Scene:
    """Moderate relief, varied gloss, noise off."""
    return render_scene(painting("astronaut"), noise=False)


@pytest.fixture(scope="session")
def flat_clean() -> Scene:
    """Uniform gloss on a flat painting, polariser at 0°, 45° and 90°, noise off."""
    return render_scene(painting("flat"), noise=False, polarizer_angles=(0.0, 45.0, 90.0))
