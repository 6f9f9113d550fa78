"""Write the conformance vectors ``protocol/vectors/*.tsv``.

Run ``python -m protocol.make_vectors``. The cases below are the
specification: each host line is listed with the verdict and id decided by
reading PROTOCOL.md, and the script refuses to write a file when the codec
disagrees. Templates may hold ``{C}`` (the correct CRC of the text before the
``*``, CRs excluded), ``{c}`` (the same in lower case) and ``{X}`` (a wrong
CRC). Lines below the marker in ``host_lines.tsv`` are kept as they are, so
others can append hand-written vectors.
"""

from __future__ import annotations

import sys
from pathlib import Path

from protocol.codec import (
    DeviceLineError,
    LineError,
    encode_device_message,
    parse_device_line,
    parse_host_line,
)
from protocol.crc import CHECK_VALUE, crc16_ccitt_false
from protocol.messages import Alarm, DeviceMessage, Event, Keepalive, Reply, Status
from protocol.vector_files import escape

KEEP_MARKER = "# ---- hand-written additions below this line are kept by make_vectors ----"

CRC_INPUTS: list[bytes] = [
    b"123456789",
    b"",
    b"A",
    b"N1 HELLO",
    b"N2 MOVE X=150000 Y=80000",
    b"ok N1",
    b"\x00",
    b"\xff",
    b"\x00" * 4,
    b"\xff" * 4,
    b"N65535 SEQ SHUT C=4 D=1000",
    bytes(range(256)),
    b"st t=18446744073709551615 state=IDLE",
]


def _fill(template: str) -> bytes:
    """Replace the CRC placeholders of ``template`` and return its bytes."""
    for mark in ("{C}", "{c}", "{X}"):
        at = template.find(mark)
        if at >= 0:
            body = template[:at].replace("\r", "")
            body = body[:-1] if body.endswith("*") else body
            crc = crc16_ccitt_false(body.encode("latin-1"))
            text = {"{C}": f"{crc:04X}", "{c}": f"{crc:04x}", "{X}": f"{crc ^ 0x0101:04X}"}[mark]
            template = template[:at] + text + template[at + 3 :]
    return template.encode("latin-1")


def _pad(prefix: str, suffix: str, total: int) -> str:
    """``prefix`` + spaces + ``suffix`` so that the filled line has ``total`` bytes."""
    filled = len(suffix) + sum(suffix.count(m) for m in ("{C}", "{c}", "{X}"))
    return prefix + " " * (total - len(prefix) - filled) + suffix


