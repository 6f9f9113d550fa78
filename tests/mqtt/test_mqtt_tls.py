"""TLS: the rig and the monitor reach the broker over a verified TLS listener."""

from __future__ import annotations

import asyncio
import shutil
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from edge import cli_monitor
from edge.mqtt.config import MqttConfig, TlsConfig
from edge.mqtt.local_broker import LocalMosquitto, TlsListener, free_port, make_test_certificates
from edge.mqtt.messages import RigState
from edge.mqtt.publisher import FleetPublisher

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl")


@pytest.fixture
def tls_broker(tmp_path, broker_users):
    ca, cert, key = make_test_certificates(tmp_path / "pki")
    listener = TlsListener(certfile=cert, keyfile=key, cafile=ca, port=free_port())
    acl = Path(__file__).resolve().parents[2] / "docs" / "mosquitto" / "acl"
    with LocalMosquitto(tmp_path / "broker", users=broker_users, acl_file=acl, tls=listener) as b:
        yield b, ca


async def test_rig_publishes_over_tls_and_rejects_an_unknown_ca(
    tls_broker, broker_users, rig_id, tmp_path
) -> None:
    broker, ca = tls_broker
    assert broker.tls is not None
    common = {
        "host": broker.host,
        "port": broker.tls.port,
        "username": rig_id,
        "password": broker_users[rig_id],
        "site": "rijks",
        "rig": rig_id,
        "reconnect_min_s": 0.05,
        "reconnect_max_s": 0.2,
    }
    async with FleetPublisher(
        MqttConfig(**common, tls=TlsConfig(ca=ca)), software_version="0.1.0"
    ) as pub:
        await pub.wait_connected(10)
        pub.update_state(state=RigState.SCANNING, tile_index=1, tiles_total=4)
        await pub.wait_drained(5)

        # The monitor, over TLS with the same CA, sees the rig.
        app = typer.Typer()
        cli_monitor.register(app)
        args = ["--broker", f"{broker.host}:{broker.tls.port}", "--tls-ca", str(ca)]
        args += ["--username", "dashboard", "--password", broker_users["dashboard"]]
        result = await asyncio.to_thread(
            CliRunner().invoke, app, [*args, "--once"], env={"COLUMNS": "200"}
        )
        assert result.exit_code == 0, result.output
        assert rig_id in result.output and "scanning" in result.output and "1/4" in result.output

    # A CA that did not sign the broker's certificate: the handshake fails, so the
    # rig never connects (and keeps retrying without raising into the scan).
    other_ca, _, _ = make_test_certificates(tmp_path / "other-pki")
    async with FleetPublisher(
        MqttConfig(**common, tls=TlsConfig(ca=other_ca)), software_version="0.1.0"
    ) as pub:
        async with asyncio.timeout(10):
            while pub.stats.connect_failures < 2:
                await asyncio.sleep(0.02)
        assert not pub.connected and pub.stats.connects == 0
        assert pub.last_connect_error is not None
        assert "certificate" in pub.last_connect_error.lower()
