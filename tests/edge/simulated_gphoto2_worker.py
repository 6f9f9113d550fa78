"""SIMULATED stand-in for ``edge.hardware.gphoto2_worker``: a camera card that is a folder.

Speaks the real worker's stdout protocol. The test "exposes" a frame by writing
a file into ``--card``; the worker moves each new card file, oldest first, into
``--out-dir`` and reports it, as the real worker downloads a new camera file
(files already on the card at start are not new).
Faults: ``--open-error`` (the camera does not open), ``--die-after N`` (an error
after N files), ``--hang-after N`` (stops answering after N files, like a wedged
USB stack). Exits when stdin reaches end of file, as the real worker does.
"""

from __future__ import annotations

import argparse
import json
import select
import sys
import time
from pathlib import Path


def say(**message: object) -> None:
    print(json.dumps(message), flush=True)


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--card", type=Path, required=True)
    p.add_argument("--out-dir", type=Path, required=True)
    p.add_argument("--open-error", default="")
    p.add_argument("--die-after", type=int, default=None)
    p.add_argument("--hang-after", type=int, default=None)
    a = p.parse_args()
    if a.open_error:
        say(error=a.open_error)
        return 4
    seen = set(a.card.iterdir())  # a camera reports only files added while it is open
    say(ready=True)
    n = 0
    while True:
        ready, _, _ = select.select([sys.stdin], [], [], 0.02)
        if ready and sys.stdin.readline() == "":
            return 0
        for f in sorted(set(a.card.iterdir()) - seen, key=lambda q: q.name):
            if a.hang_after is not None and n >= a.hang_after:
                while True:  # wedged: ignores everything, even stdin's end
                    time.sleep(1)
            if a.die_after is not None and n >= a.die_after:
                say(error="PTP I/O error")
                return 5
            n += 1
            dest = a.out_dir / f"{n:06d}{f.suffix}"
            f.rename(dest)
            say(file=str(dest))


if __name__ == "__main__":
    sys.exit(main())
