"""``paintscan rotation-consistency``: the paper's table of gloss differences between rotated scans.

Each SCAN is a stitched folder (``maps.json``), a scan archive (its ``stitched/``
folder, else its single processed tile in ``tile_maps/``) or one tile's maps
folder (``tile.json``). The maths is ``processing/reconstruct/rotation_consistency.py``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import typer
from numpy.typing import NDArray
from rich.console import Console
from rich.table import Table

if TYPE_CHECKING:
    from processing.export.scan_report import RotationRow
    from processing.reconstruct.rotation_consistency import RotatedScan, RotationConsistency

TABLE_FORMAT = "paintscan-rotation-consistency"


class ScanInputError(Exception):
    """A scan folder cannot be read for the comparison; the message names it."""


def _rotation_from_manifest(archive: Path) -> int | None:
    try:
        doc = json.loads((archive / "manifest.json").read_text(encoding="utf-8"))
        return int(doc["painting"]["rotation_deg"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _minus_plane(z: NDArray[np.float32], ok: NDArray[np.bool_]) -> NDArray[np.float32]:
    """Height minus its least-squares plane over ``ok`` (scans may sit at different tilts)."""
    rows, cols = np.nonzero(ok)
    if rows.size < 3:
        return np.zeros_like(z)
    a = np.stack([rows, cols, np.ones_like(rows)], axis=1).astype(np.float64)
    coef = np.linalg.lstsq(a, z[ok].astype(np.float64), rcond=None)[0]
    rr, cc = np.mgrid[0 : z.shape[0], 0 : z.shape[1]]
    return np.asarray(z - (coef[0] * rr + coef[1] * cc + coef[2]), np.float32)


def scan_from_arrays(
    rotation: int,
    color: NDArray[np.float32],
    height: NDArray[np.float32],
    gloss: NDArray[np.float32],
    masked: NDArray[np.bool_],
    measured: NDArray[np.bool_],
) -> RotatedScan:
    """A ``RotatedScan`` from one scan's maps, registered on log-luminance and de-tilted height.

    Parameters
    ----------
    rotation : the painting's turn, deg
    color : (rows, cols, 3) float32 linear RGB reflectance
    height : (rows, cols) float32, µm
    gloss : (rows, cols) float32 corrected gloss, relative
    masked, measured : (rows, cols) bool
    """
    from processing.reconstruct.rotation_consistency import RotatedScan
    from processing.stitching.registration import feature_stack

    ok = measured & np.isfinite(height)
    feats = feature_stack(color, _minus_plane(height, ok), ok)
    return RotatedScan(rotation, gloss, masked, measured & np.isfinite(gloss), feats)


def _read(arr: Any, step: int) -> NDArray[Any]:
    from processing.stitched_maps import read_decimated

    return read_decimated(arr, step) if step > 1 else np.asarray(arr[...])


def load_scan(path: Path, rotation: int | None, *, step: int = 1) -> tuple[RotatedScan, float]:
    """One scan's maps for the comparison, and their pixel pitch in mm.

    Parameters
    ----------
    path : Path
        Stitched folder, scan archive or one tile's maps folder.
    rotation : int or None
        The painting's turn for this scan (deg); None reads the archive's manifest.
    step : int
        Read every ``step``-th row and column (large paintings).

    Raises
    ------
    ScanInputError
        Naming ``path`` when it is none of the above, unreadable, or of unknown rotation.
    """
    from processing.stitched_maps import StitchedMapsError, open_stitched_maps
    from processing.tile_maps import TileMapsError, has_tile_map, open_tile_map, read_tile_info

    archive: Path | None = None
    folder = path
    if (path / "manifest.json").is_file():
        archive = path
        tiles = sorted(p.parent for p in (path / "tile_maps").glob("*/tile.json"))
        if (path / "stitched" / "maps.json").is_file():
            folder = path / "stitched"
        elif len(tiles) == 1:
            folder = tiles[0]
        else:
            raise ScanInputError(
                f"{path}: archive has no stitched maps and {len(tiles)} processed tiles; "
                "run `paintscan stitch` first"
            )
    elif (path.parent / "manifest.json").is_file():
        archive = path.parent
    elif (path.parent.parent / "manifest.json").is_file():  # ARCHIVE/tile_maps/<tile>
        archive = path.parent.parent
    if rotation is None:
        rotation = _rotation_from_manifest(archive) if archive is not None else None
        if rotation is None:
            raise ScanInputError(
                f"{path}: rotation unknown (no archive manifest); give --rotations"
            )
    try:
        if (folder / "maps.json").is_file():
            m = open_stitched_maps(folder)
            color = _read(m.color_linear, step).astype(np.float32) / np.float32(65535.0)
            cover = _read(m.coverage, step) > 0
            # Stitched maps carry no infill mask yet: other infilled pixels count as unmasked.
            masked = (_read(m.mask_normal, step) > 0) | (_read(m.mask_shadow, step) > 0)
            height, gloss, pixel_mm = _read(m.height_um, step), _read(m.gloss, step), m.pixel_mm
        elif (folder / "tile.json").is_file():
            info = read_tile_info(folder)

            def tile_map(name: str) -> NDArray[Any]:
                return _read(open_tile_map(folder, name, info), step)

            color = tile_map("color_linear").astype(np.float32)
            if info.color_dtype == "uint16":
                color /= np.float32(65535.0)
            cover = tile_map("valid") > 0
            if has_tile_map(folder, "mask_infilled"):  # every infilled pixel
                masked = tile_map("mask_infilled") > 0
            else:  # a set written before it: only the normal and shadow masks are known
                masked = (tile_map("mask_normal") > 0) | (tile_map("mask_shadow") > 0)
            height, gloss, pixel_mm = tile_map("height_um"), tile_map("gloss"), info.pixel_mm
        else:
            raise ScanInputError(
                f"{path}: not a stitched folder (maps.json), tile maps (tile.json) or scan archive"
            )
    except (StitchedMapsError, TileMapsError, OSError) as exc:
        raise ScanInputError(f"{path}: {exc}") from exc
    scan = scan_from_arrays(
        rotation,
        color,
        np.asarray(height, np.float32),
        np.asarray(gloss, np.float32),
        masked,
        cover,
    )
    return scan, pixel_mm * step


def table_json(result: RotationConsistency, scans: list[Path]) -> dict[str, Any]:
    """The result as the JSON document ``--json`` writes (and ``report --rotation-table`` reads)."""

    def stats(s: Any) -> dict[str, float | int]:
        return {
            "mean_pct": s.mean_pct,
            "std_pct": s.std_pct,
            "mean_abs_pct": s.mean_abs_pct,
            "std_abs_pct": s.std_abs_pct,
            "n_px": s.n_px,
        }

    rots = list(result.registrations)
    return {
        "format": TABLE_FORMAT,
        "version": 1,
        "pixel_mm": result.pixel_mm,
        "gloss_range": list(result.gloss_range),
        "region_px": result.region_px,
        "spread_pct": {str(k): v for k, v in result.spread_pct.items()},
        "scans": [
            {
                "path": str(p),
                "rotation_deg": r,
                "shift_px": list(result.registrations[r].shift_px),
                "score": result.registrations[r].score,
            }
            for p, r in zip(scans, rots, strict=True)
        ],
        "pairs": [
            {
                "pair": p.label,
                "unmasked": stats(p.unmasked),
                "masked": stats(p.masked),
                "all": stats(p.all),
            }
            for p in result.pairs
        ],
    }


def read_rotation_rows(path: Path) -> list[RotationRow]:
    """The report's rotation rows from a ``--json`` table: unmasked pixels, then all pixels.

    Raises
    ------
    ScanInputError
        Naming the file when it is missing or not such a table.
    """
    from processing.export.scan_report import RotationRow

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        if doc.get("format") != TABLE_FORMAT:
            raise ValueError(f"format {doc.get('format')!r}, expected {TABLE_FORMAT!r}")
        rows = []
        for which, label in (("unmasked", "unmasked in both"), ("all", "all, infill included")):
            for p in doc["pairs"]:
                s = p[which]
                rows.append(RotationRow(f"{p['pair']} ({label})", s["mean_pct"], s["std_pct"]))
        return rows
    except FileNotFoundError as exc:
        raise ScanInputError(f"{path}: missing") from exc
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ScanInputError(f"{path}: not a rotation-consistency table ({exc})") from exc


def print_table(result: RotationConsistency, console: Console) -> None:
    """The paper's table (μ, σ of ``I_a − I_b``, % of the gloss range), unmasked and all pixels."""
    t = Table(title="gloss differences I_a - I_b, % of the common gloss range")
    for col in ("pair", "μ", "σ", "mean |Δ|", "μ (all)", "σ (all)", "pixels (all)"):
        t.add_column(col, justify="left" if col == "pair" else "right")
    for p in result.pairs:
        u, a = p.unmasked, p.all
        t.add_row(
            p.label,
            f"{u.mean_pct:.2f} %",
            f"{u.std_pct:.2f} %",
            f"{u.mean_abs_pct:.2f} %",
            f"{a.mean_pct:.2f} %",
            f"{a.std_pct:.2f} %",
            f"{u.n_px} ({a.n_px})",
        )
    console.print(t)
    lo, hi = result.gloss_range
    spread = ", ".join(f"{v:.1f}" for v in result.spread_pct.values())
    console.print(
        "μ, σ, mean |Δ|: pixels unmasked in both scans; (all): infilled pixels included.\n"
        f"common region {result.region_px} px at {result.pixel_mm:g} mm; "
        f"gloss range {lo:.4g} .. {hi:.4g} (relative) = 0 .. 100 %; "
        f"σ of each scan's gloss {spread} %; the paper: σ 10.9-12.1 %",
        highlight=False,
    )


