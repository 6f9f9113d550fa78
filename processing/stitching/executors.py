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


def start_client(*, scheduler: str | None, workers: int, memory_limit: str = "auto") -> Any:
    """A Dask client: connect to ``scheduler`` or start a LocalCluster of ``workers`` processes.

    Each local worker has one thread: the tasks are numpy-bound and a second
    thread per process would only contend for the same memory bandwidth.
    """
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler)
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        memory_limit=memory_limit,
        dashboard_address=None,
    )
    return Client(cluster)
