"""``paintscan emulate`` and ``paintscan device check``: emulated controllers and the
conformance suite for users.

Commands of this area, added to the root ``paintscan`` app by ``register``.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import threading
from pathlib import Path
from typing import Annotated

import serial
import typer
from rich.console import Console
from rich.table import Table

from edge.conformance.dut import CheckFailedError, DeviceUnderTest
from edge.conformance.fuzz import run_fuzz
from edge.conformance.link import LinkError, RawLink
from edge.conformance.suite import CheckResult, run_checks
from edge.emulator.control import ControlClient, EmulatorError, RigControl
from edge.emulator.twin import TwinOptions, run_twin

console = Console()
err_console = Console(stderr=True)


def _user_error(message: str) -> typer.Exit:
    err_console.print(f"[bold red]error:[/] {message}")
    return typer.Exit(code=2)


def _emulate_twin(opts: TwinOptions) -> None:
    def ready(port: str, control: Path) -> None:
        console.print(
            "[bold yellow]SIMULATED[/] paintscan controller (Python twin, speed "
            f"{opts.speed:g}×)\n  serial pty:     {port}\n  control socket: {control}\n"
            f"  state file:     {opts.state}\nCtrl-C to stop."
        )

    async def main() -> None:
        task = asyncio.current_task()
        assert task is not None
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)
        with contextlib.suppress(asyncio.CancelledError):
            await run_twin(opts, on_ready=ready)

    asyncio.run(main())


def _emulate_firmware(opts: TwinOptions) -> None:
    from edge.emulator.simavr_device import SimavrDevice

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with SimavrDevice(
        speed=opts.speed,
        start_x_um=opts.start_x_um,
        start_y_um=opts.start_y_um,
        start_pol_deg=opts.start_pol_deg,
    ) as dev:
        links = []
        for link, real in ((opts.pty, dev.port), (opts.control, str(dev.control_path))):
            with contextlib.suppress(FileNotFoundError):
                link.unlink()
            link.symlink_to(real)
            links.append(link)
        console.print(
            "[bold yellow]SIMULATED[/] paintscan controller (real firmware ELF under simavr, "
            f"speed {opts.speed:g}×)\n  serial pty:     {opts.pty}\n"
            f"  control socket: {opts.control}\nCtrl-C to stop."
        )
        try:
            while not stop.wait(0.2):
                pass
        finally:
            for link in links:
                with contextlib.suppress(FileNotFoundError):
                    link.unlink()


def _results_table(title: str, results: list[CheckResult]) -> Table:
    table = Table(title=title)
    table.add_column("check")
    table.add_column("result")
    table.add_column("s", justify="right")
    table.add_column("what it checks / why it failed")
    style = {"pass": "[green]pass[/]", "fail": "[bold red]FAIL[/]", "skip": "[yellow]skip[/]"}
    for r in results:
        table.add_row(r.name, style[r.outcome], f"{r.seconds:.1f}", r.detail or r.summary)
    return table


async def _check(
    port: str, control: Path | None, speed: float, fuzz: int
) -> tuple[list[CheckResult], str]:
    rig = None
    if control is not None:
        client = ControlClient(control, timeout=5.0)
        client.connect()
        rig = RigControl(client)
    link = RawLink(port)
    await link.open()
    try:
        dut = DeviceUnderTest(link, rig, speed, port)
        results = await run_checks(
            dut, on_result=lambda r: console.print(f"  {r.name}: {r.outcome}")
        )
        fuzz_note = ""
        if fuzz:
            try:
                report = await run_fuzz(dut, lines=fuzz, seed=1)
            except CheckFailedError as exc:
                results.append(CheckResult("fuzz", "fuzz lines", "fail", str(exc), 0.0))
            else:
                fuzz_note = (
                    f"fuzz: {report.lines} lines, {report.replies} replies, "
                    f"{report.verdict_checked} verdicts checked, device sane afterwards"
                )
        return results, fuzz_note
    finally:
        await link.close()


def register(app: typer.Typer) -> None:
    """Add this area's commands to ``app``."""
    device_app = typer.Typer(no_args_is_help=True, help="Talk to a rig controller board.")
    app.add_typer(device_app, name="device")

    @app.command()
    def emulate(
        firmware: Annotated[
            bool, typer.Option("--firmware", help="Run the real firmware ELF under simavr.")
        ] = False,
        pty: Annotated[Path, typer.Option(help="Where to link the serial pty.")] = Path(
            "paintscan-emulated.pty"
        ),
        control: Annotated[Path, typer.Option(help="Control socket path.")] = Path(
            "paintscan-emulated.ctl"
        ),
        speed: Annotated[float, typer.Option(help="Simulated time per real time.")] = 1.0,
        state: Annotated[Path | None, typer.Option(help="Twin state file (boot counter).")] = None,
        start_x_um: Annotated[float, typer.Option(help="Carriage start X, µm.")] = 200_000.0,
        start_y_um: Annotated[float, typer.Option(help="Carriage start Y, µm.")] = 200_000.0,
        start_pol_deg: Annotated[float, typer.Option(help="Polarizer start, °.")] = 137.0,
    ) -> None:
        """Run an emulated (SIMULATED) controller on a pty until Ctrl-C."""
        if speed <= 0:
            raise _user_error(f"--speed must be > 0, got {speed}")
        for path, what in ((pty, "--pty"), (control, "--control")):
            if not path.parent.is_dir():
                raise _user_error(f"{what} {path}: folder {path.parent} does not exist")
        opts = TwinOptions(
            pty=pty.absolute(),
            control=control.absolute(),
            state=(state or pty.with_suffix(".state.json")).absolute(),
            speed=speed,
            start_x_um=start_x_um,
            start_y_um=start_y_um,
            start_pol_deg=start_pol_deg,
        )
        try:
            if firmware:
                _emulate_firmware(opts)
            else:
                _emulate_twin(opts)
        except (EmulatorError, OSError) as exc:
            raise _user_error(str(exc)) from exc

    @device_app.command("check")
    def check(
        port: Annotated[str, typer.Argument(help="Serial port of the controller.")],
        control: Annotated[
            Path | None,
            typer.Option(help="Control socket of an emulated device, for the rig checks."),
        ] = None,
        speed: Annotated[
            float, typer.Option(help="The emulated device's speed factor (1 for a board).")
        ] = 1.0,
        fuzz: Annotated[int, typer.Option(help="Also send this many fuzz lines.")] = 0,
    ) -> None:
        """Run the conformance suite against PORT; exit code 1 if a check fails."""
        if speed <= 0:
            raise _user_error(f"--speed must be > 0, got {speed}")
        console.print(f"conformance suite on {port}" + (" (with rig checks)" if control else ""))
        try:
            results, fuzz_note = asyncio.run(_check(port, control, speed, fuzz))
        except serial.SerialException as exc:
            raise _user_error(f"cannot open serial port {port}: {exc}") from exc
        except EmulatorError as exc:
            raise _user_error(f"control socket {control}: {exc}") from exc
        except LinkError as exc:
            raise _user_error(f"device on {port} stopped answering: {exc}") from exc
        console.print(_results_table(f"paintscan conformance: {port}", results))
        if fuzz_note:
            console.print(fuzz_note)
        failed = [r for r in results if r.outcome == "fail"]
        passed = sum(r.outcome == "pass" for r in results)
        skipped = sum(r.outcome == "skip" for r in results)
        console.print(f"{passed} passed, {len(failed)} failed, {skipped} skipped")
        if failed:
            raise typer.Exit(code=1)
