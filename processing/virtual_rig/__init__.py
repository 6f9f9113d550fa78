"""The virtual rig: a physically based simulation of the paintscan scanner head.

World frame (also in ``docs/virtual-rig.md``): the painting plane is z = 0,
+z points out of the painting towards the rig, x to the painting's right and
y towards the painting's bottom; units are millimetres. (With x right and
y down as seen from the rig this frame is left-handed; world→camera matrices
therefore have det −1, see ``rig.py``.) Painting maps are row-major arrays:
row index along +y, column along +x; pixel (r, c) has its centre at
(origin_x + (c + 0.5)·pixel, origin_y + (r + 0.5)·pixel). Camera pixels use
OpenCV's convention: (u, v) = (column, row), centres at integers.

With the gantry at stage (x, y) the tile centre is world (x, y, 0); the rig's
poses are stored for stage (0, 0) and moved rigidly.

Everything rendered here is simulated, and says so in its metadata.

The names below load their submodule on first use (PEP 562), so importing one
submodule (``errors``, ``routine``) does not load OpenCV or colour-science;
``from processing.virtual_rig import X`` works as before.
"""

from __future__ import annotations

import importlib
import sys
from types import ModuleType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from processing.virtual_rig.calibration import (
        CalibrationFrame,
        CalibrationSet,
        CharucoSpec,
        ColorCheckerPatch,
        render_calibration,
    )
    from processing.virtual_rig.contact_sheet import contact_sheet
    from processing.virtual_rig.errors import RenderError, RigFileError, VirtualRigError
    from processing.virtual_rig.optics import brewster_angle_rad, fresnel_rs_rp, malus_transmission
    from processing.virtual_rig.painting import PaintingTruth
    from processing.virtual_rig.render import (
        TileScene,
        fringe_modulation,
        gloss_buffers,
        prepare_scene,
        render_frame,
        render_tile,
        stereo_buffers,
    )
    from processing.virtual_rig.rig import (
        CameraModel,
        LedPanel,
        Polarizer,
        Preset,
        ProjectorModel,
        Rig,
        nominal_rig,
        perturbed_rig,
    )
    from processing.virtual_rig.rig_file import load_rig, rig_from_dict, rig_to_dict, save_rig
    from processing.virtual_rig.routine import Exposures, FrameSpec, PatternSet, tile_routine
    from processing.virtual_rig.sensor import SensorModel

#: The public names, by the submodule that defines them.
_SUBMODULE_NAMES: dict[str, tuple[str, ...]] = {
    "calibration": (
        "CalibrationFrame",
        "CalibrationSet",
        "CharucoSpec",
        "ColorCheckerPatch",
        "render_calibration",
    ),
    "contact_sheet": ("contact_sheet",),
    "errors": ("RenderError", "RigFileError", "VirtualRigError"),
    "optics": ("brewster_angle_rad", "fresnel_rs_rp", "malus_transmission"),
    "painting": ("PaintingTruth",),
    "render": (
        "TileScene",
        "fringe_modulation",
        "gloss_buffers",
        "prepare_scene",
        "render_frame",
        "render_tile",
        "stereo_buffers",
    ),
    "rig": (
        "CameraModel",
        "LedPanel",
        "Polarizer",
        "Preset",
        "ProjectorModel",
        "Rig",
        "nominal_rig",
        "perturbed_rig",
    ),
    "rig_file": ("load_rig", "rig_from_dict", "rig_to_dict", "save_rig"),
    "routine": ("Exposures", "FrameSpec", "PatternSet", "tile_routine"),
    "sensor": ("SensorModel",),
}
_HOME = {name: module for module, names in _SUBMODULE_NAMES.items() for name in names}

__all__ = [
    "CalibrationFrame",
    "CalibrationSet",
    "CameraModel",
    "CharucoSpec",
    "ColorCheckerPatch",
    "Exposures",
    "FrameSpec",
    "LedPanel",
    "PaintingTruth",
    "PatternSet",
    "Polarizer",
    "Preset",
    "ProjectorModel",
    "RenderError",
    "Rig",
    "RigFileError",
    "SensorModel",
    "TileScene",
    "VirtualRigError",
    "brewster_angle_rad",
    "contact_sheet",
    "fresnel_rs_rp",
    "fringe_modulation",
    "gloss_buffers",
    "load_rig",
    "malus_transmission",
    "nominal_rig",
    "perturbed_rig",
    "prepare_scene",
    "render_calibration",
    "render_frame",
    "render_tile",
    "rig_from_dict",
    "rig_to_dict",
    "save_rig",
    "stereo_buffers",
    "tile_routine",
]


def __getattr__(name: str) -> Any:
    """Import the submodule defining ``name`` when it is first asked for."""
    module = _HOME.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


class _Package(ModuleType):
    """This package's module type: a submodule named like its public function stays hidden.

    The import system binds every loaded submodule on its package; for
    ``contact_sheet`` (function and submodule) the eager package bound the
    function last, and so does this.
    """

    def __setattr__(self, name: str, value: object) -> None:
        if isinstance(value, ModuleType) and _HOME.get(name) == name:
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
