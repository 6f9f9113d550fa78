"""The MQTT will: kill -9 the rig process and the broker publishes ``offline``."""

from __future__ import annotations

import asyncio
import os
import signal
import sys
from pathlib import Path

import pytest

from edge.mqtt.messages import RigState, RigStatus

RIG_PROCESS = Path(__file__).with_name("rig_process.py")
KEEPALIVE_S = 2
# mosquitto 2.0 checks keepalives only every ~5 s, in whole seconds (keepalive.c:
# ``last_keepalive_check + 5 < now``, then ``now - last_msg_in <= keepalive*3/2``), so
# a *silent* client is dropped up to ~7 s later than MQTT's 1.5 × keepalive.
MOSQUITTO_KEEPALIVE_SLACK_S = 7.0


async def start_rig(broker, rig_id: str, password: str) -> asyncio.subprocess.Process:
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        str(RIG_PROCESS),
        broker.host,
        str(broker.port),
        rig_id,
        password,
        "mauritshuis",
        rig_id,
        str(KEEPALIVE_S),
        stdout=asyncio.subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])},
    )
    assert proc.stdout is not None
    line = await asyncio.wait_for(proc.stdout.readline(), 20)
    assert line.strip() == b"ready"
    return proc


@pytest.mark.parametrize(
    "how",
    [
        # The kernel closes the dead process's socket: the broker notices at once.
        "kill -9",
        # A hung process or a cut cable leaves the socket open: only the keepalive
        # timeout catches it, which is the path a power loss takes.
        "kill -STOP",
    ],
)
async def test_will_arrives_within_one_and_a_half_keepalives(
    broker, broker_users, rig_id, subscriber, how
) -> None:
    base = f"paintscan/mauritshuis/{rig_id}"
    proc = await start_rig(broker, rig_id, broker_users[rig_id])
    try:
        async with subscriber("dashboard", [f"{base}/availability", f"{base}/state"]) as got:
            await got.wait_for(lambda r: r.payloads(f"{base}/availability") == [b"online"])
            os.kill(proc.pid, signal.SIGKILL if how == "kill -9" else signal.SIGSTOP)
            # The deadline counts from the last packet the broker got, which was no
            # later than the signal.
            deadline = 1.5 * KEEPALIVE_S
            if how == "kill -STOP":
                deadline += MOSQUITTO_KEEPALIVE_SLACK_S
            await got.wait_for(
                lambda r: r.payloads(f"{base}/availability")[-1:] == [b"offline"],
                timeout=deadline,
            )
            # The will is retained: a dashboard arriving later sees offline too, while
            # the state snapshot still tells what the rig was doing when it died.
        async with subscriber("dashboard", [f"{base}/availability", f"{base}/state"]) as late:
            await late.wait_for(lambda r: r.on(f"{base}/availability") and r.on(f"{base}/state"))
            assert late.payloads(f"{base}/availability") == [b"offline"]
            status = RigStatus.model_validate_json(late.payloads(f"{base}/state")[0])
            assert status.state is RigState.SCANNING and status.tile_index == 5
    finally:
        if proc.returncode is None:
            proc.kill()
        await proc.wait()
