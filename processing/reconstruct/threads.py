"""Row strips of a tile worked on by a few threads (NumPy and OpenCV release the GIL)."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor


def run_strips(work: Callable[[int], None], starts: Iterable[int], threads: int) -> None:
    """``work(start)`` for every start, on ``threads`` threads; exceptions propagate.

    Each call must write only its own part of the outputs (disjoint rows).
    """
    if threads <= 1:
        for s in starts:
            work(s)
        return
    with ThreadPoolExecutor(max_workers=threads) as pool:
        for _ in pool.map(work, starts):
            pass
