"""Run task lists in-process or on a Dask cluster (local processes by default)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol


class Executor(Protocol):
    """Runs ``fn(**kwargs)`` for each kwargs dict and returns the results in order."""

    def map(self, fn: Callable[..., Any], calls: list[dict[str, Any]]) -> list[Any]:
        """Results of ``fn(**c)`` for every ``c`` in ``calls``, in order."""
        ...


class InlineExecutor:
    """Runs every task in this process, one after the other."""

    def map(self, fn: Callable[..., Any], calls: list[dict[str, Any]]) -> list[Any]:
        """Results of ``fn(**c)`` for every ``c``."""
        return [fn(**c) for c in calls]


class DaskExecutor:
    """Runs tasks on a ``distributed.Client`` (a LocalCluster or a remote scheduler)."""

    def __init__(self, client: Any) -> None:
        self.client = client

    def map(self, fn: Callable[..., Any], calls: list[dict[str, Any]]) -> list[Any]:
        """Submit every call, then gather the results in order."""
        futures = [self.client.submit(fn, pure=False, **c) for c in calls]
        return list(self.client.gather(futures))


def start_client(
    *, scheduler: str | None, workers: int, memory_limit: str = "auto", threads: bool = False
) -> Any:
    """A Dask client: connect to ``scheduler`` or start a LocalCluster of ``workers``.

    By default each local worker is a process with one thread: the tasks mix
    numpy (which releases the GIL) with Python-level loops over TIFF tiles and
    windows (which do not). ``threads=True`` starts one process with
    ``workers`` threads instead (compared in bench/stitch_sunflowers.py).
    """
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler)
    cluster = LocalCluster(
        n_workers=1 if threads else workers,
        threads_per_worker=workers if threads else 1,
        processes=not threads,
        memory_limit=memory_limit,
        dashboard_address=None,
    )
    return Client(cluster)