# (template, verdict, id). Verdicts and ids are decided from PROTOCOL.md by hand.
HOST_CASES: list[tuple[str, str, int]] = [
    # --- every verb, valid, with and without id and CRC, case and spacing
    ("HELLO", "OK", 0),
    ("N1 HELLO*{C}", "OK", 1),
    ("N1 HELLO", "E4", 0),
    ("hello", "OK", 0),
    ("n2 hello*{C}", "OK", 2),
    ("N3 HELLO*{c}", "OK", 3),
    ("   N4    HELLO   *{C}", "OK", 4),
    ("N5 HELLO*{C}\r", "OK", 5),
    ("N6 HEL\rLO*{C}", "OK", 6),
    ("N65535 HELLO*{C}", "OK", 65535),
    ("PING", "OK", 0),
    ("N7 PING*{C}", "OK", 7),
    ("Ping", "OK", 0),
    ("STATUS", "OK", 0),
    ("N8 STATUS*{C}", "OK", 8),
    ("HOME", "OK", 0),
    ("N9 HOME*{C}", "OK", 9),
    ("N10 HOME AXES=XYP*{C}", "OK", 10),
    ("HOME AXES=X", "OK", 0),
    ("HOME AXES=Y", "OK", 0),
    ("HOME AXES=P", "OK", 0),
    ("home axes=py", "OK", 0),
    ("N11 HOME AXES=PYX*{C}", "OK", 11),
    ("MOVE X=0", "OK", 0),
    ("N2 MOVE X=150000 Y=80000*{C}", "OK", 2),
    ("N12 MOVE Y=5*{C}", "OK", 12),
    ("move x=1000", "OK", 0),
    ("MOVE X=-1", "OK", 0),
    ("MOVE X=10000000", "OK", 0),
    ("MOVE X=-10000000 Y=-10000000", "OK", 0),
    ("MOVE Y=10000000 X=0", "OK", 0),
    ("MOVE X=007", "OK", 0),
    ("MOVE X=-0", "OK", 0),
    ("MOVE X=1 F=1000", "OK", 0),
    ("N13 MOVE F=250000 Y=1*{C}", "OK", 13),
    ("MOVE  X=1   Y=2  F=5000 ", "OK", 0),
    ("POL A=0", "OK", 0),
    ("N14 POL A=90*{C}", "OK", 14),
    ("POL A=45", "OK", 0),
    ("POL A=359.999", "OK", 0),
    ("POL A=0.001", "OK", 0),
    ("POL A=90.5", "OK", 0),
    ("POL A=12.25", "OK", 0),
    ("POL A=-0", "OK", 0),
    ("pol a=45.000", "OK", 0),
    ("LED L=0", "OK", 0),
    ("N15 LED L=255*{C}", "OK", 15),
    ("LED L=128", "OK", 0),
    ("PROJ ON=0", "OK", 0),
    ("N16 PROJ ON=1*{C}", "OK", 16),
    ("SHUT C=1 D=1", "OK", 0),
    ("N17 SHUT C=7 D=600000*{C}", "OK", 17),
    ("SHUT D=1000 C=4", "OK", 0),
    ("TRIG C=1", "OK", 0),
    ("N18 TRIG C=3 D=100*{C}", "OK", 18),
    ("TRIG C=7 D=600000", "OK", 0),
    ("TRIG C=2 D=1", "OK", 0),
    ("DIST", "OK", 0),
    ("N19 DIST*{C}", "OK", 19),
    ("SEQ CLR", "OK", 0),
    ("N20 SEQ CLR*{C}", "OK", 20),
    ("N21 SEQ RUN*{C}", "OK", 21),
    ("SEQ POL A=0", "OK", 0),
    ("N22 SEQ POL A=90*{C}", "OK", 22),
    ("SEQ POL A=359.999", "OK", 0),
    ("SEQ LED L=255", "OK", 0),
    ("SEQ LED L=0", "OK", 0),
    ("SEQ PROJ ON=1", "OK", 0),
    ("N23 SEQ SHUT C=4 D=1000*{C}", "OK", 23),
    ("SEQ TRIG C=1", "OK", 0),
    ("SEQ TRIG C=1 D=50", "OK", 0),
    ("SEQ WAIT D=1", "OK", 0),
    ("SEQ WAIT D=600000", "OK", 0),
    ("seq shut c=4 d=1000", "OK", 0),
    ("CFG K=SOFT_X", "OK", 0),
    ("N24 CFG K=SOFT_X V=1000*{C}", "OK", 24),
    ("CFG K=SOFT_Y V=2000000", "OK", 0),
    ("cfg k=vmax v=1000", "OK", 0),
    ("CFG K=VMAX V=250000", "OK", 0),
    ("CFG K=ACCEL V=10000", "OK", 0),
    ("CFG K=ACCEL V=5000000", "OK", 0),
    ("CFG K=SETTLE V=0", "OK", 0),
    ("CFG K=SETTLE V=10000", "OK", 0),
    ("CFG K=LED_MAX V=1", "OK", 0),
    ("CFG K=LED_MAX V=600000", "OK", 0),
    ("CFG K=PROJ_MAX V=600000", "OK", 0),
    ("CFG K=SHUT_MAX V=1", "OK", 0),
    ("CFG V=5000 K=VMAX", "OK", 0),
    ("HB T=0", "OK", 0),
    ("N25 HB T=100*{C}", "OK", 25),
    ("HB T=60000", "OK", 0),
    ("HB T=2000", "OK", 0),
    ("CLEAR", "OK", 0),
    ("N26 CLEAR*{C}", "OK", 26),
    ("STOP", "OK", 0),
    ("N27 STOP*{C}", "OK", 27),
    # --- E1: CRC mismatch (id never trusted)
    ("N1 HELLO*0000", "E1", 0),
    ("N1 HELLO*{X}", "E1", 0),
    ("PING*{X}", "E1", 0),
    ("N2 MOVE X=150000 Y=80001*FCB5", "E1", 0),
    ("n1 hello*D5C1", "E1", 0),
    ("N1  HELLO*D5C1", "E1", 0),
    ("N40 FOO*{X}", "E1", 0),
    ("N41 MOVE X=abc*{X}", "E1", 0),
    # --- E2: over-long (more than 59 bytes before LF; CRs do not count)
    (_pad("PING", "", 59), "OK", 0),
    (_pad("N1 PING", "*{C}", 59), "OK", 1),
    (_pad("PING", "", 58), "OK", 0),
    (_pad("PING", "", 60), "E2", 0),
    (_pad("N1 PING", "", 61), "E2", 0),
    (_pad("N1 PING", "*{C}", 60), "E2", 0),
    (_pad("N1 PING", "*{C}", 59) + "\r", "OK", 1),
    ("\r" + _pad("PING", "", 59) + "\r\r", "OK", 0),
    ("N12345 MOVE X=-10000000 Y=-10000000 F=250000*{C}", "OK", 12345),
    (_pad("N12345 MOVE X=-10000000 Y=-10000000 F=250000", "*{C}", 59), "OK", 12345),
    (_pad("N12345 MOVE X=-10000000 Y=-10000000 F=250000", "*{C}", 60), "E2", 0),
    (_pad("N12345 SEQ SHUT C=7 D=600000", "*{C}", 58), "OK", 12345),
    (_pad("N12345 SEQ SHUT C=7", "D=600000*{C}", 59), "OK", 12345),
    (_pad("N12345 SEQ SHUT C=7", "D=600000*{C}", 60), "E2", 0),
    (_pad("N12345 SEQ SHUT C=7", "D=600000*{C}", 61), "E2", 0),
    ("\\*200{A}", "E2", 0),
    ("\\x00" * 60, "E2", 0),
    ("N9 \\*57{X}", "E2", 0),
    # --- E4: characters
    ("N1 HEL\\x00LO", "E4", 0),
    ("PING\\x7F", "E4", 0),
    ("PING\\x80", "E4", 0),
    ("PING\\xFF", "E4", 0),
    ("N1\\tPING", "E4", 0),
    ("\\x1BPING", "E4", 0),
    ("PI?NG", "E4", 0),
    ("PING!", "E4", 0),
    ("~PING", "E4", 0),
    ("PING #1", "E4", 0),
    ("MOVE X=+5", "E4", 0),
    ('LED L="5"', "E4", 0),
    ("MOVE X=5;", "E4", 0),
    ("N3 LED L=5/2", "E4", 0),
    # --- E4: CRC suffix form
    ("N1 HELLO*D5C", "E4", 0),
    ("N1 HELLO*D5C10", "E4", 0),
    ("N1 HELLO*", "E4", 0),
    ("N1 HELLO*GGGG", "E4", 0),
    ("N1 HELLO**D5C1", "E4", 0),
    ("N1 HELLO*D5C1*D5C1", "E4", 0),
    ("N1 HELLO*D5 C1", "E4", 0),
    ("N1 HELLO*-5C1", "E4", 0),
    # --- E4: ids (0, 65536, -1, abc, leading zero, missing verb)
    ("N0 PING", "E4", 0),
    ("N0 PING*{C}", "E4", 0),
    ("N65536 PING", "E4", 0),
    ("N65536 PING*{C}", "E4", 0),
    ("N99999 PING", "E4", 0),
    ("N100000 PING", "E4", 0),
    ("N-1 PING", "E4", 0),
    ("Nabc PING", "E4", 0),
    ("N PING", "E4", 0),
    ("N01 PING", "E4", 0),
    ("N1a PING", "E4", 0),
    ("N1.5 PING", "E4", 0),
    ("N5", "E4", 0),
    ("N5*{C}", "E4", 0),
    ("NOPE", "E4", 0),
    ("   ", "E4", 0),
    ("*{C}", "E4", 0),
    # --- E4: a line with an id must carry a CRC (a lost `*` must not merge
    # the CRC digits into a value: "N5 MOVE X=0*1234" would become X=01234)
    ("N5 MOVE X=01234", "E4", 0),
    ("N5 PING", "E4", 0),
    ("n5 ping", "E4", 0),
    ("N65535 STOP", "E4", 0),
    ("N7 SEQ RUN", "E4", 0),
    ("N8 FOO", "E4", 0),
    ("N9 LED L=999", "E4", 0),
    # --- E4: grammar of verb and arguments
    ("=5", "E4", 0),
    ("N6 X=5*{C}", "E4", 0),
    ("MOVE =5", "E4", 0),
    ("N7 MOVE X=1=2*{C}", "E4", 0),
    ("MOVE X.Y=1", "E4", 0),
    ("PING,", "E4", 0),
    ("P-ING", "E4", 0),
    ("MOVE 1.5", "E4", 0),
    ("SEQ -", "E4", 0),
    # --- E3: unknown command (id kept)
    ("FOO", "E3", 0),
    ("N30 FOO*{C}", "E3", 30),
    ("N31 MOVEX X=1*{C}", "E3", 31),
    ("HELL", "E3", 0),
    ("N32 HELLOO*{C}", "E3", 32),
    ("1PING", "E3", 0),
    ("N5 N6 PING*{C}", "E3", 5),
    ("FOO X=abc", "E3", 0),
    ("N33 _*{C}", "E3", 33),
    # a line cut in two by a stray LF (PROTOCOL.md 5): head E4, tail an id-less verb
    ("N7 LED L=3*8", "E4", 0),
    ("95", "E3", 0),
    ("RESET", "E3", 0),
    # --- E7: argument the command does not take (unknown key, bare word, repeat)
    ("HELLO X=1", "E7", 0),
    ("N34 PING PING*{C}", "E7", 34),
    ("STATUS ALL", "E7", 0),
    ("DIST X=1", "E7", 0),
    ("CLEAR A=1", "E7", 0),
    ("STOP NOW", "E7", 0),
    ("HOME X=1", "E7", 0),
    ("HOME XYP", "E7", 0),
    ("HOME AXES=X AXES=Y", "E7", 0),
    ("N35 MOVE Z=1*{C}", "E7", 35),
    ("MOVE X=1 X=2", "E7", 0),
    ("MOVE FAST X=1", "E7", 0),
    ("MOVE Q=1 X=abc", "E7", 0),
    ("POL A=0 B=1", "E7", 0),
    ("POL DEG=45", "E7", 0),
    ("LED LEVEL=5", "E7", 0),
    ("PROJ ON=1 ON=0", "E7", 0),
    ("SHUT Q=1 C=9", "E7", 0),
    ("TRIG C=1 T=5", "E7", 0),
    ("N36 SEQ BOGUS*{C}", "E7", 36),
    ("SEQ X=1", "E7", 0),
    ("SEQ CLR X=1", "E7", 0),
    ("SEQ RUN RUN", "E7", 0),
    ("SEQ MOVE X=1", "E7", 0),
    ("SEQ HOME", "E7", 0),
    ("SEQ POL A=0 L=1", "E7", 0),
    ("SEQ WAIT D=5 D=6", "E7", 0),
    ("CFG K=VMAX K=ACCEL", "E7", 0),
    ("CFG X=1", "E7", 0),
    ("HB T=100 X=1", "E7", 0),
    # --- E5: missing argument
    ("N37 MOVE*{C}", "E5", 37),
    ("MOVE F=2000", "E5", 0),
    ("POL", "E5", 0),
    ("LED", "E5", 0),
    ("PROJ", "E5", 0),
    ("SHUT", "E5", 0),
    ("SHUT C=4", "E5", 0),
    ("SHUT D=5", "E5", 0),
    ("TRIG", "E5", 0),
    ("TRIG D=100", "E5", 0),
    ("N38 SEQ*{C}", "E5", 38),
    ("SEQ POL", "E5", 0),
    ("SEQ LED", "E5", 0),
    ("SEQ PROJ", "E5", 0),
    ("SEQ SHUT C=4", "E5", 0),
    ("SEQ TRIG", "E5", 0),
    ("SEQ WAIT", "E5", 0),
    ("CFG", "E5", 0),
    ("CFG V=5", "E5", 0),
    ("HB", "E5", 0),
    # --- E6: bad value, at and around every range boundary
    ("HOME AXES=", "E6", 0),
    ("HOME AXES=XX", "E6", 0),
    ("HOME AXES=Z", "E6", 0),
    ("HOME AXES=XYPX", "E6", 0),
    ("HOME AXES=1", "E6", 0),
    ("MOVE X=10000001", "E6", 0),
    ("MOVE X=-10000001", "E6", 0),
    ("MOVE Y=99999999999999999999", "E6", 0),
    ("N39 MOVE X=1.5*{C}", "E6", 39),
    ("MOVE X=abc", "E6", 0),
    ("MOVE X=", "E6", 0),
    ("MOVE X=--5", "E6", 0),
    ("MOVE X=5-", "E6", 0),
    ("MOVE X=1,000", "E6", 0),
    ("MOVE X=1 F=999", "E6", 0),
    ("MOVE X=1 F=250001", "E6", 0),
    ("MOVE X=1 F=0", "E6", 0),
    ("MOVE X=1 F=-1000", "E6", 0),
    ("MOVE X=abc Q=1", "E6", 0),
    ("POL A=360", "E6", 0),
    ("POL A=360.000", "E6", 0),
    ("POL A=-0.001", "E6", 0),
    ("POL A=-90", "E6", 0),
    ("POL A=1.2345", "E6", 0),
    ("POL A=359.9999", "E6", 0),
    ("POL A=1.", "E6", 0),
    ("POL A=.5", "E6", 0),
    ("POL A=NINETY", "E6", 0),
    ("POL A=1E2", "E6", 0),
    ("LED L=256", "E6", 0),
    ("LED L=-1", "E6", 0),
    ("LED L=0.5", "E6", 0),
    ("PROJ ON=2", "E6", 0),
    ("PROJ ON=-1", "E6", 0),
    ("PROJ ON=YES", "E6", 0),
    ("SHUT C=0 D=5", "E6", 0),
    ("SHUT C=8 D=5", "E6", 0),
    ("SHUT C=4 D=0", "E6", 0),
    ("SHUT C=4 D=600001", "E6", 0),
    ("SHUT C=9", "E6", 0),
    ("TRIG C=1 D=0", "E6", 0),
    ("TRIG C=1 D=600001", "E6", 0),
    ("TRIG C=0", "E6", 0),
    ("SEQ POL A=360", "E6", 0),
    ("SEQ LED L=256", "E6", 0),
    ("SEQ PROJ ON=2", "E6", 0),
    ("SEQ SHUT C=8 D=5", "E6", 0),
    ("SEQ SHUT C=4 D=0", "E6", 0),
    ("SEQ TRIG C=1 D=600001", "E6", 0),
    ("SEQ WAIT D=0", "E6", 0),
    ("SEQ WAIT D=600001", "E6", 0),
    ("CFG K=BOGUS", "E6", 0),
    ("CFG K=BOGUS V=5", "E6", 0),
    ("CFG K=", "E6", 0),
    ("CFG K=SOFT_X V=999", "E6", 0),
    ("CFG K=SOFT_X V=2000001", "E6", 0),
    ("CFG K=SOFT_Y V=999", "E6", 0),
    ("CFG K=VMAX V=999", "E6", 0),
    ("CFG K=VMAX V=250001", "E6", 0),
    ("CFG K=ACCEL V=9999", "E6", 0),
    ("CFG K=ACCEL V=5000001", "E6", 0),
    ("CFG K=SETTLE V=-1", "E6", 0),
    ("CFG K=SETTLE V=10001", "E6", 0),
    ("CFG K=LED_MAX V=0", "E6", 0),
    ("CFG K=LED_MAX V=600001", "E6", 0),
    ("CFG K=PROJ_MAX V=0", "E6", 0),
    ("CFG K=PROJ_MAX V=600001", "E6", 0),
    ("CFG K=SHUT_MAX V=0", "E6", 0),
    ("CFG K=SHUT_MAX V=600001", "E6", 0),
    ("N42 CFG K=VMAX V=ABC*{C}", "E6", 42),
    ("CFG K=VMAX V=1.5", "E6", 0),
    ("CFG V=500 K=VMAX", "E6", 0),
    ("HB T=1", "E6", 0),
    ("HB T=99", "E6", 0),
    ("N43 HB T=60001*{C}", "E6", 43),
    ("HB T=-1", "E6", 0),
]


