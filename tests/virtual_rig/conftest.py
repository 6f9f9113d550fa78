"""Shared fixtures of the virtual-rig tests: reduced presets and small paintings only."""

from __future__ import annotations

import pytest

from processing.virtual_rig import Rig, nominal_rig, perturbed_rig


@pytest.fixture(scope="session")
def nominal_sixteenth() -> Rig:
    return nominal_rig("sixteenth")


@pytest.fixture(scope="session")
def true_sixteenth() -> Rig:
    return perturbed_rig("sixteenth", seed=11)
