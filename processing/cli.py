"""Commands of this area, added to the root ``paintscan`` app by ``register``.

One small function per command; each turns user errors (the area's exception
classes) into a one-line message and exit code 2.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Literal, cast

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

EXIT_PROBLEMS = 1
EXIT_USAGE = 2
_ROTATIONS = (0, 90, 180, 270)


def _fail(console: Console, message: str) -> typer.Exit:
    console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    return typer.Exit(EXIT_USAGE)


def _parse_floats(text: str, option: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError as exc:
        raise typer.BadParameter(f"{option} takes comma-separated numbers, got {text!r}") from exc
    if not values:
        raise typer.BadParameter(f"{option} needs at least one value")
    return values


def _parse_rotations(text: str) -> tuple[int, ...]:
    values = _parse_floats(text, "--rotations")
    if any(v not in _ROTATIONS for v in values) or len(set(values)) != len(values):
        raise typer.BadParameter(
            f"--rotations takes distinct values from 0,90,180,270, got {text!r}"
        )
    return tuple(int(v) for v in values)


def simulate_command(
    out: Annotated[
        Path, typer.Argument(help="Output folder (one archive, or rot000/ ... per rotation).")
    ],
    preset: Annotated[
        str, typer.Option(help="Render resolution: full, eighth or sixteenth.")
    ] = "eighth",
    painting: Annotated[str, typer.Option(help="sunflowers, astronaut or flat.")] = "sunflowers",
    size_mm: Annotated[
        tuple[float, float] | None,
        typer.Option(help="Painting width and height, mm.", show_default=False),
    ] = None,
    tiles_x: Annotated[int | None, typer.Option(help="Tile columns (with --tiles-y).")] = None,
    tiles_y: Annotated[int | None, typer.Option(help="Tile rows (with --tiles-x).")] = None,
    overlap: Annotated[float, typer.Option(help="Minimum overlap between tiles, 0..1.")] = 0.3,
    rotations: Annotated[
        str, typer.Option(help="Painting rotations to scan, e.g. 0,90,180,270.")
    ] = "0",
    patterns: Annotated[
        str, typer.Option(help="paper (1 x 6 steps) or multi (3 x 4 steps).")
    ] = "paper",
    polarizer_angles: Annotated[
        str, typer.Option(help="Gloss polariser angles, e.g. 0,90,45.")
    ] = "0,90",
    seed: Annotated[int, typer.Option(help="Seed of the painting, rig and noise.")] = 0,
    workers: Annotated[int, typer.Option(help="Render threads.")] = 1,
    charuco_poses: Annotated[int, typer.Option(help="ChArUco board poses to render.")] = 9,
    exposure: Annotated[
        str,
        typer.Option(
            help="Fringe exposure: metered (per tile from its colour frames, with an 8x "
            "bracket where dark) or fixed (0.04 s, the paper's 28 frames)."
        ),
    ] = "metered",
    meter_whole_frame: Annotated[
        bool,
        typer.Option(
            "--meter-whole-frame",
            help="Meter each tile on its whole frames, not only on the painting "
            "(--exposure metered).",
        ),
    ] = False,
    meter_margin_mm: Annotated[
        float | None,
        typer.Option(
            help="Meter only the pixels imaging the painting at least this far in from its "
            "edge, mm (default 10; --exposure metered).",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Render a SIMULATED scan of a synthetic painting into scan archive(s), truth beside them."""
    from processing.archive.errors import ArchiveError
    from processing.exposure import ExposurePolicy
    from processing.synthetic.paintings import PAINTING_KINDS, PaintingKind
    from processing.synthetic.simulate_scan import SimulationRequest, simulate_scan
    from processing.virtual_rig.errors import VirtualRigError
    from processing.virtual_rig.painting import PaintingError

    console = Console(stderr=True)
    if painting not in PAINTING_KINDS:
        raise _fail(console, f"--painting {painting!r}: choose one of {', '.join(PAINTING_KINDS)}")
    if patterns not in ("paper", "multi"):
        raise _fail(console, f"--patterns {patterns!r}: choose paper or multi")
    if (tiles_x is None) != (tiles_y is None):
        raise _fail(console, "--tiles-x and --tiles-y go together")
    if workers < 1:
        raise _fail(console, f"--workers must be at least 1, got {workers}")
    if exposure not in ("metered", "fixed"):
        raise _fail(console, f"--exposure {exposure!r}: choose metered or fixed")
    if exposure == "fixed" and (meter_whole_frame or meter_margin_mm is not None):
        raise _fail(console, "--meter-whole-frame and --meter-margin-mm need --exposure metered")
    if meter_whole_frame and meter_margin_mm is not None:
        raise _fail(console, "--meter-whole-frame and --meter-margin-mm exclude each other")
    if meter_margin_mm is not None and not 0.0 <= meter_margin_mm < float("inf"):
        raise _fail(
            console, f"--meter-margin-mm must be a finite number >= 0, got {meter_margin_mm:g}"
        )
    # The request's default policy meters the painting less its default margin.
    policy = ExposurePolicy()
    if meter_whole_frame:
        policy = ExposurePolicy(painting_margin_mm=None)
    elif meter_margin_mm is not None:
        policy = ExposurePolicy(painting_margin_mm=meter_margin_mm)
    tiles = None if tiles_x is None or tiles_y is None else (tiles_x, tiles_y)
    req = SimulationRequest(
        out=out,
        preset=preset,
        painting=cast(PaintingKind, painting),
        size_mm=size_mm,
        tiles=tiles,
        overlap=overlap,
        rotations=_parse_rotations(rotations),
        patterns=cast(Literal["paper", "multi"], patterns),
        polarizer_angles=_parse_floats(polarizer_angles, "--polarizer-angles"),
        seed=seed,
        workers=workers,
        charuco_poses=charuco_poses,
        exposure=cast(Literal["fixed", "metered"], exposure),
        exposure_policy=policy,
    )
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    try:
        with Progress(*columns, console=console, transient=True) as bar:
            task = bar.add_task("SIMULATED scan", total=None)

            def on_progress(step: str, done: int, total: int) -> None:
                bar.update(task, description=step, completed=done, total=total)

            summary = simulate_scan(req, progress=on_progress)
    except (ArchiveError, VirtualRigError, PaintingError) as exc:
        raise _fail(console, str(exc)) from None
    out_console = Console()
    margin = policy.painting_margin_mm
    metering = (
        ""
        if exposure == "fixed"
        else ", on the whole frame"
        if margin is None
        else f", on the painting less {margin:g} mm"
    )
    w, h = summary.painting_size_mm
    out_console.print(
        f"SIMULATED {painting} painting {w:.1f} x {h:.1f} mm, "
        f"truth at {summary.pixel_mm * 1000:g} µm, "
        f"preset {preset}",
        highlight=False,
    )
    for s in summary.scans:
        out_console.print(
            f"  rotation {s.rotation_deg:3d}°: {s.grid[0]} x {s.grid[1]} tiles, {s.frames} frames, "
            f"{s.bytes / 1e6:.1f} MB -> {s.archive}",
            highlight=False,
        )
        out_console.print(
            f"      capture {s.capture_s / 60:.1f} min (SIMULATED clock), exposures "
            f"{s.exposure_s:.1f} s, {s.bracketed_tiles} tile(s) bracketed "
            f"({exposure} exposure{metering})",
            highlight=False,
        )
        out_console.print(f"      ground truth -> {s.truth}", highlight=False)
        if s.contact_sheet is not None:
            out_console.print(f"      contact sheet -> {s.contact_sheet}", highlight=False)