def rotation_consistency_command(
    scans: Annotated[
        list[Path],
        typer.Argument(help="Stitched folders, scan archives or tile-maps folders, one per scan."),
    ],
    rotations: Annotated[
        str | None,
        typer.Option(help="Each scan's rotation, e.g. 0,90,180,270 (default: from the manifests)."),
    ] = None,
    margin_mm: Annotated[
        float, typer.Option(help="Leave out this much of the common area's edge, mm.")
    ] = 1.0,
    region_mm: Annotated[
        tuple[float, float, float, float] | None,
        typer.Option(help="Sample region X0 Y0 X1 Y1, mm in the first scan's upright frame."),
    ] = None,
    subpixel: Annotated[
        bool, typer.Option(help="Sub-pixel alignment (--no-subpixel: nearest pixel, the paper's).")
    ] = True,
    range_percentiles: Annotated[
        tuple[float, float],
        typer.Option(help="Percentiles of the common gloss range (0 100: min-max, the paper's)."),
    ] = (0.0, 100.0),
    step: Annotated[int, typer.Option(min=1, help="Read every STEP-th pixel (large maps).")] = 1,
    json_out: Annotated[
        Path | None, typer.Option("--json", help="Also write the table as JSON (for the report).")
    ] = None,
) -> None:
    """Compare the gloss of rotated scans of one painting: μ and σ of each pair's difference."""
    from processing.reconstruct.rotation_consistency import (
        RotationConsistencyError,
        region_px_from_mm,
        rotation_consistency,
    )

    err = Console(stderr=True)

    def fail(message: str) -> typer.Exit:
        err.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
        return typer.Exit(2)

    rots: list[int | None] = [None] * len(scans)
    if rotations is not None:
        try:
            rots = [int(v) for v in rotations.split(",")]
        except ValueError:
            raise fail(f"--rotations takes comma-separated degrees, got {rotations!r}") from None
        if len(rots) != len(scans):
            raise fail(f"--rotations gives {len(rots)} values for {len(scans)} scans")
    try:
        loaded = [load_scan(p, r, step=step) for p, r in zip(scans, rots, strict=True)]
        pitches = {round(px, 9) for _, px in loaded}
        if len(pitches) != 1:
            bad = next(p for p, (_, px) in zip(scans, loaded, strict=True) if px != loaded[0][1])
            raise ScanInputError(f"{bad}: pixel {loaded[0][1]:g} mm expected, maps differ")
        pixel_mm = loaded[0][1]
        first = loaded[0][0]
        upright = first.gloss.shape if first.rotation_deg in (0, 180) else first.gloss.shape[::-1]
        region = (
            region_px_from_mm((upright[0], upright[1]), pixel_mm, region_mm) if region_mm else None
        )
        result = rotation_consistency(
            [s for s, _ in loaded],
            pixel_mm=pixel_mm,
            margin_px=round(margin_mm / pixel_mm),
            region=region,
            subpixel=subpixel,
            low_percentile=range_percentiles[0],
            high_percentile=range_percentiles[1],
        )
    except (ScanInputError, RotationConsistencyError) as exc:
        raise fail(str(exc)) from None
    console = Console()
    for p, (s, _) in zip(scans, loaded, strict=True):
        reg = result.registrations[s.rotation_deg]
        console.print(
            f"  {s.rotation_deg:3d}°: {p}  shift {reg.shift_px[0]:+.2f}, {reg.shift_px[1]:+.2f} px"
            f"  (score {reg.score:.2f})",
            highlight=False,
        )
    print_table(result, console)
    if json_out is not None:
        json_out.write_text(json.dumps(table_json(result, scans), indent=2) + "\n", "utf-8")
        console.print(f"table: {json_out}", highlight=False)


def register(app: typer.Typer) -> None:
    """Add ``rotation-consistency`` to the root app."""
    app.command("rotation-consistency")(rotation_consistency_command)
