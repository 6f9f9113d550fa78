"""The device under test of the conformance suite, and the helpers checks share.

A ``DeviceUnderTest`` is the serial link to the device plus, for an emulated
device, its ``EmulatedRig`` (control channel) to act on the rig and read its
truth. ``speed`` is the device's simulated-time factor (1 for a real board),
used to turn simulated durations into real waiting times.
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass

from edge.conformance.link import RawLink
from edge.emulator.control import ControlUnsupportedError, RigControl
from protocol.codec import REALTIME_STOP
from protocol.commands import CFG_KEYS
from protocol.messages import Reply


class CheckFailedError(AssertionError):
    """A conformance check found the device out of spec."""


class CheckSkippedError(Exception):
    """A check cannot run on this device (a real board has no control channel)."""


def expect(cond: bool, what: str) -> None:
    """Fail the running check with ``what`` unless ``cond``."""
    if not cond:
        raise CheckFailedError(what)


@dataclass
class DeviceUnderTest:
    """A device to check: its link, its rig (emulators only) and its speed factor."""

    link: RawLink
    rig: RigControl | None  # TwinDevice, SimavrDevice, or a bare control client
    speed: float = 1.0
    name: str = "device"

    def need_rig(self) -> RigControl:
        """The rig, or skip the check on a real board."""
        if self.rig is None:
            raise CheckSkippedError("needs an emulated rig (control channel)")
        return self.rig

    def real(self, sim_seconds: float) -> float:
        """Real seconds that ``sim_seconds`` of device time take."""
        return sim_seconds / self.speed

    def timeout(self, sim_seconds: float) -> float:
        """A generous real timeout for something that takes ``sim_seconds`` on the device."""
        return 1.0 + 2.0 * self.real(sim_seconds)

    async def request(
        self, verb: str, *args: str, sim_timeout: float = 0.3, id: int | None = None
    ) -> Reply:
        """One request; waits up to ``timeout(sim_timeout)`` between keepalives."""
        return await self.link.request(verb, *args, id=id, timeout=self.timeout(sim_timeout))

    async def ok(self, verb: str, *args: str, sim_timeout: float = 0.3) -> Reply:
        """A request that must succeed."""
        r = await self.request(verb, *args, sim_timeout=sim_timeout)
        expect(r.ok, f"{verb} {' '.join(args)} failed with E{r.code}")
        return r

    async def status(self) -> dict[str, str]:
        """The STATUS reply's fields."""
        return dict((await self.ok("STATUS")).fields)

    async def sleep(self, sim_seconds: float) -> None:
        """Wait ``sim_seconds`` of device time (read from the rig's clock when there is one).

        An emulator may run slower than its nominal speed on a loaded machine;
        its own clock is the truth.
        """
        if self.rig is None:
            await asyncio.sleep(self.real(sim_seconds))
            return
        end = self.rig.time_us() + sim_seconds * 1e6
        while (left := end - self.rig.time_us()) > 0:
            await asyncio.sleep(min(self.real(left / 1e6), 0.05))


async def prepare(dut: DeviceUnderTest) -> None:
    """Bring the device to a known state: no request running, no alarm, defaults.

    Position and homed flags are kept, so checks home only when needed.
    """
    if dut.rig is not None:
        dut.rig.estop(False)
        dut.rig.limit("X", None)
        dut.rig.limit("Y", None)
        with contextlib.suppress(ControlUnsupportedError):
            dut.rig.fault(drop=0.0, garble=0.0, delay_ms=0.0, hang=False)
    dut.link.write(REALTIME_STOP + b"\n")
    await dut.link.quiet(dut.real(0.05) + 0.02)
    await dut.request("CLEAR", sim_timeout=1.0)
    await dut.ok("HB", "T=0")
    for key in CFG_KEYS.values():
        await dut.ok("CFG", f"K={key.name.upper()}", f"V={key.default}")


async def ensure_homed(dut: DeviceUnderTest) -> None:
    """Home all axes unless they already are."""
    if (await dut.status())["homed"] != "XYP":
        r = await dut.request("HOME", sim_timeout=2.0)
        expect(r.ok and r.fields.get("homed") == "XYP", f"HOME failed: {r}")
