"""kill -9 soak: kill ``paintscan scan`` at random moments, resume, and check the archive.

Each trial starts ``paintscan scan`` (``--resume`` after the first) as a child
process against one Python twin (SIMULATED controller, accelerated) and sends
SIGKILL at a random moment (one in five during start-up); start-up, homing,
moves, exposures, downloads and writes are all hit. After the last trial a
final resume must finish the scan, ``check_archive`` must pass, every tile must
be present exactly once, and no ``.partial`` leftovers may count. When a scan
finishes before its kill, the next trial starts a new scan. Prints one row per
trial and the outcome table.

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


def rig_activity(twin: TwinDevice) -> str:
    """What the SIMULATED rig is doing, from the twin's control channel: lights on, moving."""
    on = sorted({i.src.rstrip("0123456789") for i in twin.lights().on_now()})
    a = twin.carriage()
    time.sleep(0.003)
    b = twin.carriage()
    moving = abs(a.x_um - b.x_um) + abs(a.y_um - b.y_um) + abs(a.pol_deg - b.pol_deg) > 1e-6
    parts = (["moving"] if moving else []) + on
    return "+".join(parts) if parts else "idle"


def log_lines(folder: Path) -> list[str]:
    """The scan log's lines (empty before the first run wrote any)."""
    path = folder / "logs" / "scan.jsonl"
    return path.read_text().splitlines() if path.exists() else []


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
                f"{'trial':>5} {'scan':>4} {'kill at s':>12} {'killed during (log/rig)':<30} "
                f"{'tiles before':>12} {'tiles after':>11}"
            )
            t_start = time.monotonic()
            trial = kills = 0
            while kills < a.trials:
                trial += 1
                folder = tmp / f"scan{scan_no}"
                before = tiles_done(folder) if folder.exists() else 0
                # Killed before the journal existed: the scan starts afresh.
                fresh = not (folder / "journal.sqlite").exists()
                n0 = len(log_lines(folder))
                proc = run(cfg, *([] if fresh else ["--resume"]))
                # One kill in five lands in start-up; the rest at a random moment of the scan.
                early = rng.random() < 0.2
                delay = rng.uniform(0.3, 3.0) if early else rng.uniform(0.0, 3.0)
                rc = None
                t0 = time.monotonic()
                if not early:  # wait until this run is past its imports and connected
                    while not any('"device_connected"' in ln for ln in log_lines(folder)[n0:]):
                        if proc.poll() is not None or time.monotonic() - t0 > 60:
                            break
                        time.sleep(0.01)
                try:
                    rc = proc.wait(timeout=delay)
                except subprocess.TimeoutExpired:
                    rig = rig_activity(twin)  # what the rig was doing at the kill
                    proc.send_signal(signal.SIGKILL)
                    proc.wait()
                    kills += 1
                fresh = False
                phase = "finished first" if rc is not None else f"{last_event(folder)}/{rig}"
                after = tiles_done(folder)
                print(f"{trial:5d} {scan_no:4d} {delay:12.2f} {phase:<30} {before:12d} {after:11d}")
                outcomes[phase if rc is None else f"finished (exit {rc})"] += 1
                if rc is not None:
                    finals.append(verdict(folder, 6) if rc == 0 else f"BROKEN: exit {rc}")
                    scan_no, fresh = scan_no + 1, True
                    cfg = tmp / f"scan{scan_no}.toml"
                    cfg.write_text(config(tmp / f"scan{scan_no}", twin.port))
            folder = tmp / f"scan{scan_no}"
            if (folder / "journal.sqlite").exists():
                rc = run(cfg, "--resume").wait(timeout=300)
                finals.append(verdict(folder, 6) if rc == 0 else f"BROKEN: resume exit {rc}")
        elapsed = time.monotonic() - t_start
    print("\nkilled during (last logged event / what the rig did) -> trials")
    for phase, n in outcomes.most_common():
        print(f"  {phase:<36} {n}")
    print(f"\nscans: {len(finals)}; final verdicts after resume: {Counter(finals)}")
    print(
        f"{kills} kills in {trial} trials, {elapsed:.0f} s; lost or duplicated tiles: "
        f"{sum(v != 'complete' for v in finals)} scans broken"
    )
    if any(v != "complete" for v in finals):
        sys.exit(1)


if __name__ == "__main__":
    main()
