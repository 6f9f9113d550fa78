"""The ``paintscan`` command: one typer app that gathers each area's commands.

Each area owns a module with a ``register(app)`` function that adds its
commands, so no file here knows another area's options.
"""

from __future__ import annotations

import typer

from edge import cli_device, cli_monitor, cli_scan, demo
from processing import cli as processing_cli
from processing import cli_calibrate, cli_export, cli_process, cli_rotation, cli_stitch

app = typer.Typer(
    no_args_is_help=True,
    add_completion=False,
    help="paintscan: scan a painting's color, relief and gloss, and make printer-ready files.",
)


@app.callback()
def root() -> None:
    """paintscan: scan a painting's color, relief and gloss, and make printer-ready files."""


cli_device.register(app)
cli_scan.register(app)
cli_monitor.register(app)
processing_cli.register(app)
cli_calibrate.register(app)
cli_process.register(app)
cli_stitch.register(app)
cli_rotation.register(app)
cli_export.register(app)
demo.register(app)


def main() -> None:
    """Console-script entry point."""
    app()
