"""A throwaway local mosquitto, for development, the tests and the benchmark.

It runs Debian's ``mosquitto`` on loopback with a generated config: password file
(made with ``mosquitto_passwd``), an ACL file, anonymous clients refused, persistence
off. It is not a production setup; ``docs/mosquitto/`` holds the example for that.
"""

from __future__ import annotations

import os
import pwd
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Self

from edge.mqtt.errors import BrokerUnavailableError

_SEARCH = ("/usr/sbin/mosquitto", "/usr/local/sbin/mosquitto")


def find_mosquitto() -> Path:
    """Path of the mosquitto broker binary, or raise :class:`BrokerUnavailableError`."""
    found = shutil.which("mosquitto")
    candidates = ([found] if found else []) + list(_SEARCH)
    for candidate in candidates:
        if Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return Path(candidate)
    raise BrokerUnavailableError("mosquitto not found (Debian package 'mosquitto')")


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port: int = sock.getsockname()[1]
        return port


def write_password_file(path: Path, users: Mapping[str, str]) -> None:
    """Create a mosquitto password file with ``mosquitto_passwd -b`` (hashed entries)."""
    tool = shutil.which("mosquitto_passwd")
    if tool is None:
        raise BrokerUnavailableError("mosquitto_passwd not found (Debian package 'mosquitto')")
    path.unlink(missing_ok=True)
    for index, (user, password) in enumerate(users.items()):
        args = [tool, *(["-c"] if index == 0 else []), "-b", str(path), user, password]
        subprocess.run(args, check=True, capture_output=True)
    path.chmod(0o600)


@dataclass(frozen=True)
class TlsListener:
    """A second, TLS-only listener: the broker's certificate, key and CA (PEM files)."""

    certfile: Path
    keyfile: Path
    cafile: Path
    port: int


def make_test_certificates(folder: Path, *, host: str = "127.0.0.1") -> tuple[Path, Path, Path]:
    """A throwaway CA and a broker certificate for ``host`` (IP SAN), made with openssl.

    Returns ``(ca_cert, broker_cert, broker_key)``. For tests and development only.
    """
    tool = shutil.which("openssl")
    if tool is None:
        raise BrokerUnavailableError("openssl not found (Debian package 'openssl')")
    folder.mkdir(parents=True, exist_ok=True)
    ca_key, ca_crt = folder / "ca.key", folder / "ca.crt"
    key, csr, crt = folder / "broker.key", folder / "broker.csr", folder / "broker.crt"
    ext = folder / "san.ext"
    ext.write_text(f"subjectAltName=IP:{host}\n")
    new_key = ("-nodes", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1")
    steps = [
        [
            tool,
            "req",
            "-x509",
            "-new",
            *new_key,
            "-days",
            "2",
            "-subj",
            "/CN=paintscan test CA",
            "-keyout",
            str(ca_key),
            "-out",
            str(ca_crt),
        ],
        [
            tool,
            "req",
            "-new",
            *new_key,
            "-subj",
            f"/CN={host}",
            "-keyout",
            str(key),
            "-out",
            str(csr),
        ],
        [
            tool,
            "x509",
            "-req",
            "-in",
            str(csr),
            "-CA",
            str(ca_crt),
            "-CAkey",
            str(ca_key),
            "-CAcreateserial",
            "-days",
            "2",
            "-extfile",
            str(ext),
            "-out",
            str(crt),
        ],
    ]
    for step in steps:
        subprocess.run(step, check=True, capture_output=True)
    return ca_crt, crt, key


class LocalMosquitto:
    """One mosquitto process on ``127.0.0.1:port``; restartable on the same port.

    Parameters
    ----------
    workdir
        Folder for the generated config, password file and log.
    users
        User name → password.
    acl_file
        mosquitto ACL file to enforce.
    port
        Listener port; a free one is picked when ``None``.
    tls
        An additional TLS listener, if given.
    """

    host = "127.0.0.1"

    def __init__(
        self,
        workdir: Path,
        *,
        users: Mapping[str, str],
        acl_file: Path,
        port: int | None = None,
        tls: TlsListener | None = None,
    ) -> None:
        self.workdir = workdir
        self.tls = tls
        self.port = port if port is not None else free_port(self.host)
        self.log_path = workdir / "mosquitto.log"
        self._users = dict(users)
        self._acl_file = acl_file
        self._process: subprocess.Popen[bytes] | None = None
        self._binary = find_mosquitto()

    def _write_config(self) -> Path:
        self.workdir.mkdir(parents=True, exist_ok=True)
        password_file = self.workdir / "passwd"
        write_password_file(password_file, self._users)
        lines = [
            "per_listener_settings false",
            "allow_anonymous false",
            f"password_file {password_file}",
            f"acl_file {self._acl_file}",
            "persistence false",
            f"listener {self.port} {self.host}",
        ]
        if self.tls is not None:
            lines += [
                f"listener {self.tls.port} {self.host}",
                f"certfile {self.tls.certfile}",
                f"keyfile {self.tls.keyfile}",
                f"cafile {self.tls.cafile}",
            ]
        lines += [
            f"log_dest file {self.log_path}",
            "log_type error",
            "log_type warning",
            "log_type notice",
            "log_type information",
            "connection_messages true",
        ]
        if os.geteuid() == 0:
            # mosquitto drops root to user "mosquitto", who cannot read our files.
            lines.append(f"user {pwd.getpwuid(os.geteuid()).pw_name}")
        conf = self.workdir / "mosquitto.conf"
        conf.write_text("\n".join(lines) + "\n")
        return conf

    def start(self, timeout_s: float = 5.0) -> None:
        """Start the broker and wait until it accepts connections."""
        if self.running:
            return
        conf = self._write_config()
        self._process = subprocess.Popen(
            [str(self._binary), "-c", str(conf)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._process.poll() is not None:
                err = self._process.stderr.read().decode() if self._process.stderr else ""
                raise BrokerUnavailableError(f"mosquitto exited at start: {err.strip()}")
            try:
                with socket.create_connection((self.host, self.port), timeout=0.2):
                    return
            except OSError:
                time.sleep(0.02)
        self.stop()
        raise BrokerUnavailableError(f"mosquitto did not listen on port {self.port}")

    def set_users(self, users: Mapping[str, str]) -> None:
        """Replace the password file and make the running broker reload it (SIGHUP)."""
        self._users = dict(users)
        write_password_file(self.workdir / "passwd", self._users)
        if self._process is not None and self.running:
            self._process.send_signal(signal.SIGHUP)

    @property
    def running(self) -> bool:
        """Whether the broker process is alive."""
        return self._process is not None and self._process.poll() is None

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the broker (SIGTERM, then SIGKILL after ``timeout_s``)."""
        process, self._process = self._process, None
        if process is None:
            return
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        if process.stderr is not None:
            process.stderr.close()

    def log_text(self) -> str:
        """The broker's log so far."""
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
