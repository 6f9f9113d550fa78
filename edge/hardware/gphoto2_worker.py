"""Child process of ``Gphoto2Camera``: wait for one new file on a camera and download it.

Prints ``{"path": ...}`` on success; any failure exits non-zero with a message
on stderr. The parent kills this process if it takes too long.
UNTESTED here: no camera is attached to the test machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    p = argparse.ArgumentParser()
    p.add_argument("--port", required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--timeout", type=float, required=True)
    a = p.parse_args(argv)
    try:
        import gphoto2 as gp
    except ImportError:
        print("python-gphoto2 is not installed (pip install 'paintscan[camera]')", file=sys.stderr)
        return 3
    camera = gp.Camera()
    ports = gp.PortInfoList()
    ports.load()
    camera.set_port_info(ports[ports.lookup_path(a.port)])
    camera.init()
    try:
        deadline = time.monotonic() + a.timeout
        while time.monotonic() < deadline:
            kind, data = camera.wait_for_event(200)
            if kind == gp.GP_EVENT_FILE_ADDED:
                suffix = Path(data.name).suffix
                dest = a.out.with_suffix(suffix)
                f = camera.file_get(data.folder, data.name, gp.GP_FILE_TYPE_NORMAL)
                f.save(str(dest))
                camera.file_delete(data.folder, data.name)
                print(json.dumps({"path": str(dest)}))
                return 0
        print(f"no new file on {a.port} within {a.timeout} s", file=sys.stderr)
        return 4
    finally:
        camera.exit()


if __name__ == "__main__":
    sys.exit(main())