def host_records() -> list[str]:
    """The generated records of ``host_lines.tsv``; raises if the codec disagrees."""
    records = []
    for template, verdict, want_id in HOST_CASES:
        from protocol.vector_files import unescape

        line = _fill(unescape(template).decode("latin-1"))
        try:
            request = parse_host_line(line)
            got = ("OK", request.id, request.verb, " ".join(request.args) or "-")
        except LineError as exc:
            got = (f"E{exc.code}", exc.id, "-", "-")
        if got[:2] != (verdict, want_id):
            raise SystemExit(
                f"codec disagrees on {line!r}: wants {verdict} id {want_id}, got {got}"
            )
        records.append("\t".join([escape(line), verdict, str(got[1]), got[2], got[3]]))
    return records


_CAPS = "XY,POL,LED,PROJ,CAM3,DIST2,SEQ24,HB,CRC"
_CMDS = "HELLO,PING,STATUS,HOME,MOVE,POL,LED,PROJ,SHUT,TRIG,DIST,SEQ,CFG,HB,CLEAR,STOP"

DEVICE_GOOD: list[DeviceMessage] = [
    Reply("ok", 1, 0, {"fw": "0.1.0", "proto": "1", "build": "G1A2B3C", "boot": "7",
                       "reset": "POR", "board": "MEGA2560", "caps": _CAPS, "cmds": _CMDS}),
    Reply("ok", 7),
    Reply("ok", 0),
    Reply("ok", 65535),
    Reply("ok", 2, 0, {"x": "150000", "y": "80000"}),
    Reply("ok", 9, 0, {"x": "0", "y": "0", "pol": "0", "homed": "XYP"}),
    Reply("ok", 8, 0, {"state": "IDLE", "x": "0", "y": "0", "pol": "0", "homed": "-", "led": "0",
                       "proj": "0", "cam": "0", "estop": "0", "alarm": "0", "hb": "0"}),
    Reply("ok", 21, 0, {"n": "9", "led_ms": "2000", "proj_ms": "0"}),
    Reply("ok", 24, 0, {"k": "soft_x", "v": "1000"}),
    Reply("ok", 19, 0, {"d1": "400000", "d2": "401250", "a1": "512", "a2": "514"}),
    Reply("err", 0, 1),
    Reply("err", 0, 2),
    Reply("err", 30, 3),
    Reply("err", 0, 4),
    Reply("err", 37, 5),
    Reply("err", 39, 6),
    Reply("err", 35, 7),
    Reply("err", 44, 8),
    Reply("err", 45, 9),
    Reply("err", 46, 10, {"axis": "X"}),
    Reply("err", 47, 11),
    Reply("err", 48, 12, {"x": "1250", "y": "80000"}),
    Reply("err", 49, 13, {"axis": "Y"}),
    Reply("err", 50, 14, {"n": "24"}),
    Reply("err", 0, 15),
    Reply("err", 51, 16),
    Reply("err", 52, 17, {"axis": "X"}),
    Keepalive(2, 123456, {"state": "MOVING", "x": "1250", "y": "600"}),
    Keepalive(21, 18446744073709551615, {"state": "HOLD"}),
    Keepalive(0, 0),
    Event(1, 0, "BOOT", {"boot": "7", "reset": "POR"}),
    Event(2, 5000123, "STEP", {"i": "0", "op": "POL", "req": "21"}),
    Event(3, 5100000, "LIGHT", {"src": "LED", "level": "255", "why": "SEQ"}),
    Event(4, 5100010, "SHUT", {"cam": "4", "on": "1"}),
    Event(5, 6100010, "LIGHT", {"src": "CAM", "level": "0", "why": "TIMEOUT"}),
    Event(6, 6200000, "POL", {"a": "90000"}),
    Event(65535, 7, "HOLD"),
    Alarm(7, 9000000, 1),
    Alarm(8, 9000001, 2, {"hb": "2000"}),
    Alarm(9, 9000002, 3, {"axis": "Y"}),
    Status(0, {"state": "IDLE"}),
    Status(42, {"state": "HOMING", "x": "0", "y": "0", "pol": "137000", "homed": "-", "led": "0",
                "proj": "0", "cam": "0", "estop": "0", "alarm": "0", "hb": "2000"}),
    Status(5, {"state": "ALARM", "alarm": "1", "estop": "1"}),
]  # fmt: skip


