"""Ground truth written beside an archive, never inside it.

``<archive>.truth/`` holds the painting maps as float32 TIFF (zlib, lossless),
``painting.json`` (pixel size, origin, rotation and how to map this scan's world
coordinates back to the upright painting), the true as-built rig
(``rig_true.toml``) and the true stage positions of each tile (``tiles_true.json``).
Reconstruction reads the archive only; evaluation reads both.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tifffile

from processing.archive.digest import fsync_dir, write_atomic
from processing.archive.errors import ArchiveError
from processing.virtual_rig.painting import PaintingTruth

TRUTH_SUFFIX = ".truth"
_MAPS = ("albedo", "height_um", "specular", "roughness")


def truth_dir_for(archive: Path) -> Path:
    """``<archive>.truth`` next to the archive folder."""
    archive = Path(archive)
    return archive.with_name(archive.name + TRUTH_SUFFIX)


@dataclass(frozen=True)
class TrueTile:
    """Where the gantry really was for a tile (commanded plus simulated stage error), mm."""

    tile_id: str
    commanded_mm: tuple[float, float]
    true_mm: tuple[float, float]


def upright_affine(truth: PaintingTruth, upright_size_mm: tuple[float, float]) -> list[list[float]]:
    """2 x 3 matrix A mapping this scan's world (x, y, 1) mm to upright-painting (x', y') mm.

    Upright painting coordinates have their origin at the upright painting's
    top-left corner. Turning the painting counter-clockwise by 90 deg moves an
    upright point (x', y') to (y', W - x') relative to the turned top-left corner.
    """
    w, h = upright_size_mm
    ox, oy = truth.origin_x_mm, truth.origin_y_mm
    k = (truth.rotation_deg // 90) % 4
    # Inverse of the turn, applied after removing the origin: (u, v) = world - origin.
    if k == 0:
        m = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    elif k == 1:  # u = y', v = w - x'  ->  x' = w - v, y' = u
        m = [[0.0, -1.0, w], [1.0, 0.0, 0.0]]
    elif k == 2:  # u = w - x', v = h - y'
        m = [[-1.0, 0.0, w], [0.0, -1.0, h]]
    else:  # u = h - y', v = x'  ->  x' = v, y' = h - u
        m = [[0.0, 1.0, 0.0], [-1.0, 0.0, h]]
    a, b, c = m[0]
    d, e, f = m[1]
    return [[a, b, c - a * ox - b * oy], [d, e, f - d * ox - e * oy]]


def write_truth(
    archive: Path,
    truth: PaintingTruth,
    *,
    upright_size_mm: tuple[float, float],
    generator: dict[str, Any],
    rig_toml: bytes,
    tiles: list[TrueTile],
) -> Path:
    """Write the ground truth of one scan beside ``archive``; return the folder."""
    out = truth_dir_for(archive)
    out.mkdir(parents=True, exist_ok=True)
    for name in _MAPS:
        arr = np.asarray(getattr(truth, name), dtype=np.float32)
        tifffile.imwrite(
            out / f"{name}.tiff",
            arr,
            photometric="rgb" if arr.ndim == 3 else "minisblack",
            compression="zlib",
            description=json.dumps({"map": name, "pixel_mm": truth.pixel_mm, "dtype": "float32"}),
            metadata=None,
        )
    info = {
        "name": truth.name,
        "pixel_mm": truth.pixel_mm,
        "origin_x_mm": truth.origin_x_mm,
        "origin_y_mm": truth.origin_y_mm,
        "rotation_deg": truth.rotation_deg,
        "shape_rows_cols": list(truth.shape),
        "upright_size_mm": list(upright_size_mm),
        "world_to_upright_mm": upright_affine(truth, upright_size_mm),
        "maps": {n: f"{n}.tiff" for n in _MAPS},
        "units": {
            "albedo": "linear RGB",
            "height_um": "um",
            "specular": "rho_s",
            "roughness": "GGX alpha",
        },
        "generator": generator,
    }
    write_atomic(out / "painting.json", (json.dumps(info, indent=2) + "\n").encode())
    write_atomic(out / "rig_true.toml", rig_toml)
    tiles_json = [
        {"tile_id": t.tile_id, "commanded_mm": list(t.commanded_mm), "true_mm": list(t.true_mm)}
        for t in tiles
    ]
    write_atomic(out / "tiles_true.json", (json.dumps(tiles_json, indent=2) + "\n").encode())
    fsync_dir(out)
    return out


def read_truth(folder: Path) -> PaintingTruth:
    """The painting truth stored in a ``.truth`` folder."""
    try:
        info = json.loads((folder / "painting.json").read_text())
        maps = {n: tifffile.imread(folder / info["maps"][n]) for n in _MAPS}
    except (OSError, ValueError, KeyError) as exc:
        raise ArchiveError(f"{folder}: not a ground-truth folder ({exc})") from exc
    return PaintingTruth(
        albedo=maps["albedo"],
        height_um=maps["height_um"],
        specular=maps["specular"],
        roughness=maps["roughness"],
        pixel_mm=float(info["pixel_mm"]),
        name=str(info["name"]),
        origin_x_mm=float(info["origin_x_mm"]),
        origin_y_mm=float(info["origin_y_mm"]),
        rotation_deg=int(info["rotation_deg"]),
    )


def read_true_tiles(folder: Path) -> list[TrueTile]:
    """The true stage positions of every tile."""
    rows = json.loads((folder / "tiles_true.json").read_text())
    return [
        TrueTile(
            r["tile_id"],
            (r["commanded_mm"][0], r["commanded_mm"][1]),
            (r["true_mm"][0], r["true_mm"][1]),
        )
        for r in rows
    ]
