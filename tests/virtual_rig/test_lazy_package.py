"""The package imports its submodules lazily: one light submodule does not load OpenCV or colour."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys

import pytest

from processing import virtual_rig

HEAVY = ("colour", "cv2")


def _modules_after(statement: str) -> list[str]:
    """Which of HEAVY a fresh interpreter holds after running ``statement``."""
    report = f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    code = f"import json, sys\n{statement}\n{report}"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    loaded: list[str] = json.loads(out.stdout.strip().splitlines()[-1])
    return loaded


@pytest.mark.parametrize(
    "statement",
    [
        "import processing.virtual_rig.errors",
        "import processing.virtual_rig.routine",
        "from processing.virtual_rig import FrameSpec, RenderError",
    ],
)
def test_light_imports_do_not_load_opencv_or_colour(statement: str) -> None:
    assert _modules_after(statement) == []


def test_a_heavy_name_still_loads_its_submodule() -> None:
    # calibration renders ChArUco boards and the ColorChecker: it needs both at import
    loaded = _modules_after("from processing.virtual_rig import render_calibration")
    assert sorted(loaded) == ["colour", "cv2"]


def test_every_public_name_resolves_to_its_submodules_object() -> None:
    homes = virtual_rig._SUBMODULE_NAMES
    assert sorted(n for names in homes.values() for n in names) == sorted(virtual_rig.__all__)
    for module, names in homes.items():
        sub = importlib.import_module(f"processing.virtual_rig.{module}")
        for name in names:
            assert getattr(virtual_rig, name) is getattr(sub, name)


def test_an_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="has no attribute 'nope'"):
        virtual_rig.nope  # noqa: B018


def test_contact_sheet_is_the_function_even_after_its_submodule_was_imported() -> None:
    code = (
        "import inspect, processing.virtual_rig.contact_sheet\n"
        "from processing.virtual_rig import contact_sheet\n"
        "assert inspect.isfunction(contact_sheet), contact_sheet\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