def _device_fields(msg: DeviceMessage) -> str:
    """The fields column: structural values first (id, code, seq, t, name), then the rest."""
    head: list[tuple[str, object]]
    if isinstance(msg, Reply):
        head = [("id", msg.id), ("code", msg.code)] if msg.kind == "err" else [("id", msg.id)]
    elif isinstance(msg, Keepalive):
        head = [("id", msg.id), ("t", msg.t_us)]
    elif isinstance(msg, Event):
        head = [("seq", msg.seq), ("t", msg.t_us), ("name", msg.name)]
    elif isinstance(msg, Alarm):
        head = [("seq", msg.seq), ("t", msg.t_us), ("code", msg.code)]
    else:
        head = [("t", msg.t_us)]
    return " ".join([f"{k}={v}" for k, v in head] + [f"{k}={v}" for k, v in msg.fields.items()])


def _kind(msg: DeviceMessage) -> str:
    if isinstance(msg, Reply):
        return msg.kind
    return {Keepalive: "ka", Event: "ev", Alarm: "al", Status: "st"}[type(msg)]


# Lines a host must reject (templates as for host lines).
DEVICE_BAD: list[str] = [
    "ok N1*0000",
    "ok N1*{X}",
    "ok N1",
    "ok N1*",
    "ok N1*12345",
    "ok N1*12G4",
    "OK N1*{C}",
    "Ok N1*{C}",
    "xx N1*{C}",
    "ok*{C}",
    "ok  N1*{C}",
    "ok N1 *{C}",
    " ok N1*{C}",
    "ok N65536*{C}",
    "ok N01*{C}",
    "ok N-1*{C}",
    "ok 1*{C}",
    "ok N1 X=1*{C}",
    "ok N1 x*{C}",
    "ok N1 x=*{C}",
    "ok N1 x=1 x=2*{C}",
    "ok N1 x=1=2*{C}",
    "ok N1 x=a?b*{C}",
    "ok N1 x=a!*{C}",
    "ok N1 x=~*{C}",
    "ok N1 x=\\x01*{C}",
    "ok N1 x=\\xC3\\xA9*{C}",
    "err N1*{C}",
    "err N1 E0*{C}",
    "err N1 3*{C}",
    "err N1 E03*{C}",
    "err E3 N1*{C}",
    "ka N1*{C}",
    "ka N1 t=-1*{C}",
    "ka N1 t=01*{C}",
    "ka N1 t=18446744073709551616*{C}",
    "ka t=5 N1*{C}",
    "ev 0 t=1 BOOT*{C}",
    "ev 65536 t=1 BOOT*{C}",
    "ev 1 t=1 boot*{C}",
    "ev 1 t=1*{C}",
    "ev 1 BOOT t=1*{C}",
    "ev N1 t=1 BOOT*{C}",
    "al 1 t=1 A0*{C}",
    "al 1 t=1 1*{C}",
    "al 1 t=1*{C}",
    "st*{C}",
    "st state=IDLE*{C}",
    "st t=x*{C}",
    "",
    "*{C}",
    "ok N1 pad=\\*225{x}*{C}",
    "ok N1 pad=\\*300{x}*{C}",
]


