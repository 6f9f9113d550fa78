"""Typed MQTT configuration, embedded by the edge service's config.

The model rejects unknown keys, so a typo in the TOML file is reported by name instead
of being silently ignored.
"""

from __future__ import annotations

import ssl
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, SecretStr, model_validator

from edge.mqtt.errors import MqttConfigError
from edge.mqtt.topics import SEGMENT_PATTERN

Segment = Annotated[str, Field(pattern=SEGMENT_PATTERN)]


class TlsConfig(BaseModel):
    """TLS settings for the broker connection.

    ``ca`` verifies the broker's certificate; ``cert`` and ``key`` present a client
    certificate (both or neither). ``insecure`` skips the host-name check only, and is
    meant for a broker reached by IP address during commissioning.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    ca: Path | None = None
    cert: Path | None = None
    key: Path | None = None
    insecure: bool = False

    @model_validator(mode="after")
    def _cert_and_key_together(self) -> TlsConfig:
        if (self.cert is None) != (self.key is None):
            raise ValueError("tls.cert and tls.key must be given together")
        return self

    def ssl_context(self) -> ssl.SSLContext:
        """Build the client-side SSL context (reads the certificate files)."""
        try:
            ctx = ssl.create_default_context(cafile=str(self.ca) if self.ca is not None else None)
            if self.cert is not None and self.key is not None:
                ctx.load_cert_chain(str(self.cert), str(self.key))
        except (OSError, ssl.SSLError) as exc:
            files = ", ".join(str(p) for p in (self.ca, self.cert, self.key) if p is not None)
            raise MqttConfigError(f"tls: cannot load certificates ({files}): {exc}") from exc
        if self.insecure:
            ctx.check_hostname = False
        return ctx


class MqttConfig(BaseModel):
    """Connection and identity of one rig on the fleet broker.

    Attributes
    ----------
    host, port
        Broker address. 1883 is plain MQTT, 8883 the usual TLS port.
    username, password, password_file
        Broker credentials. ``password_file`` holds the password on its first line, so
        it need not appear in the scan config; give at most one of the two.
    tls
        TLS settings; ``None`` for a plain TCP connection.
    site, rig
        Topic segments ``paintscan/<site>/<rig>/...``. The rig id doubles as the rig's
        broker user name in the shipped ACL, so it must be unique on the broker.
    keepalive_s
        MQTT keepalive. The broker publishes the will (``offline``) about 1.5 ×
        keepalive after the rig goes silent.
    heartbeat_s
        Interval of the retained heartbeat timestamp.
    outbox_size
        Non-retained messages (events, replies) buffered while the broker is away;
        the oldest are dropped first. Retained messages keep only their latest value.
    reconnect_min_s, reconnect_max_s
        Exponential reconnect backoff bounds.
    ha_discovery, discovery_prefix
        Whether to announce Home Assistant discovery configs, and HA's prefix.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    host: str = Field(min_length=1)
    port: int = Field(default=1883, ge=1, le=65535)
    username: str | None = None
    password: SecretStr | None = None
    password_file: Path | None = None
    tls: TlsConfig | None = None
    site: Segment
    rig: Segment
    keepalive_s: int = Field(default=30, ge=1, le=3600)
    heartbeat_s: float = Field(default=10.0, gt=0, le=3600)
    outbox_size: int = Field(default=1000, ge=1, le=1_000_000)
    reconnect_min_s: float = Field(default=0.5, gt=0)
    reconnect_max_s: float = Field(default=30.0, gt=0)
    ha_discovery: bool = True
    discovery_prefix: Segment = "homeassistant"

    @model_validator(mode="after")
    def _check(self) -> MqttConfig:
        if self.password is not None and self.password_file is not None:
            raise ValueError("give either password or password_file, not both")
        if (self.password is not None or self.password_file is not None) and not self.username:
            raise ValueError("a password needs a username")
        if self.reconnect_max_s < self.reconnect_min_s:
            raise ValueError("reconnect_max_s must be >= reconnect_min_s")
        return self

    def resolved_password(self) -> str | None:
        """The password, read from ``password_file`` when that is how it is given."""
        if self.password is not None:
            return self.password.get_secret_value()
        if self.password_file is None:
            return None
        try:
            lines = self.password_file.read_text(encoding="utf-8").splitlines()
        except OSError as exc:
            raise MqttConfigError(f"password_file {self.password_file}: {exc.strerror}") from exc
        if not lines or not lines[0]:
            raise MqttConfigError(f"password_file {self.password_file}: first line is empty")
        return lines[0]


def parse_broker_address(text: str, *, default_port: int = 1883) -> tuple[str, int]:
    """Split ``HOST[:PORT]`` (``[v6addr]:PORT`` for IPv6) into host and port."""
    host, port_text = text, ""
    if text.startswith("["):
        end = text.find("]")
        if end < 0:
            raise MqttConfigError(f"broker address {text!r}: unclosed '['")
        host, rest = text[1:end], text[end + 1 :]
        if rest and not rest.startswith(":"):
            raise MqttConfigError(f"broker address {text!r}: expected ':PORT' after ']'")
        port_text = rest[1:]
    elif text.count(":") == 1:
        host, port_text = text.split(":")
    if not host:
        raise MqttConfigError(f"broker address {text!r}: empty host")
    if not port_text:
        return host, default_port
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise MqttConfigError(f"broker address {text!r}: port must be 1-65535")
    return host, int(port_text)
