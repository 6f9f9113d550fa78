"""``paintscan scan CONFIG [--resume]`` and ``paintscan plan CONFIG``.

Commands of this area, added to the root ``paintscan`` app by ``register``.
Exit codes of ``scan``: 0 finished, 2 user error (config, folder, disk),
3 paused (a fault a person must see to; ``--resume`` continues), 4 aborted.
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console

if TYPE_CHECKING:  # the plan pulls in the virtual rig (OpenCV): import it only when used
    from edge.plan.scan_plan import ScanPlan
    from edge.plan.tile_program import Step

EXIT_USER = 2
EXIT_PAUSED = 3
EXIT_ABORTED = 4

err_console = Console(stderr=True)


def _fail(message: str) -> typer.Exit:
    err_console.print(f"[bold red]error:[/] {message}", highlight=False)
    return typer.Exit(EXIT_USER)


def _load(config: Path) -> ScanPlan:
    from edge.config import ConfigError, load_scan_config
    from edge.plan.scan_plan import PlanError, make_plan

    try:
        cfg = load_scan_config(config)
        return make_plan(cfg)
    except (ConfigError, PlanError) as exc:
        raise _fail(f"{config}: {exc}" if isinstance(exc, PlanError) else str(exc)) from None


def print_plan(plan: ScanPlan, console: Console) -> None:
    """The plan for people: grid, order, steps of one tile, estimates."""
    g, est, cfg = plan.grid, plan.estimate, plan.config
    sim = " [yellow](SIMULATED parts)[/]" if cfg.simulated else ""
    console.print(
        f"[bold]{cfg.painting.name}[/]{sim}: {cfg.painting.width_mm:g} x "
        f"{cfg.painting.height_mm:g} mm at ({cfg.painting.origin_x_mm:g}, "
        f"{cfg.painting.origin_y_mm:g}) mm"
    )
    ox = 1 - g.step_x_mm / g.tile_width_mm if g.cols > 1 else 0.0
    oy = 1 - g.step_y_mm / g.tile_height_mm if g.rows > 1 else 0.0
    console.print(
        f"grid: {g.cols} x {g.rows} = {len(g.tiles)} tiles of {g.tile_width_mm:g} x "
        f"{g.tile_height_mm:g} mm, overlap {ox:.0%} x / {oy:.0%} y (asked {cfg.overlap:.0%}), "
        "serpentine"
    )
    console.print("order: " + " ".join(t.tile_id for t in g.tiles), highlight=False)
    steps = plan.steps(g.tiles[0])
    console.print(
        f"per tile: up to {len(plan.routine)} frames in {len(steps)} steps "
        f"({sum(type(s).__name__ == 'Expose' for s in steps)} stereo exposures, "
        f"1 gloss sequence); preset {plan.preset.name}"
    )
    console.print(f"steps: {describe_steps(steps)}", highlight=False)
    c = cfg.capture
    if c.metered:
        bracket = (
            f"bracket x{c.bracket_ratio:g} when more than {c.bracket_dark_fraction:.1%} of the "
            "view stays dark"
            if c.brackets
            else "no brackets (bracket_ratio 1)"
        )
        where = (
            f"the painting only, {c.meter_margin_mm:g} mm in from its edge"
            if c.meter_painting_only
            else "the whole frame"
        )
        console.print(
            f"fringe exposure: metered per tile from the colour frames ({where}): "
            f"p{c.percentile:g} at "
            f"{c.target_fraction:.0%} of full scale, {c.fringe_s * c.min_gain:g}-"
            f"{c.fringe_s * c.max_gain:g} s; {bracket}; colour retaken shorter when more than "
            f"{c.color_clip_fraction:.1%} of it is saturated",
            highlight=False,
        )
    else:
        console.print(f"fringe exposure: fixed, {c.fringe_s:g} s", highlight=False)
    console.print(f"estimate: {est.describe()}", highlight=False)


def describe_steps(steps: Sequence[Step]) -> str:
    """One tile's steps in a line: runs of alike exposures counted."""
    from edge.plan.tile_program import Expose, GlossSequence, Meter, Move, ProjectorPower

    words: list[str] = []
    last = ""
    count = 0

    def flush() -> None:
        if count:
            words.append(f"{count} x {last}" if count > 1 else last)

    for step in steps:
        if isinstance(step, Expose):
            f = step.frames[0]
            if f.kind == "color":
                what = f"colour {step.duration_ms} ms"
            elif step.exposure == "metered":
                what = "fringe at the metered base" + (
                    f" x {step.bracket:g} (bracket, if dark)" if step.bracket else ""
                )
            else:
                what = f"fringe {step.duration_ms} ms"
        elif isinstance(step, Move):
            what = "move"
        elif isinstance(step, ProjectorPower):
            what = f"projector {'on' if step.on else 'off'}"
        elif isinstance(step, GlossSequence):
            what = f"gloss sequence ({len(step.frames)} angles)"
        elif isinstance(step, Meter):
            what = "meter"
        if what == last:
            count += 1
            continue
        flush()
        last, count = what, 1
    flush()
    return ", ".join(words)


def register(app: typer.Typer) -> None:
    """Add this area's commands to ``app``."""

    @app.command("plan")
    def plan_command(
        config: Annotated[Path, typer.Argument(help="Scan config (TOML).")],
        png: Annotated[
            Path | None, typer.Option(help="Where to draw the layout (default: beside CONFIG).")
        ] = None,
    ) -> None:
        """Print the scan plan and draw its tile layout as a PNG, without moving anything."""
        from edge.plan.layout_png import draw_layout

        plan = _load(config)
        console = Console()
        print_plan(plan, console)
        out = png or config.with_suffix(".plan.png")
        try:
            draw_layout(plan, out)
        except OSError as exc:
            raise _fail(f"{out}: cannot write the layout: {exc.strerror}") from None
        console.print(f"layout -> {out}", highlight=False)

    @app.command("scan")
    def scan_command(
        config: Annotated[Path, typer.Argument(help="Scan config (TOML).")],
        resume: Annotated[
            bool, typer.Option("--resume", help="Continue the scan journaled in output.folder.")
        ] = False,
    ) -> None:
        """Scan the painting unattended (pause: Ctrl-Z or SIGUSR1, resume: SIGCONT or
        SIGUSR2, abort: Ctrl-C); exit 0 finished, 3 paused, 4 aborted."""
        from edge.journal import JournalError
        from edge.scan.errors import ScanError
        from edge.scan.session import run_scan

        plan = _load(config)
        console = Console(stderr=True)
        print_plan(plan, console)
        try:
            result = asyncio.run(run_scan(plan, resume=resume, console=console))
        except (ScanError, JournalError) as exc:
            raise _fail(str(exc)) from None
        colour = {"finished": "green", "paused": "yellow", "aborted": "red"}[result.outcome]
        console.print(
            f"[{colour}]{result.outcome}[/]: {result.done}/{result.total} tiles; {result.reason}",
            highlight=False,
        )
        if result.dose is not None:
            console.print(
                f"light dose: max {result.dose.max_lux_h:.4f} lux·h; LED "
                f"{result.dose.on_s['LED']:.1f} s, projector {result.dose.on_s['PROJ']:.1f} s on",
                highlight=False,
            )
        if result.outcome == "paused":
            raise typer.Exit(EXIT_PAUSED)
        if result.outcome == "aborted":
            raise typer.Exit(EXIT_ABORTED)