def device_records() -> list[str]:
    """The records of ``device_lines.tsv``; raises if the codec disagrees."""
    from protocol.vector_files import unescape

    records = []
    for msg in DEVICE_GOOD:
        line = encode_device_message(msg)[:-1]
        if parse_device_line(line) != msg:
            raise SystemExit(f"round trip failed for {line!r}")
        records.append("\t".join([escape(line), _kind(msg), _device_fields(msg)]))
    # The longest allowed device line: 239 bytes before the LF.
    body_len = 239 - 5
    pad = "x" * (body_len - len("ok N1 pad="))
    longest = Reply("ok", 1, 0, {"pad": pad})
    line = encode_device_message(longest)[:-1]
    assert len(line) == 239
    records.append("\t".join([escape(line), "ok", _device_fields(longest)]))
    for template in DEVICE_BAD:
        line = _fill(unescape(template).decode("latin-1"))
        try:
            parse_device_line(line)
        except DeviceLineError:
            records.append("\t".join([escape(line), "BAD", "-"]))
            continue
        raise SystemExit(f"codec accepts a line meant to be bad: {line!r}")
    return records


def _kept_tail(path: Path) -> list[str]:
    if not path.exists():
        return []
    lines = path.read_text(encoding="ascii").split("\n")
    if KEEP_MARKER not in lines:
        return []
    return [ln for ln in lines[lines.index(KEEP_MARKER) + 1 :] if ln]


