"""``paintscan calibrate ARCHIVE``: solve the rig's calibration from an archive's frames."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

EXIT_USAGE = 2


def default_output(archive: Path) -> Path:
    """``<archive>.calibration/calibration.json``: beside the archive, whose digest stays valid."""
    return archive.with_name(archive.name + ".calibration") / "calibration.json"


def calibrate_command(
    archive: Annotated[Path, typer.Argument(help="Scan archive with calibration frames.")],
    out: Annotated[
        Path | None,
        typer.Option(
            help="Calibration file to write [default: <archive>.calibration/calibration.json]."
        ),
    ] = None,
    world_frame: Annotated[
        str,
        typer.Option(
            help="World frame from: chart (the SG chart on the painting plane), "
            "flat_view (ChArUco view 0 lying on the painting) or nominal (design rig)."
        ),
    ] = "chart",
) -> None:
    """Calibrate cameras, stereo, flat fields and colour from an archive's calibration frames."""
    # OpenCV and colour-science load here, not at CLI start-up.
    from processing.archive.errors import ArchiveError
    from processing.archive.reader import open_archive
    from processing.calibration.errors import CalibrationError
    from processing.calibration.solve import CalibrationOptions, solve_calibration, write_solution

    console = Console()
    target = out or default_output(archive)
    try:
        if world_frame not in ("chart", "nominal", "flat_view"):
            raise typer.BadParameter("--world-frame takes chart, flat_view or nominal")
        arch = open_archive(archive)
        solution = solve_calibration(
            arch,
            CalibrationOptions(world_frame=world_frame),  # type: ignore[arg-type]
        )
        doc = write_solution(solution, target)
    except (CalibrationError, ArchiveError) as exc:
        console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
        raise typer.Exit(EXIT_USAGE) from exc
    table = Table(title=f"calibration of {archive}")
    for col in ("camera", "views", "reproj. RMS px", "fx px", "cx, cy px"):
        table.add_column(col)
    for c in doc.cameras:
        k = c.camera_matrix_px
        table.add_row(
            c.name,
            str(c.charuco_views),
            f"{c.reprojection_rms_px:.3f}",
            f"{k[0][0]:.2f}",
            f"{k[0][2]:.1f}, {k[1][2]:.1f}",
        )
    console.print(table)
    for s in doc.stereo:
        console.print(
            f"stereo {s.from_camera}->{s.to_camera}: RMS {s.reprojection_rms_px:.3f} px, "
            f"{s.views} views, baseline {sum(v * v for v in s.translation_mm) ** 0.5:.2f} mm"
        )
    if doc.chart_reprojection_rms_px is not None:
        console.print(
            f"world frame {doc.world_frame}: chart patch centres RMS "
            f"{doc.chart_reprojection_rms_px:.3f} px"
        )
    else:
        console.print(f"world frame {doc.world_frame}")
    for ce in doc.color:
        console.print(
            f"colour {ce.camera}: ΔE2000 mean {ce.mean_delta_e2000:.2f}, "
            f"max {ce.max_delta_e2000:.2f} over {len(ce.delta_e2000)} SG patches"
        )
    console.print(f"wrote {target}")


def register(app: typer.Typer) -> None:
    """Add ``calibrate`` to the root app."""
    app.command("calibrate")(calibrate_command)
