"""``paintscan demo``: the whole job on embedded defaults, with everything simulated.

Stages, each run as its own ``paintscan`` command so that a failure names
its stage and the others' outputs stay usable:

1. capture: the edge service scans a synthetic painting (built from a real
   photograph) with the Python twin of the controller and simulated cameras;
   the archive is validated;
   before the first tile the simulated rig records a calibration session
   (ChArUco, Spectralon, ColorChecker SG);
2. calibrate, process and stitch that archive;
3. export: the print package, a moving-light preview and the HTML report.

It publishes to MQTT when a broker answers on localhost:1883, and says so
when none does.
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

DEMO_SCAN_CONFIG = """\
# paintscan demo: a SIMULATED scan (Python twin of the controller, virtual-rig cameras).
overlap = 0.3

[rig]
preset = "sixteenth"
frame_width_mm = 1300
frame_height_mm = 1300
tile_width_mm = 180
tile_height_mm = 100

[device.emulator]
speed = 20

[cameras]
kind = "simulated"
timeout_s = 30

[projector]
kind = "simulated"

[painting]
name = "Demo (synthetic painting from scikit-image's astronaut photograph)"
width_mm = 300
height_mm = 160
origin_x_mm = 100
origin_y_mm = 100

[simulation]
painting = "astronaut"
seed = 1
calibration_frames = true          # a SIMULATED calibration session before the first tile

[capture]
patterns = "paper"
polarizer_deg = [0.0, 90.0]
fringe_s = 0.04
color_s = 0.04
gloss_s = 0.1

[light]
led_lux = 2000
projector_lux = 1000

[output]
folder = "archive"
{mqtt}"""

MQTT_TABLE = """
[mqtt]
host = "127.0.0.1"
port = 1883
site = "demo"
rig = "demo-rig"
"""


@dataclass
class StageLog:
    """What each stage did: name, seconds, exit code, where its output went."""

    rows: list[tuple[str, float, int, str]] = field(default_factory=list)

    def ok(self) -> bool:
        return all(code == 0 for _, _, code, _ in self.rows)


def broker_available(host: str = "127.0.0.1", port: int = 1883) -> bool:
    """Whether an MQTT broker accepts TCP connections at ``host:port``."""
    try:
        with socket.create_connection((host, port), timeout=0.5):
            return True
    except OSError:
        return False


def _paintscan() -> list[str]:
    exe = Path(sys.executable).with_name("paintscan")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "edge.cli"]


def _run(console: Console, log: StageLog, name: str, args: list[str], output: str) -> int:
    console.rule(f"[bold]{name}")
    console.print("$ paintscan " + " ".join(args))
    start = time.perf_counter()
    code = subprocess.call([*_paintscan(), *args])
    seconds = time.perf_counter() - start
    log.rows.append((name, seconds, code, output))
    if code != 0:
        console.print(f"[red]{name} failed with exit code {code}[/red]")
    return code


def demo_command(
    out: Annotated[Path, typer.Option(help="Folder for everything the demo writes.")] = Path(
        "out/demo"
    ),
    keep: Annotated[bool, typer.Option(help="Keep an existing demo folder's contents.")] = False,
) -> None:
    """Run the whole job on embedded defaults: emulated scan, processing, stitching, export."""
    console = Console(soft_wrap=True)
    started = time.perf_counter()
    if out.exists() and not keep:
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    log = StageLog()
    mqtt = broker_available()
    if mqtt:
        console.print(
            "MQTT: a broker answers on 127.0.0.1:1883; the scan publishes its status there"
        )
    else:
        console.print("MQTT: no broker on 127.0.0.1:1883, so the scan publishes nothing")
    config = out / "scan.toml"
    config.write_text(DEMO_SCAN_CONFIG.format(mqtt=MQTT_TABLE if mqtt else ""), encoding="utf-8")
    archive = out / "archive"
    _run(console, log, "plan", ["plan", str(config)], str(out))
    if (
        _run(console, log, "scan (twin + simulated cameras)", ["scan", str(config)], str(archive))
        == 0
    ):
        _run(console, log, "check", ["check", str(archive)], str(archive))

    if log.ok():
        cal = archive.parent / f"{archive.name}.calibration" / "calibration.json"
        stitched = out / "stitched"
        package = out / "print"
        report = out / "report"
        stages: list[tuple[str, list[str], Path]] = [
            ("calibrate", ["calibrate", str(archive)], cal),
            ("process", ["process", str(archive), "--calibration", str(cal)], archive),
            ("stitch", ["stitch", str(archive), "--out", str(stitched)], stitched),
            ("export", ["export", str(stitched), "--out", str(package), "--slices"], package),
            (
                "report",
                [
                    "report",
                    str(stitched),
                    "--package",
                    str(package),
                    "--archive",
                    str(archive),
                    "--out",
                    str(report),
                ],
                report / "report.html",
            ),
        ]
        for stage, args, target in stages:
            if _run(console, log, stage, args, str(target)) != 0:
                break

    console.rule("[bold]demo summary")
    for name, seconds, code, output in log.rows:
        status = "ok" if code == 0 else f"FAILED ({code})"
        console.print(f"{name:48s} {seconds:7.1f} s  {status:12s} {output}")
    total = time.perf_counter() - started
    console.print(f"total {total:.1f} s; everything is under {out.resolve()}")
    if not log.ok():
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    """Add ``demo`` to the root app."""
    app.command("demo")(demo_command)
