"""The real firmware under simavr: launcher and control client of ``paintscan-sim``.

``SimavrDevice`` starts the C harness of ``firmware/sim/`` (the firmware ELF on
a simulated ATmega2560 at 16 MHz, UART0 on a pty, the rig's pins modelled) as a
child process with its own pty link and control socket in a private folder,
waits for its ``READY`` line, and offers the typed control requests of
``docs/emulator-control.md`` (inherited from ``RigControl``) plus the
harness-only step-pulse timing requests used by ``bench/step_rate.py``.
Everything the harness reports about the rig is *simulated*.

Example
-------
>>> with SimavrDevice() as dev:  # doctest: +SKIP
...     print(dev.port)  # open this with pyserial at 250000 baud
...     dev.press_estop()
"""

from __future__ import annotations

import contextlib
import os
import selectors
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from edge.emulator.control import (
    ControlClient,
    EmulatorError,
    EmulatorKind,
    RigControl,
)

#: Repository root (this file is edge/emulator/simavr_device.py).
REPO_ROOT = Path(__file__).resolve().parents[2]
HARNESS_BUILD = "make -C firmware/sim"
FIRMWARE_BUILD = "make -C firmware"


class SimavrError(EmulatorError):
    """Base class of the simavr harness's errors."""


class SimavrNotBuiltError(SimavrError):
    """The harness binary or the firmware ELF is missing."""


class SimavrStartError(SimavrError):
    """The harness did not come up (bad ELF, or it exited before READY)."""


def default_harness() -> Path:
    """Path of the harness binary in this repository's build folder."""
    return REPO_ROOT / "firmware" / "sim" / "build" / "paintscan-sim"


def default_elf() -> Path:
    """Path of the firmware ELF in this repository's build folder."""
    return REPO_ROOT / "firmware" / "build" / "paintscan.elf"


def harness_testprog_elf() -> Path:
    """Path of the harness's own AVR test program (built with the harness)."""
    return REPO_ROOT / "firmware" / "sim" / "build" / "testprog.elf"


@dataclass(frozen=True)
class StepStats:
    """Timing of one axis's step pulses since the last clear, in simulated µs.

    ``n`` counts rising edges; the interval figures are over consecutive rising
    edges (None with fewer than two); ``min_high_us``/``min_low_us`` are the
    shortest pulse and gap, ``min_setup_us`` the shortest time from a direction
    change to the next rising edge.
    """

    n: int
    min_us: float | None
    mean_us: float | None
    max_us: float | None
    jitter_us: float | None
    min_high_us: float | None
    min_low_us: float | None
    min_setup_us: float | None


@dataclass(frozen=True)
class StepLog:
    """Rising edges of one axis's step pin not yet read, as cycle intervals.

    ``first_cycle`` is the simulated CPU cycle of the first edge (None if there
    was none), ``intervals`` the cycles between consecutive edges, ``hz`` the
    CPU clock and ``lost`` the edges that overflowed the harness's ring buffer.
    """

    axis: str
    hz: int
    lost: int
    first_cycle: int | None
    intervals: tuple[int, ...]

    @property
    def edges(self) -> int:
        """Number of rising edges in this log."""
        return 0 if self.first_cycle is None else len(self.intervals) + 1

    def intervals_us(self) -> tuple[float, ...]:
        """The intervals in simulated µs."""
        return tuple(c * 1e6 / self.hz for c in self.intervals)


def _opt_float(v: Any) -> float | None:
    return None if v is None else float(v)


