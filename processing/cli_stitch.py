"""``paintscan stitch``: whole-painting maps from an archive's tile maps or a tile-maps set."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console

from processing.tile_maps import SET_INDEX

ARCHIVE_TILE_MAPS = "tile_maps"


def resolve_tile_set(path: Path) -> Path:
    """The tile-maps set of ``path``: the path itself, or ``<archive>/tile_maps``."""
    from processing.stitching.errors import StitchError

    if (path / SET_INDEX).is_file():
        return path
    if (path / "manifest.json").is_file():
        inner = path / ARCHIVE_TILE_MAPS
        if (inner / SET_INDEX).is_file():
            return inner
        raise StitchError(
            f"{path}: archive has no tile maps ({inner / SET_INDEX} missing); "
            "run `paintscan process` first"
        )
    raise StitchError(f"{path}: neither a tile-maps set ({SET_INDEX}) nor a scan archive")


def register(app: typer.Typer) -> None:
    """Add ``stitch`` to ``app``."""

    @app.command("stitch")
    def stitch(
        source: Annotated[Path, typer.Argument(help="Scan archive or tile-maps set folder.")],
        out: Annotated[
            Path | None, typer.Option("--out", help="Stitched folder [default: SOURCE/stitched].")
        ] = None,
        scheduler: Annotated[
            str | None, typer.Option("--scheduler", help="Dask scheduler address (tcp://...).")
        ] = None,
        workers: Annotated[
            int, typer.Option("--workers", min=0, help="Local worker processes; 0 = in-process.")
        ] = 2,
        max_shift_mm: Annotated[
            float, typer.Option("--max-shift-mm", help="Search radius around the stage prior.")
        ] = 1.0,
        exr: Annotated[bool, typer.Option("--exr/--no-exr", help="Also write height EXR.")] = True,
    ) -> None:
        """Register, harmonise and blend every tile into whole-painting maps."""
        # The stitcher pulls in dask and scipy: imported here, not at CLI start-up.
        from processing.stitched_maps import StitchedMapsError
        from processing.stitching.errors import StitchError
        from processing.stitching.executors import (
            DaskExecutor,
            Executor,
            InlineExecutor,
            start_client,
        )
        from processing.stitching.params import StitchParams
        from processing.stitching.stitch import stitch_folder
        from processing.tile_maps import TileMapsError

        console = Console()
        t0 = time.perf_counter()
        client = None
        try:
            root = resolve_tile_set(source)
            target = out or source / "stitched"
            params = StitchParams(max_shift_mm=max_shift_mm)
            executor: Executor = InlineExecutor()
            if scheduler or workers > 0:
                client = start_client(scheduler=scheduler, workers=max(workers, 1))
                executor = DaskExecutor(client)
            report = stitch_folder(
                root,
                target,
                params=params,
                executor=executor,
                exr_height=exr,
                on_phase=lambda name, s: console.print(f"{s:7.1f} s  {name}"),
            )
        except (StitchError, TileMapsError, StitchedMapsError) as exc:
            console.print(f"[red]error:[/red] {exc}", soft_wrap=True)
            raise typer.Exit(2) from None
        finally:
            if client is not None:
                client.close()
        kept = [p for p in report.pairs if p.status == "kept"]
        res = np.array([p.residual_px for p in kept]) if kept else np.zeros(1)
        console.print(
            f"stitched {len(report.tiles)} tiles into {target} "
            f"({report.canvas_shape[0]} x {report.canvas_shape[1]} px) "
            f"in {time.perf_counter() - t0:.1f} s"
        )
        console.print(
            f"pairs: {len(kept)} kept, residual RMS {float(np.sqrt(np.mean(res**2))):.3f} px, "
            f"max {float(res.max()):.3f} px"
        )
        for p in report.dropped:
            console.print(
                f"[yellow]dropped pair[/yellow] {p.tile_i}-{p.tile_j}: {p.status} "
                f"(score {p.score:.3f}, threshold {report.false_match.score_threshold:.3f}, "
                f"residual {p.residual_px:.2f} px)"
            )
        for t in report.missing_tiles:
            console.print(f"[yellow]missing tile[/yellow] {t}: left as a hole (coverage 0)")
        for t in report.unconstrained_tiles:
            console.print(f"[yellow]unregistered tile[/yellow] {t}: placed at its stage position")
