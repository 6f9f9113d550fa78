"""kill -9 soak: kill ``paintscan scan`` at random moments, resume, and check the archive.

Each trial starts ``paintscan scan`` (``--resume`` after the first) as a child
process against one Python twin (SIMULATED controller, accelerated) and sends
SIGKILL after a random delay; start-up, homing, moves, exposures, downloads and
writes are all hit. After the last trial a final resume must finish the scan,
``check_archive`` must pass, every tile must be present exactly once, and no
``.partial`` leftovers may count. When a scan finishes before its kill, the next
trial starts a new scan. Prints one row per trial and the outcome table.

Usage: ``.venv/bin/python bench/kill9_soak.py [--trials 20] [--seed 1]``
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from edge.emulator.twin import TwinDevice  # noqa: E402
from edge.journal import Journal  # noqa: E402
from processing.archive.validate import check_archive, is_clean  # noqa: E402

SPEED = 20.0


def config(folder: Path, port: str) -> str:
    """A 3 x 2 tile SIMULATED scan at the tiny preset."""
    return f"""
[rig]
preset = "tiny"
[device]
port = "{port}"
time_scale = {SPEED}
reconnect_attempts = 40
reconnect_wait_s = 0.25
[painting]
name = "soak"
width_mm = 430
height_mm = 170
origin_x_mm = 100
origin_y_mm = 100
[output]
folder = "{folder}"
"""


def last_event(folder: Path) -> str:
    """The last event in the scan log (what the process was doing when killed)."""
    path = folder / "logs" / "scan.jsonl"
    if not path.exists():
        return "before the log"
    for line in reversed(path.read_text().splitlines()):
        try:
            return str(json.loads(line)["event"])
        except ValueError:
            continue
    return "before the log"


def tiles_done(folder: Path) -> int:
    """Complete tile folders (``.partial`` excluded)."""
    tiles = folder / "tiles"
    return sum(1 for p in tiles.iterdir() if p.name != ".partial") if tiles.exists() else 0


def verdict(folder: Path, n_tiles: int) -> str:
    """``complete`` when the archive is clean and holds every tile exactly once."""
    problems = [p for p in check_archive(folder) if p.severity == "error"]
    with Journal(folder / "journal.sqlite") as j:
        rows = j.tiles()
    if not is_clean(problems) or tiles_done(folder) != n_tiles or len(rows) != n_tiles:
        return f"BROKEN: {[str(p) for p in problems[:3]]}"
    if any(r.state != "done" for r in rows):
        return "BROKEN: journal has tiles not done"
    return "complete"


def run(cfg: Path, *more: str) -> subprocess.Popen[bytes]:
    """Start ``paintscan scan`` as a child."""
    cmd = [sys.executable, "-c", "from edge.cli import main; main()", "scan", str(cfg), *more]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )


def main() -> None:
    """Run the trials and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    outcomes: Counter[str] = Counter()
    finals: list[str] = []
    with tempfile.TemporaryDirectory(prefix="kill9-") as tmp_name:
        tmp = Path(tmp_name)
        (tmp / "twin").mkdir()
        with TwinDevice(speed=SPEED, workdir=tmp / "twin") as twin:
            scan_no, fresh = 0, True
            cfg = tmp / "scan0.toml"
            cfg.write_text(config(tmp / "scan0", twin.port))
            print(
                f"{'trial':>5} {'scan':>4} {'kill after s':>12} {'killed during':<18} "
                f"{'tiles before':>12} {'tiles after':>11}"
            )
            t_start = time.monotonic()
            for trial in range(1, a.trials + 1):
                folder = tmp / f"scan{scan_no}"
                before = tiles_done(folder) if folder.exists() else 0
                proc = run(cfg, *([] if fresh else ["--resume"]))
                delay = rng.uniform(0.3, 7.0)
                try:
                    rc = proc.wait(timeout=delay)
                except subprocess.TimeoutExpired:
                    rc = None
                    proc.send_signal(signal.SIGKILL)
                    proc.wait()
                fresh = False
                phase = "finished first" if rc is not None else last_event(folder)
                after = tiles_done(folder)
                print(f"{trial:5d} {scan_no:4d} {delay:12.2f} {phase:<18} {before:12d} {after:11d}")
                outcomes[phase if rc is None else f"finished (exit {rc})"] += 1
                if rc is not None:
                    finals.append(verdict(folder, 6))
                    scan_no, fresh = scan_no + 1, True
                    cfg = tmp / f"scan{scan_no}.toml"
                    cfg.write_text(config(tmp / f"scan{scan_no}", twin.port))
            if not fresh:
                folder = tmp / f"scan{scan_no}"
                rc = run(cfg, "--resume").wait(timeout=300)
                finals.append(verdict(folder, 6) if rc == 0 else f"BROKEN: resume exit {rc}")
        elapsed = time.monotonic() - t_start
    print("\nkilled during (last logged event) -> trials")
    for phase, n in outcomes.most_common():
        print(f"  {phase:<28} {n}")
    print(f"\nscans: {len(finals)}; final verdicts after resume: {Counter(finals)}")
    print(
        f"{a.trials} kills in {elapsed:.0f} s; lost or duplicated tiles: "
        f"{sum(v != 'complete' for v in finals)} scans broken"
    )
    if any(v != "complete" for v in finals):
        sys.exit(1)


if __name__ == "__main__":
    main()
