"""The twin's firmware model in-process: an abort that comes before a long request's motion.

An e-stop pressed in the moment a MOVE is accepted (before the request's task
first runs, which a loaded host makes likely) must end the MOVE with E9 and
start no motor; before the fix the MOVE started its runs, found the abort, and
left a deceleration run that no hard stop saw, so the next HOME died on
"settle the previous run first" and never replied (tests/edge/test_faults.py
e-stop test: "no reply to HOME after 4 attempts", seen under load).
"""

from __future__ import annotations

import asyncio

from edge.emulator.rig_model import RigModel
from edge.emulator.sim_clock import SimClock
from edge.emulator.twin_firmware import TwinFirmware
from edge.emulator.twin_state import BootRecord
from protocol.codec import encode_request, parse_device_line
from protocol.messages import Reply

SPEED = 200.0  # SIMULATED time; HOME from 20 mm takes a few ms of real time


class _Wire:
    """What the twin sends, as final replies by id."""

    def __init__(self) -> None:
        self.data = b""

    def send(self, line: bytes) -> None:
        self.data += line

    def reply(self, rid: int) -> Reply | None:
        for line in self.data.split(b"\n"):
            if line.startswith((b"ok ", b"err ")):
                msg = parse_device_line(line)
                if isinstance(msg, Reply) and msg.id == rid:
                    return msg
        return None

    async def wait_reply(self, rid: int, timeout: float = 10.0) -> Reply:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while (msg := self.reply(rid)) is None:
            assert loop.time() < deadline, f"no reply to request {rid}"
            await asyncio.sleep(0.005)
        return msg


async def test_estop_as_a_move_starts_leaves_no_motor_running_and_home_works_after() -> None:
    wire = _Wire()
    rig = RigModel.at(x_um=20_000, y_um=20_000, pol_deg=10)
    fw = TwinFirmware(rig=rig, clock=SimClock(SPEED), send=wire.send)
    fw.boot(BootRecord(1, "POR"))
    try:
        fw.on_receive(encode_request(1, "HOME", "AXES=XY"), False)
        assert (await wire.wait_reply(1)).kind == "ok"

        fw.on_receive(encode_request(2, "MOVE", "X=150000", "Y=80000"), False)
        fw.press_estop(True)  # same loop step: the MOVE's task has not run yet
        move = await wire.wait_reply(2)
        assert (move.kind, move.code) == ("err", 9)
        await asyncio.sleep(0.01)  # let the ended request's task finish
        assert [rig.axis(n).run for n in ("x", "y", "pol")] == [None, None, None]

        fw.press_estop(False)
        fw.on_receive(encode_request(3, "CLEAR"), False)
        assert (await wire.wait_reply(3)).kind == "ok"
        fw.on_receive(encode_request(4, "HOME", "AXES=XY"), False)
        home = await wire.wait_reply(4)
        assert home.kind == "ok", home
    finally:
        await fw.cancel_tasks()
