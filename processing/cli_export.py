"""The ``paintscan export`` command: stitched maps to a print package."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from processing.export.errors import ExportError
from processing.stitched_maps import StitchedMapsError


def export_command(
    stitched: Annotated[Path, typer.Argument(help="Folder of stitched whole-painting maps.")],
    printer: Annotated[
        Path | None,
        typer.Option("--printer", help="Printer profile TOML; the shipped default when omitted."),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Package folder (default: STITCHED/../print).")
    ] = None,
    slices: Annotated[bool, typer.Option("--slices", help="Write the voxel slice stack.")] = False,
    png_slices: Annotated[
        bool, typer.Option("--png-slices", help="Write GCVF-style PNG slices too.")
    ] = False,
    gloss_low: Annotated[
        float, typer.Option(help="Percentile of measured gloss mapped to the most matte print.")
    ] = 0.0,
    gloss_high: Annotated[
        float, typer.Option(help="Percentile of measured gloss mapped to the glossiest print.")
    ] = 100.0,
    icc: Annotated[
        Path | None, typer.Option(help="Printer ICC profile, overriding the profile's.")
    ] = None,
) -> None:
    """Turn stitched maps into printer-ready TIFF stacks (color, height, gloss layers, slices)."""
    from processing.export.print_package import ExportOptions, make_print_package
    from processing.export.printer_profile import default_printer_profile, load_printer_profile

    console = Console(soft_wrap=True)
    try:
        profile = load_printer_profile(printer) if printer else default_printer_profile()
        target = out or stitched.parent / "print"
        result = make_print_package(
            stitched,
            profile,
            target,
            options=ExportOptions(
                gloss_low_percentile=gloss_low,
                gloss_high_percentile=gloss_high,
                voxel_slices=slices,
                png_slices=png_slices,
                icc_override=icc,
            ),
        )
    except (ExportError, StitchedMapsError) as exc:
        typer.echo(f"error: export failed: {exc}", err=True)
        raise typer.Exit(2) from None
    console.print(f"print package: {result.folder}")
    console.print(
        f"  {result.out_shape[1]} x {result.out_shape[0]} px at {profile.resolution_dpi:g} dpi"
    )
    console.print(f"  gloss: {result.clipping.describe()}")
    if result.n_layers and (slices or png_slices):
        console.print(f"  slices: {result.n_layers} layers of {profile.layer_thickness_um:g} um")
    for key, path in result.files.items():
        if not key.startswith("png_slice_"):
            console.print(f"  {key}: {path}")


def report_command(
    stitched: Annotated[Path, typer.Argument(help="Folder of stitched whole-painting maps.")],
    package: Annotated[
        Path | None, typer.Option(help="Print package, for the gloss mapping and preview.")
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Report folder (default: STITCHED/../report).")
    ] = None,
    frames: Annotated[int, typer.Option(help="Frames of the moving-light preview.")] = 24,
    archive: Annotated[
        Path | None, typer.Option(help="Scan archive, for the light dose it recorded.")
    ] = None,
    rotation_table: Annotated[
        Path | None,
        typer.Option(help="JSON of `paintscan rotation-consistency --json`, shown as a table."),
    ] = None,
) -> None:
    """Write the HTML scan report (maps, masks, coverage, light dose, moving-light preview)."""
    from processing.cli_rotation import ScanInputError, read_rotation_rows
    from processing.export.preview import write_moving_light_preview
    from processing.export.scan_report import ReportExtras, read_light_dose, write_scan_report

    target = out or stitched.parent / "report"
    try:
        extras = ReportExtras(
            dose=read_light_dose(archive) if archive else None,
            rotation=read_rotation_rows(rotation_table) if rotation_table else [],
        )
        preview = None
        if package is not None:
            preview = write_moving_light_preview(package, target / "preview", frames=frames)[-1]
        html = write_scan_report(stitched, target, package=package, preview=preview, extras=extras)
    except (ExportError, StitchedMapsError, ScanInputError, OSError) as exc:
        typer.echo(f"error: report failed: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"report: {html}")
    if preview is not None:
        typer.echo(f"preview under a moving light: {preview}")


def register(app: typer.Typer) -> None:
    """Add ``export`` and ``report`` to the root app."""
    app.command("export")(export_command)
    app.command("report")(report_command)
