"""Child process of ``Gphoto2Camera``: one camera session, every new file downloaded in turn.

The camera is opened once (gphoto2 claims the USB device, so one process per
camera) and stays open while the scan runs. Each file the camera adds (one per
exposure on the shutter cable) is saved into ``--out-dir`` and deleted from the
card. Standard output carries one JSON object per line:

- ``{"ready": true}`` once the camera is open;
- ``{"file": PATH}`` per frame, in the order the camera wrote them;
- ``{"error": TEXT}`` before a non-zero exit.

The worker exits when its standard input reaches end of file (the service
closed it, or died), so no session outlives the service.
UNTESTED against a camera here: none is attached to the test machine. The
parent's side of this protocol is tested with a SIMULATED worker
(``tests/edge/simulated_gphoto2_worker.py``).
"""

from __future__ import annotations

import argparse
import json
import select
import sys
from pathlib import Path
from typing import Any

#: How long one wait for a camera event lasts, ms (also how often stdin is polled).
EVENT_WAIT_MS = 200


def say(**message: Any) -> None:
    """One protocol line on stdout."""
    print(json.dumps(message), flush=True)


def stdin_closed() -> bool:
    """True once the parent has closed our stdin (never blocks)."""
    ready, _, _ = select.select([sys.stdin], [], [], 0)
    return bool(ready) and sys.stdin.readline() == ""


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    p = argparse.ArgumentParser()
    p.add_argument("--port", required=True)
    p.add_argument("--out-dir", type=Path, required=True)
    a = p.parse_args(argv)
    try:
        import gphoto2 as gp
    except ImportError:
        say(error="python-gphoto2 is not installed (pip install 'paintscan[camera]')")
        return 3
    try:
        camera = gp.Camera()
        ports = gp.PortInfoList()
        ports.load()
        camera.set_port_info(ports[ports.lookup_path(a.port)])
        camera.init()
    except gp.GPhoto2Error as exc:
        say(error=f"cannot open the camera on {a.port}: {exc}")
        return 4
    n = 0
    try:
        say(ready=True)
        while not stdin_closed():
            kind, data = camera.wait_for_event(EVENT_WAIT_MS)
            if kind != gp.GP_EVENT_FILE_ADDED:
                continue
            n += 1
            dest = a.out_dir / f"{n:06d}{Path(data.name).suffix}"
            f = camera.file_get(data.folder, data.name, gp.GP_FILE_TYPE_NORMAL)
            f.save(str(dest))
            camera.file_delete(data.folder, data.name)
            say(file=str(dest))
        return 0
    except gp.GPhoto2Error as exc:
        say(error=f"camera on {a.port}: {exc}")
        return 5
    finally:
        camera.exit()


if __name__ == "__main__":
    sys.exit(main())
