"""``paintscan monitor --once`` against a real broker with a live rig and a stale one."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from edge import cli_monitor
from edge.mqtt.local_broker import free_port
from edge.mqtt.messages import Heartbeat, RigState, RigStatus

RIG_PROCESS = Path(__file__).with_name("rig_process.py")


@pytest.fixture
def app() -> typer.Typer:
    app = typer.Typer()
    cli_monitor.register(app)

    @app.command()
    def other() -> None:  # a second command, so "monitor" stays a sub-command
        """Unused."""

    return app


def run(app: typer.Typer, *args: str):
    return CliRunner().invoke(app, ["monitor", *args], env={"COLUMNS": "220"})


def test_monitor_once_shows_live_and_stale_rigs(app, broker, broker_users, tmp_path) -> None:
    live_rig, stale_rig = "rig10", "rig11"
    proc = subprocess.Popen(
        [
            sys.executable,
            str(RIG_PROCESS),
            *(broker.host, str(broker.port), live_rig, broker_users[live_rig]),
            *("louvre", live_rig, "5"),
        ],
        stdout=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])},
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == b"ready"
        # A rig that went quiet an hour ago: its retained heartbeat is old.
        old = datetime.now(UTC) - timedelta(hours=1)
        stale_status = RigStatus(
            site="louvre",
            rig=stale_rig,
            state=RigState.PAUSED,
            painting="La Joconde",
            tile_index=7,
            tiles_total=20,
            software_version="0.1.0",
            updated_at=old,
        )
        beat = Heartbeat(at=old, seq=99, interval_s=10)
        for leaf, payload in (("state", stale_status.to_json()), ("heartbeat", beat.to_json())):
            subprocess.run(
                [
                    *("mosquitto_pub", "-h", broker.host, "-p", str(broker.port)),
                    *("-u", stale_rig, "-P", broker_users[stale_rig], "-q", "1", "-r"),
                    *("-t", f"paintscan/louvre/{stale_rig}/{leaf}", "-m", payload.decode()),
                ],
                check=True,
            )
        password_file = tmp_path / "pw"
        password_file.write_text(broker_users["dashboard"] + "\n")
        result = run(
            app,
            "--broker",
            f"{broker.host}:{broker.port}",
            "--username",
            "dashboard",
            "--password-file",
            str(password_file),
            "--site",
            "louvre",
            "--once",
        )
        assert result.exit_code == 0, result.output
        lines = {
            line.split("│")[2].strip(): line
            for line in result.output.splitlines()
            if line.count("│") > 3 and "rig1" in line
        }
        assert set(lines) == {live_rig, stale_rig}
        assert "scanning" in lines[live_rig] and "5/9" in lines[live_rig]
        assert "STALE" not in lines[live_rig]
        assert "paused" in lines[stale_rig] and "7/20" in lines[stale_rig]
        assert "La Joconde" in lines[stale_rig] and "1h00m STALE" in lines[stale_rig]
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()


def test_monitor_reports_user_errors_in_one_line_with_exit_code_2(app, broker) -> None:
    cases = {
        ("--broker", "localhost:99999"): "port must be 1-65535",
        ("--broker", f"127.0.0.1:{free_port()}"): "broker 127.0.0.1:",
        (
            "--broker",
            f"{broker.host}:{broker.port}",
            "--username",
            "dashboard",
            "--password",
            "wrong",
        ): "broker",
        ("--broker", "h", "--site", "a/b"): "--site 'a/b'",
        ("--broker", "h", "--password", "x"): "needs --username",
        ("--broker", "h", "--tls-key", "k.pem"): "given together",
        ("--broker", "h", "--tls-ca", "/no/such/ca.pem"): "/no/such/ca.pem",
    }
    for args, message in cases.items():
        result = run(app, *args, "--once")
        assert result.exit_code == 2, (args, result.output)
        assert message in result.output, (args, result.output)
        assert "Traceback" not in result.output
        assert len(result.output.strip().splitlines()) == 1, result.output
