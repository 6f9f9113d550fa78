"""``paintscan process ARCHIVE``: reconstruct every tile's maps, in parallel, resumable.

Tiles run as Dask tasks: on a LocalCluster of worker processes by default, or
on the cluster at ``--scheduler``. A tile whose ``tile_maps/<tile>/tile.json``
exists is done and skipped. A tile with bad input (a missing or corrupt
frame, frames of the wrong size) is reported with its file and the others go
on; a calibration that does not match the archive stops before any tile.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from processing.archive.errors import ArchiveError
from processing.archive.reader import open_archive
from processing.reconstruct.errors import ReconstructError
from processing.tile_maps import (
    PlannedTileEntry,
    TileMapsSetInfo,
    present_tiles,
    write_tile_maps_set_info,
)

EXIT_PROBLEMS = 1
EXIT_USAGE = 2
TILE_MAPS_DIR = "tile_maps"


@dataclass(frozen=True)
class TileOutcome:
    """What happened to one tile: ``error`` is None when its maps were written."""

    tile_id: str
    error: str | None


def process_one_tile(
    archive_root: str, tile_id: str, calibration_path: str, options_json: str, out_root: str
) -> TileOutcome:
    """Reconstruct and write one tile (runs on a Dask worker); user errors come back as text."""
    from processing.reconstruct.tile_pipeline import (
        ProcessOptions,
        load_tile_calibration,
        process_tile,
        write_tile,
    )

    try:
        archive = open_archive(archive_root)
        cal = load_tile_calibration(archive, Path(calibration_path))
        opts = ProcessOptions.model_validate_json(options_json)
        products = process_tile(archive, tile_id, cal, opts)
        planned = {t.id: t for t in archive.manifest.grid.tiles}[tile_id]
        write_tile(
            Path(out_root) / tile_id,
            products,
            row=planned.row,
            col=planned.col,
            simulated=archive.manifest.simulated,
            write_exr=opts.write_exr,
        )
    except (ReconstructError, ArchiveError) as exc:
        return TileOutcome(tile_id, str(exc))
    return TileOutcome(tile_id, None)


def _set_info(archive_root: Path) -> TileMapsSetInfo:
    from processing.reconstruct.height_grid import FULL_PIXEL_MM
    from processing.virtual_rig.rig import Preset

    archive = open_archive(archive_root)
    m = archive.manifest
    preset = Preset.named(m.rig.preset or "full")
    return TileMapsSetInfo(
        painting=m.painting.name,
        pixel_mm=FULL_PIXEL_MM / preset.scale,
        rows=m.grid.rows,
        cols=m.grid.cols,
        tile_width_mm=m.grid.tile_width_mm,
        tile_height_mm=m.grid.tile_height_mm,
        planned=tuple(
            PlannedTileEntry(tile_id=t.id, row=t.row, col=t.col, x_mm=t.x_mm, y_mm=t.y_mm)
            for t in m.grid.tiles
        ),
        simulated=m.simulated,
    )


def process_command(
    archive: Annotated[Path, typer.Argument(help="Scan archive folder.")],
    calibration: Annotated[
        Path | None,
        typer.Option(
            help="Calibration file [default: the manifest's, else "
            "<archive>.calibration/calibration.json]."
        ),
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option(help="Dask scheduler address, e.g. tcp://host:8786.")
    ] = None,
    workers: Annotated[int, typer.Option(min=1, help="Local worker processes.")] = 1,
    unwrap: Annotated[str, typer.Option(help="auto, temporal or spatial (the paper's).")] = "auto",
    infill: Annotated[str, typer.Option(help="local_max (the paper's) or poisson.")] = "local_max",
    threads: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Threads per tile [default: this machine's cores / --workers locally, "
            "1 per task on a --scheduler].",
        ),
    ] = None,
) -> None:
    """Reconstruct height, color, gloss and masks of every tile into ARCHIVE/tile_maps."""
    console = Console(stderr=True)
    from pydantic import ValidationError

    from processing.reconstruct.tile_pipeline import (
        ProcessOptions,
        default_calibration_path,
        load_tile_calibration,
    )

    try:
        arc = open_archive(archive)
        if threads is None:
            # Tiles already run in parallel across workers: don't oversubscribe the cores.
            threads = 1 if scheduler else max(1, (os.cpu_count() or 1) // workers)
        opts = ProcessOptions.model_validate(
            {"unwrap": unwrap, "infill": infill, "threads": threads}
        )
        cal_path = calibration or default_calibration_path(arc)
        if not cal_path.is_file():
            raise ReconstructError(
                f"{cal_path}: no calibration file (run `paintscan calibrate {archive}` first)"
            )
        load_tile_calibration(arc, cal_path)  # refuse a mismatching calibration up front
        info = _set_info(archive)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"])
        console.print(f"[bold red]error:[/] option {key}: {err['msg']}", highlight=False)
        raise typer.Exit(EXIT_USAGE) from exc
    except (ArchiveError, ReconstructError) as exc:
        console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
        raise typer.Exit(EXIT_USAGE) from exc
    out = archive / TILE_MAPS_DIR
    write_tile_maps_set_info(out, info)
    done, _ = present_tiles(out, info)
    on_disk = set(arc.tile_ids())
    todo = [t.tile_id for t in info.planned if t.tile_id not in done and t.tile_id in on_disk]
    absent = [t.tile_id for t in info.planned if t.tile_id not in on_disk]
    for tid in absent:
        console.print(f"warning: tile {tid}: not in the archive, skipped", highlight=False)
    if done:
        console.print(f"{len(done)} tile(s) already done, skipped", highlight=False)
    failures = _run(todo, archive, cal_path, opts, out, scheduler, workers, console)
    if failures:
        raise typer.Exit(EXIT_PROBLEMS)


def _run(
    todo: list[str],
    archive: Path,
    cal_path: Path,
    opts: object,
    out: Path,
    scheduler: str | None,
    workers: int,
    console: Console,
) -> int:
    if not todo:
        return 0
    from dask.distributed import Client, LocalCluster, as_completed

    options_json = opts.model_dump_json()  # type: ignore[attr-defined]
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            memory_limit=0,
            dashboard_address=":0",
        )
        client = Client(cluster)
    else:
        client = Client(scheduler)
    failures = 0
    try:
        futures = [
            client.submit(
                process_one_tile,
                str(archive),
                tid,
                str(cal_path),
                options_json,
                str(out),
                key=f"process-{tid}",
                pure=False,
            )
            for tid in todo
        ]
        with Progress(
            TextColumn("[progress.description]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console,
        ) as bar:
            task = bar.add_task("tiles", total=len(futures))
            for fut in as_completed(futures):
                result: TileOutcome = fut.result()
                if result.error is not None:
                    failures += 1
                    bar.console.print(f"[bold red]error:[/] {result.error}", highlight=False)
                bar.advance(task)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    console.print(f"{len(todo) - failures} tile(s) processed, {failures} failed", highlight=False)
    return failures


def register(app: typer.Typer) -> None:
    """Add ``paintscan process`` to the root app."""
    app.command("process")(process_command)
