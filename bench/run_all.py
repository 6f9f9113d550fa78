"""Run every benchmark in bench/ one after another (``make bench``).

Benchmarks print their own figures and ratios; this only runs them in turn,
so that one run of the machine gives every figure. Pass names to run a subset:
``python bench/run_all.py roundtrip step_rate``.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path


def main() -> int:
    here = Path(__file__).resolve().parent
    wanted = set(sys.argv[1:])
    scripts = sorted(
        p
        for p in here.glob("*.py")
        if p.name != Path(__file__).name and not p.stem.endswith("_common")
    )
    if wanted:
        scripts = [p for p in scripts if p.stem in wanted]
    failed = []
    for script in scripts:
        print(f"=== {script.stem} ===", flush=True)
        start = time.perf_counter()
        code = subprocess.call([sys.executable, str(script)], cwd=here.parent)
        print(f"=== {script.stem}: exit {code} after {time.perf_counter() - start:.0f} s ===\n")
        if code != 0:
            failed.append(script.stem)
    if failed:
        print("failed: " + ", ".join(failed))
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
