"""Running the Python twin: in this process (``run_twin``) or as a child (``TwinDevice``).

``run_twin`` wires the pty (``SerialLink``), the rig model, the firmware model
and the control server on one asyncio event loop and runs until ``quit`` or
cancellation. ``TwinDevice`` starts it in a child process (as
``paintscan emulate`` would), waits for the control socket, and offers the
``EmulatedRig`` interface, so tests treat the twin and simavr alike.
Everything it runs is simulated.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from edge.emulator.control import ControlClient, EmulatorError, EmulatorKind, RigControl
from edge.emulator.control_server import serve_control
from edge.emulator.rig_model import RigModel
from edge.emulator.serial_link import SerialLink
from edge.emulator.sim_clock import SimClock
from edge.emulator.twin_firmware import TwinFirmware
from edge.emulator.twin_state import FW_VERSION, next_boot


@dataclass(frozen=True)
class TwinOptions:
    """Command-line options of the twin (``paintscan emulate``)."""

    pty: Path
    control: Path
    state: Path
    speed: float = 1.0
    start_x_um: float = 200_000.0
    start_y_um: float = 200_000.0
    start_pol_deg: float = 137.0


class TwinTarget:
    """The running twin as the control server sees it."""

    def __init__(self, fw: TwinFirmware, link: SerialLink, opts: TwinOptions, stop: asyncio.Event):
        self.fw, self.link, self.opts, self._stop = fw, link, opts, stop

    def hello(self) -> dict[str, Any]:
        """Identify the emulator."""
        return {"kind": "twin", "pty": self.link.port, "version": FW_VERSION}

    def time_us(self) -> int:
        """Simulated µs since the last boot."""
        return self.fw.clock.boot_us(self.fw.clock.now())

    def emu_us(self) -> int:
        """Simulated µs since the emulator started (the clock of ``lights``)."""
        return self.fw.clock.emu_us(self.fw.clock.now())

    def estop(self, on: bool) -> None:
        """Press or release the e-stop."""
        self.fw.press_estop(on)

    async def reset(self) -> None:
        """Hard-reset the board (and end a hang: the board restarts)."""
        self.link.set_faults(hang=False)
        await self.fw.reset(next_boot(self.opts.state, "EXT"))

    def steps(self) -> dict[str, Any]:
        """Step pulse counters."""
        t = self.fw.clock.now()
        out: dict[str, Any] = {}
        for name in ("x", "y", "pol"):
            pos, neg = self.fw.rig.axis(name).pulses_at(t)
            out[name] = {"pos": pos, "neg": neg}
        return out

    def carriage(self) -> dict[str, Any]:
        """Modelled mechanical position."""
        x, y, pol = self.fw.rig.carriage_um(self.fw.clock.now())
        return {"x_um": x, "y_um": y, "pol_deg": pol}

    def lights(self) -> dict[str, Any]:
        """Every light on-interval since start."""
        recs = [
            {"src": r.src, "level": r.level, "on_us": r.on_us, "off_us": r.off_us}
            for r in self.fw.rig.lights.records
        ]
        return {"now_us": self.fw.clock.emu_us(self.fw.clock.now()), "intervals": recs}

    def distance(self, d1_um: int, d2_um: int) -> None:
        """Set the distance meters."""
        self.fw.rig.distance_um = (d1_um, d2_um)

    def limit(self, axis: str, closed: bool | None) -> None:
        """Force a limit switch."""
        self.fw.set_limit("X" if axis == "X" else "Y", closed)

    def fault(self, changes: dict[str, Any]) -> None:
        """Change byte-level faults."""
        self.link.set_faults(**changes)

    def quit(self) -> None:
        """Stop the emulator."""
        self._stop.set()


async def run_twin(
    opts: TwinOptions, *, on_ready: Callable[[str, Path], None] | None = None
) -> None:
    """Run the twin until ``quit`` or cancellation (Ctrl-C/SIGTERM in the CLI)."""
    sys.setswitchinterval(0.0005)  # the I/O threads must get the GIL promptly
    loop = asyncio.get_running_loop()
    clock = SimClock(opts.speed)
    rig = RigModel.at(x_um=opts.start_x_um, y_um=opts.start_y_um, pol_deg=opts.start_pol_deg)
    fw_ref: list[TwinFirmware] = []

    def receive(data: bytes, overrun: bool) -> None:
        fw_ref[0].on_receive(data, overrun)

    link = SerialLink(loop, receive, speed=opts.speed, link_path=opts.pty)

    def send(line: bytes) -> None:
        if not link.faults.hang:  # a hung board answers nothing
            link.send(line)

    fw = TwinFirmware(rig=rig, clock=clock, send=send)
    fw_ref.append(fw)
    stop = asyncio.Event()
    target = TwinTarget(fw, link, opts, stop)
    link.start()
    # Boot before the control socket opens: a controller that connects sees the new boot.
    fw.boot(next_boot(opts.state, "POR"))
    _, close_server = await serve_control(opts.control, target)
    if on_ready is not None:
        on_ready(link.port, opts.control)
    try:
        await stop.wait()
    finally:
        await fw.cancel_tasks()
        await close_server()
        link.close()


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m edge.emulator.twin`` (what ``TwinDevice`` starts)."""
    p = argparse.ArgumentParser(description="paintscan Python twin (SIMULATED controller)")
    p.add_argument("--pty", type=Path, required=True)
    p.add_argument("--control", type=Path, required=True)
    p.add_argument("--state", type=Path, required=True)
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--start-x-um", type=float, default=200_000.0)
    p.add_argument("--start-y-um", type=float, default=200_000.0)
    p.add_argument("--start-pol-deg", type=float, default=137.0)
    a = p.parse_args(argv)
    opts = TwinOptions(
        a.pty, a.control, a.state, a.speed, a.start_x_um, a.start_y_um, a.start_pol_deg
    )

    async def _main() -> None:
        task = asyncio.current_task()
        assert task is not None
        asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, task.cancel)
        with contextlib.suppress(asyncio.CancelledError):
            await run_twin(opts, on_ready=lambda port, ctl: print(port, ctl, flush=True))

    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(_main())