def main(out_dir: Path) -> None:
    """Write the three vector files into ``out_dir``."""
    crc_lines = ["# input<TAB>crc (CRC-16/CCITT-FALSE); generated by protocol/make_vectors.py"]
    assert crc16_ccitt_false(b"123456789") == CHECK_VALUE
    crc_lines += [f"{escape(d)}\t{crc16_ccitt_false(d):04X}" for d in CRC_INPUTS]
    (out_dir / "crc.tsv").write_text("\n".join(crc_lines) + "\n", encoding="ascii")

    host_path = out_dir / "host_lines.tsv"
    tail = _kept_tail(host_path)
    host = [
        "# line<TAB>verdict<TAB>id<TAB>verb<TAB>args; generated by protocol/make_vectors.py",
        "# The verdict order is PROTOCOL.md 2.3; lines are given without their LF.",
        *host_records(),
        KEEP_MARKER,
        *tail,
    ]
    host_path.write_text("\n".join(host) + "\n", encoding="ascii")

    device = [
        "# line<TAB>kind<TAB>fields; generated by protocol/make_vectors.py",
        *device_records(),
    ]
    (out_dir / "device_lines.tsv").write_text("\n".join(device) + "\n", encoding="ascii")
    print(f"wrote {len(crc_lines) - 1} CRC, {len(host) - 4} host, {len(device) - 1} device vectors")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "vectors")
