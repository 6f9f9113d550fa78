"""A whole device line at the end of a garbled one.

A board reset while it sends a line cuts that line without its LF, and the
first thing the restarted firmware sends (its ``BOOT`` event) is joined to
the fragment: the host's splitter sees one line whose CRC fails. The BOOT
event itself is intact at the end, and it is what tells the host that the
position, the CFG values and the heartbeat are gone, so the client takes it
from there rather than losing it with the fragment. Only a tail that is a
complete line with its own valid CRC is taken.
"""

from __future__ import annotations

from protocol.codec import DeviceLineError, parse_device_line
from protocol.messages import DeviceMessage

#: How every device line starts (PROTOCOL.md 2.2).
_KINDS = (b"ok ", b"err ", b"ka ", b"ev ", b"al ", b"st ")


def line_at_end(garbled: bytes) -> DeviceMessage | None:
    """The longest tail of ``garbled`` (after its first byte) that is a valid device line.

    Parameters
    ----------
    garbled : one line from the splitter (without LF) that failed to parse

    Returns
    -------
    The message of that tail, or None if no tail is a whole valid line.
    """
    for i in range(1, len(garbled)):
        if garbled.startswith(_KINDS, i):
            try:
                return parse_device_line(garbled[i:])
            except DeviceLineError:
                continue
    return None