class TwinDevice(RigControl):
    """The twin in a child process, as a context manager satisfying ``EmulatedRig``.

    Parameters
    ----------
    speed
        Simulation speed (simulated time = real time × speed).
    workdir
        Directory for the pty link, control socket and state file; a fresh
        temporary directory when None.
    start_x_um, start_y_um, start_pol_deg
        Where the modelled carriage and polarizer start.
    """

    def __init__(
        self,
        *,
        speed: float = 1.0,
        workdir: Path | None = None,
        start_x_um: float = 200_000.0,
        start_y_um: float = 200_000.0,
        start_pol_deg: float = 137.0,
    ) -> None:
        self.speed = speed
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self._workdir = workdir
        self._start = {
            "start-x-um": start_x_um,
            "start-y-um": start_y_um,
            "start-pol-deg": start_pol_deg,
        }
        self._proc: subprocess.Popen[bytes] | None = None

    @property
    def kind(self) -> EmulatorKind:
        """Always ``"twin"``."""
        return "twin"

    @property
    def port(self) -> str:
        """Path of the pty link."""
        return str(self.dir / "twin.pty")

    @property
    def control_path(self) -> Path:
        """Path of the control socket."""
        return self.dir / "twin.ctl"

    @property
    def dir(self) -> Path:
        """Working directory of this twin."""
        assert self._workdir is not None, "enter the TwinDevice first"
        return self._workdir

    def __enter__(self) -> TwinDevice:
        if self._workdir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="paintscan-twin-")
            self._workdir = Path(self._tmp.name)
        args = [
            sys.executable, "-m", "edge.emulator.twin",
            "--pty", self.port, "--control", str(self.control_path),
            "--state", str(self.dir / "twin-state.json"), "--speed", str(self.speed),
        ]  # fmt: skip
        for key, value in self._start.items():
            args += [f"--{key}", str(value)]
        self._proc = subprocess.Popen(args, stdout=subprocess.DEVNULL)
        self.client = ControlClient(self.control_path, timeout=20.0)
        try:
            self.client.connect()
        except EmulatorError:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        if self._proc is not None:
            with contextlib.suppress(EmulatorError):
                self.quit()
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            self._proc = None
        if hasattr(self, "client"):
            self.client.close()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
            self._workdir = None
        return False


__all__ = ["TwinDevice", "TwinOptions", "main", "run_twin"]

if __name__ == "__main__":
    main()