def check_command(
    archive: Annotated[Path, typer.Argument(help="Scan archive folder (holds manifest.json).")],
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object per problem.")] = False,
) -> None:
    """Validate a scan archive: exit 0 if clean, 1 if problems were found, 2 if not an archive."""
    from processing.archive.errors import NotAnArchiveError
    from processing.archive.validate import check_archive, is_clean

    console = Console()
    try:
        problems = check_archive(archive)
    except NotAnArchiveError as exc:
        raise _fail(Console(stderr=True), str(exc)) from None
    for p in problems:
        if as_json:
            print(
                json.dumps(
                    {"severity": p.severity, "code": p.code, "where": p.where, "message": p.message}
                )
            )
        else:
            colour = "red" if p.severity == "error" else "yellow"
            console.print(
                f"[{colour}]{p.severity}[/]: {p.where}: {p.message} [dim]\\[{p.code}][/]",
                highlight=False,
            )
    n_err = sum(p.severity == "error" for p in problems)
    if not as_json:
        verdict = "clean" if n_err == 0 else f"{n_err} error(s)"
        n_warn = len(problems) - n_err
        console.print(
            f"{archive}: {verdict}" + (f", {n_warn} warning(s)" if n_warn else ""), highlight=False
        )
    if not is_clean(problems):
        raise typer.Exit(EXIT_PROBLEMS)


def register(app: typer.Typer) -> None:
    """Add this area's commands to ``app``."""
    app.command("simulate")(simulate_command)
    app.command("check")(check_command)
