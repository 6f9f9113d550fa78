"""Differential run: the same requests on two devices, compared reply by reply.

Used to find every difference between the twin and the firmware that the
protocol shows: reply kind, code and fields, and the names and fields of the
events and alarms each request caused. Clock values (``t``, ``t0``, ``t1``)
and the identity fields that differ by design (``build``, ``board``, ``boot``)
are left out; on-time totals (``led_ms``, ``proj_ms``) are compared within a
tolerance because the firmware's loop spends real time sending events.
"""

from __future__ import annotations

from dataclasses import dataclass

from edge.conformance.dut import DeviceUnderTest
from protocol.messages import Alarm, Event

#: A script that touches every verb, the rounding rules and the error paths.
#: ``HB`` is armed at its upper bound only: an armed ``T=100`` is 5 ms of wall time on
#: the twin at 20x, so a host that answers a little late got A2 on one device and not
#: the other. The lower bound's acceptance is in the protocol vectors (``N25 HB T=100``).
SCRIPT: tuple[tuple[str, ...], ...] = (
    ("HELLO",), ("STATUS",), ("DIST",), ("CFG", "K=VMAX"), ("CFG", "K=SETTLE", "V=10000"),
    ("CFG", "K=SETTLE", "V=10001"), ("CFG", "K=SETTLE", "V=300"), ("MOVE", "X=1"), ("POL", "A=1"),
    ("HOME", "AXES=P"), ("STATUS",), ("POL", "A=45.123"), ("POL", "A=90.001"), ("POL", "A=44.999"),
    ("HOME", "AXES=XY"), ("MOVE", "X=12345", "Y=6789"), ("STATUS",), ("MOVE", "Y=18"),
    ("MOVE", "X=10345", "F=5000"), ("MOVE", "X=0", "Y=0"), ("SEQ", "CLR"),
    *((("SEQ", "WAIT", "D=1"),) * 25), ("SEQ", "RUN"), ("SEQ", "CLR"), ("SEQ", "RUN"),
    ("SEQ", "SHUT", "C=1", "D=40000"), ("SEQ", "RUN"), ("SEQ", "CLR"), ("SEQ", "LED", "L=9"),
    ("SEQ", "PROJ", "ON=1"), ("SEQ", "WAIT", "D=20"), ("SEQ", "RUN"), ("SHUT", "C=4", "D=30001"),
    ("TRIG", "C=1"), ("TRIG", "C=1", "D=30001"), ("LED", "L=0"), ("LED", "L=5"), ("LED", "L=5"),
    ("PROJ", "ON=1"), ("STATUS",), ("STOP",), ("STATUS",), ("CLEAR",), ("HB", "T=99"),
    ("HB", "T=60001"), ("HB", "T=60000"), ("HB", "T=0"), ("HOME", "AXES=XX"), ("MOVE",),
    ("MOVE", "F=2000"), ("CFG",), ("CFG", "K=NOPE"), ("SEQ",), ("SEQ", "FOO"), ("SEQ", "POL"),
    ("SEQ", "POL", "A=360"), ("SEQ", "SHUT", "C=0", "D=1"), ("DIST", "X=1"), ("PING", "PING"),
)  # fmt: skip

IGNORED_FIELDS = frozenset({"t", "t0", "t1", "build", "board", "boot"})
ON_TIME_FIELDS = frozenset({"led_ms", "proj_ms"})
ON_TIME_TOLERANCE_MS = 10


@dataclass(frozen=True)
class Outcome:
    """What one request produced on one device, without clock values."""

    kind: str
    code: int
    fields: tuple[tuple[str, str], ...]
    events: tuple[tuple[str, tuple[tuple[str, str], ...]], ...]


async def run_script(dut: DeviceUnderTest) -> list[Outcome]:
    """Run ``SCRIPT`` on one device (prepared first by the caller)."""
    out = []
    for req in SCRIPT:
        since = dut.link.mark()
        r = await dut.request(*req, sim_timeout=5.0)
        events = tuple(
            (m.name if isinstance(m, Event) else f"A{m.code}", tuple(sorted(m.fields.items())))
            for m in dut.link.messages(since)
            if isinstance(m, (Event, Alarm))
        )
        fields = tuple(sorted((k, v) for k, v in r.fields.items() if k not in IGNORED_FIELDS))
        out.append(Outcome(r.kind, r.code, fields, events))
    return out


def differences(a: list[Outcome], b: list[Outcome]) -> list[str]:
    """Human-readable differences between two runs of ``SCRIPT``."""
    found = []
    for req, x, y in zip(SCRIPT, a, b, strict=True):
        fx, fy = dict(x.fields), dict(y.fields)
        for key in ON_TIME_FIELDS & fx.keys() & fy.keys():
            if abs(int(fx[key]) - int(fy[key])) <= ON_TIME_TOLERANCE_MS:
                fx[key] = fy[key]
        if (x.kind, x.code, fx, x.events) != (y.kind, y.code, fy, y.events):
            found.append(f"{' '.join(req)}: {x} != {y}")
    return found