class SimavrDevice(RigControl):
    """The firmware ELF running in ``paintscan-sim``, as a context manager.

    Satisfies ``edge.emulator.control.EmulatedRig``.

    Parameters
    ----------
    elf
        Firmware ELF; ``firmware/build/paintscan.elf`` of this repository when None.
    harness
        The ``paintscan-sim`` binary; ``firmware/sim/build/paintscan-sim`` when None.
    speed
        Simulated time per wall-clock time; 1 paces to real time (honest
        heartbeat and exposure timing), 0 runs as fast as the host allows.
    workdir
        Folder for the pty link, control socket and harness log; a fresh
        temporary folder (removed on close) when None.
    start_x_um, start_y_um, start_pol_deg
        Where the modelled carriage and polarizer start.
    startup_timeout
        Seconds to wait for the harness's READY line.
    """

    def __init__(
        self,
        *,
        elf: str | Path | None = None,
        harness: str | Path | None = None,
        speed: float = 1.0,
        workdir: str | Path | None = None,
        start_x_um: float = 200_000,
        start_y_um: float = 200_000,
        start_pol_deg: float = 137.0,
        startup_timeout: float = 15.0,
    ) -> None:
        if speed < 0:
            raise ValueError(f"speed must be >= 0, got {speed}")
        self.elf = Path(elf) if elf is not None else default_elf()
        self.harness = Path(harness) if harness is not None else default_harness()
        self.speed = speed
        self.start_x_um = start_x_um
        self.start_y_um = start_y_um
        self.start_pol_deg = start_pol_deg
        self.startup_timeout = startup_timeout
        self._workdir = Path(workdir) if workdir is not None else None
        self._own_workdir = False
        self._proc: subprocess.Popen[bytes] | None = None
        self._log: Any = None

    # ------------------------------------------------------------ paths

    @property
    def kind(self) -> EmulatorKind:
        """Always ``"simavr"``."""
        return "simavr"

    @property
    def dir(self) -> Path:
        """Working folder of this instance (exists once started)."""
        if self._workdir is None:
            raise SimavrError("SimavrDevice is not started: use it as a context manager")
        return self._workdir

    @property
    def port(self) -> str:
        """Path of the pty link (open it at 250000 baud)."""
        return str(self.dir / "simavr.pty")

    @property
    def control_path(self) -> Path:
        """Path of the control socket."""
        return self.dir / "simavr.ctl"

    @property
    def log_path(self) -> Path:
        """The harness's stderr (simavr's messages, crash reports)."""
        return self.dir / "simavr.log"

    # ------------------------------------------------------------ lifecycle

    def _check_built(self) -> None:
        if not self.harness.is_file() or not os.access(self.harness, os.X_OK):
            raise SimavrNotBuiltError(
                f"simavr harness not found at {self.harness}; build it with `{HARNESS_BUILD}`"
            )
        if not self.elf.is_file():
            raise SimavrNotBuiltError(
                f"firmware ELF not found at {self.elf}; build it with `{FIRMWARE_BUILD}`"
            )

    def start(self) -> SimavrDevice:
        """Start the harness and connect the control channel; returns self."""
        if self._proc is not None:
            raise SimavrError("SimavrDevice already started")
        self._check_built()
        if self._workdir is None:
            self._workdir = Path(tempfile.mkdtemp(prefix="paintscan-sim-"))
            self._own_workdir = True
        self._workdir.mkdir(parents=True, exist_ok=True)
        args = [
            str(self.harness), "--elf", str(self.elf), "--pty", self.port,
            "--control", str(self.control_path), "--speed", repr(float(self.speed)),
            "--start-x-um", repr(float(self.start_x_um)),
            "--start-y-um", repr(float(self.start_y_um)),
            "--start-pol-deg", repr(float(self.start_pol_deg)),
            "--exit-with-parent",
        ]  # fmt: skip
        self._log = self.log_path.open("wb")
        self._proc = subprocess.Popen(
            args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._log
        )
        try:
            self._wait_ready()
            self.client = ControlClient(self.control_path, timeout=10.0)
            self.client.connect()
        except BaseException:
            self.close()
            raise
        return self

    def _wait_ready(self) -> None:
        proc = self._proc
        assert proc is not None and proc.stdout is not None
        deadline = time.monotonic() + self.startup_timeout
        buf = b""
        with selectors.DefaultSelector() as sel:
            sel.register(proc.stdout, selectors.EVENT_READ)
            while b"\n" not in buf:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise SimavrStartError(
                        f"simavr harness gave no READY line within {self.startup_timeout} s"
                        f" ({self._log_tail()})"
                    )
                if not sel.select(timeout=left):
                    continue
                chunk = os.read(proc.stdout.fileno(), 4096)
                if not chunk:
                    code = proc.wait(timeout=5)
                    raise SimavrStartError(
                        f"simavr harness exited with code {code} before READY"
                        f" (elf {self.elf}): {self._log_tail()}"
                    )
                buf += chunk
        line = buf.split(b"\n", 1)[0].decode(errors="replace")
        if not line.startswith("READY "):
            raise SimavrStartError(f"simavr harness printed {line!r} instead of READY")
        # The harness writes nothing more to stdout after READY.
        proc.stdout.close()

    def _log_tail(self, n: int = 5) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return "no log"
        return " | ".join(lines[-n:]) if lines else "empty log"

    def close(self) -> None:
        """Stop the harness (``quit``, then SIGTERM, then SIGKILL) and clean up."""
        proc, self._proc = self._proc, None
        client = getattr(self, "client", None)
        if proc is not None:
            if client is not None and proc.poll() is None:
                with contextlib.suppress(EmulatorError, OSError):
                    client.timeout = 2.0
                    client.request("quit")
            if client is not None:
                client.close()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.terminate()
                try:
                    proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        if self._log is not None:
            self._log.close()
            self._log = None
        if self._own_workdir and self._workdir is not None:
            shutil.rmtree(self._workdir, ignore_errors=True)
            self._workdir = None
            self._own_workdir = False

    def __enter__(self) -> SimavrDevice:
        return self.start()

    def __exit__(self, *exc: object) -> Literal[False]:
        self.close()
        return False

    @property
    def returncode(self) -> int | None:
        """Exit code of the harness, None while it runs (or before start)."""
        return None if self._proc is None else self._proc.poll()

    def wait(self, timeout: float | None = None) -> int:
        """Block until the harness exits (for ``paintscan emulate --firmware``)."""
        if self._proc is None:
            raise SimavrError("SimavrDevice is not started")
        return self._proc.wait(timeout=timeout)

    # ------------------------------------------------------------ requests

    def press_estop(self) -> None:
        """Press the simulated e-stop (its input goes HIGH)."""
        self.estop(True)

    def release_estop(self) -> None:
        """Release the simulated e-stop."""
        self.estop(False)

    def now_us(self) -> int:
        """Simulated µs since the board's last boot (the firmware's ``t=`` clock)."""
        return self.time_us()

    def emu_us(self) -> int:
        """Simulated µs since the harness started (the clock of ``lights()``)."""
        return int(self.client.request("time")["emu_us"])

    def sim_rate(self) -> float:
        """Simulated seconds per wall-clock second lately (below ``speed`` on a slow host)."""
        return float(self.client.request("time")["rate"])

    def set_distances(self, d1_um: float, d2_um: float) -> None:
        """Set what the two simulated distance meters see (200000–600000 µm span 0–5 V)."""
        self.client.request("distance", d1_um=d1_um, d2_um=d2_um)

    def force_limit(self, axis: Literal["X", "Y"], closed: bool | None) -> None:
        """Force a min limit switch closed/open; None returns it to the carriage model."""
        self.limit(axis, closed)

    def step_stats(self, *, clear: bool = False) -> dict[str, StepStats]:
        """Step-pulse timing per axis (``x``, ``y``, ``pol``) since the last clear."""
        r = self.client.request("step_stats", clear=clear)
        return {
            name: StepStats(
                n=int(r[name]["n"]),
                **{
                    k: _opt_float(r[name][k])
                    for k in (
                        "min_us",
                        "mean_us",
                        "max_us",
                        "jitter_us",
                        "min_high_us",
                        "min_low_us",
                        "min_setup_us",
                    )
                },
            )
            for name in ("x", "y", "pol")
        }

    def step_log(self, axis: str, *, clear: bool = True) -> StepLog:
        """Rising-edge intervals of axis ``X``, ``Y`` or ``POL`` not yet read; marks them read."""
        r = self.client.request("step_log", axis=axis, clear=clear)
        return StepLog(
            axis=str(r["axis"]),
            hz=int(r["hz"]),
            lost=int(r["lost"]),
            first_cycle=None if r["first_cycle"] is None else int(r["first_cycle"]),
            intervals=tuple(int(c) for c in r["intervals"]),
        )
