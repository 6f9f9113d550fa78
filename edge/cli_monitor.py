"""``paintscan monitor``: watch every rig on the fleet broker from a terminal."""

from __future__ import annotations

import asyncio
import contextlib
from pathlib import Path
from typing import Annotated

import aiomqtt
import pydantic
import typer
from rich.console import Console
from rich.live import Live

from edge.mqtt.config import TlsConfig, parse_broker_address
from edge.mqtt.errors import BrokerUnavailableError, FleetMqttError, MqttConfigError
from edge.mqtt.messages import utc_now
from edge.mqtt.monitor import FleetView
from edge.mqtt.topics import FLEET_WILDCARD, ROOT, check_segment

_QUIET_S = 0.3  # --once: the retained snapshots arrive in one burst after SUBSCRIBE


def _read_password(password: str | None, password_file: Path | None) -> str | None:
    if password is not None and password_file is not None:
        raise MqttConfigError("give --password or --password-file, not both")
    if password_file is None:
        return password
    try:
        first = password_file.read_text(encoding="utf-8").splitlines()[:1]
    except OSError as exc:
        raise MqttConfigError(f"--password-file {password_file}: {exc.strerror}") from exc
    if not first or not first[0]:
        raise MqttConfigError(f"--password-file {password_file}: first line is empty")
    return first[0]


async def _watch(
    client: aiomqtt.Client,
    where: str,
    topic: str,
    view: FleetView,
    *,
    once: bool,
    wait_s: float,
    console: Console,
    stale_factor: float,
) -> None:
    try:
        async with client:
            await client.subscribe(topic, qos=1)
            if once:
                loop = asyncio.get_running_loop()
                deadline = loop.time() + wait_s
                iterator = client.messages
                while (remaining := deadline - loop.time()) > 0:
                    try:
                        msg = await asyncio.wait_for(anext(iterator), min(_QUIET_S, remaining))
                    except TimeoutError:
                        if view.rows:
                            break
                        continue
                    view.apply(msg.topic.value, _payload_bytes(msg.payload))
                console.print(view.table(utc_now(), stale_factor=stale_factor))
                if not view.rows:
                    console.print(f"no rigs seen on {topic}")
                return
            with Live(view.table(utc_now()), console=console, refresh_per_second=2) as live:

                async def tick() -> None:
                    while True:
                        await asyncio.sleep(1.0)
                        live.update(view.table(utc_now(), stale_factor=stale_factor))

                ticker = asyncio.create_task(tick())
                try:
                    async for msg in client.messages:
                        view.apply(msg.topic.value, _payload_bytes(msg.payload))
                        live.update(view.table(utc_now(), stale_factor=stale_factor))
                finally:
                    ticker.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await ticker
    except aiomqtt.MqttError as exc:
        raise BrokerUnavailableError(f"broker {where}: {exc}") from exc


def _payload_bytes(payload: object) -> bytes:
    if isinstance(payload, bytes | bytearray):
        return bytes(payload)
    return str(payload).encode()


def register(app: typer.Typer) -> None:
    """Add ``paintscan monitor`` to ``app``."""

    @app.command()
    def monitor(
        broker: Annotated[str, typer.Option(help="Broker address HOST[:PORT].")],
        username: Annotated[str | None, typer.Option(help="Broker user name.")] = None,
        password: Annotated[
            str | None, typer.Option(help="Password (visible to ps; prefer --password-file).")
        ] = None,
        password_file: Annotated[
            Path | None, typer.Option(help="File whose first line is the password.")
        ] = None,
        tls_ca: Annotated[Path | None, typer.Option(help="CA certificate: use TLS.")] = None,
        tls_cert: Annotated[Path | None, typer.Option(help="Client certificate (TLS).")] = None,
        tls_key: Annotated[Path | None, typer.Option(help="Client key (TLS).")] = None,
        tls_insecure: Annotated[
            bool, typer.Option(help="Skip the broker host-name check (TLS).")
        ] = False,
        site: Annotated[str | None, typer.Option(help="Only show this site.")] = None,
        once: Annotated[bool, typer.Option(help="Print one snapshot and exit.")] = False,
        wait: Annotated[
            float, typer.Option(help="With --once: longest wait for rigs, s.", min=0.1)
        ] = 2.0,
        stale_factor: Annotated[
            float, typer.Option(help="Stale after this many heartbeat intervals.", min=1.0)
        ] = 3.0,
    ) -> None:
        """Show every rig's live status (state, tile, ETA, dose, errors, heartbeat age)."""
        console = Console()
        try:
            tls_wanted = tls_ca is not None or tls_cert is not None or tls_insecure
            host, port = parse_broker_address(broker, default_port=8883 if tls_wanted else 1883)
            secret = _read_password(password, password_file)
            if secret is not None and username is None:
                raise MqttConfigError("a password needs --username")
            topic = FLEET_WILDCARD
            if site is not None:
                topic = f"{ROOT}/{check_segment(site, what='--site')}/#"
            tls = None
            if tls_wanted or tls_key is not None:
                try:
                    tls = TlsConfig(ca=tls_ca, cert=tls_cert, key=tls_key, insecure=tls_insecure)
                except pydantic.ValidationError as exc:
                    raise MqttConfigError(f"TLS options: {exc.errors()[0]['msg']}") from None

            async def run() -> None:
                client = aiomqtt.Client(
                    host,
                    port,
                    username=username,
                    password=secret,
                    tls_context=tls.ssl_context() if tls is not None else None,
                    tls_insecure=tls.insecure if tls is not None else None,
                    timeout=10,
                )
                await _watch(
                    client,
                    f"{host}:{port}",
                    topic,
                    FleetView(),
                    once=once,
                    wait_s=wait,
                    console=console,
                    stale_factor=stale_factor,
                )

            asyncio.run(run())
        except FleetMqttError as exc:
            typer.echo(f"paintscan monitor: {exc}", err=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            raise typer.Exit(0) from None
