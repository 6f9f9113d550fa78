"""A rig process for the kill -9 test: connects a FleetPublisher and idles.

Usage: python rig_process.py HOST PORT USER PASSWORD SITE RIG KEEPALIVE_S
Prints ``ready`` once its online state is on the broker, then runs until killed.
"""

from __future__ import annotations

import asyncio
import sys

from edge.mqtt.config import MqttConfig
from edge.mqtt.messages import RigState
from edge.mqtt.publisher import FleetPublisher


async def main(argv: list[str]) -> None:
    host, port, user, password, site, rig, keepalive = argv
    cfg = MqttConfig(
        host=host,
        port=int(port),
        username=user,
        password=password,
        site=site,
        rig=rig,
        keepalive_s=int(keepalive),
        heartbeat_s=0.25,
    )
    async with FleetPublisher(cfg, software_version="0.1.0") as pub:
        await pub.wait_connected(10)
        pub.update_state(state=RigState.SCANNING, tile_index=5, tiles_total=9)
        await pub.wait_drained(10)
        print("ready", flush=True)
        await asyncio.Event().wait()


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1:]))
