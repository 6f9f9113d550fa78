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


def run_single_threaded(fn: Callable[..., Any], kwargs: dict[str, Any]) -> Any:
    """``fn(**kwargs)`` with BLAS limited to one thread.

    A worker is one core's worth of work; a multi-threaded BLAS in each of two
    workers would put four spinning threads on two cores (measured: 2.4x the
    CPU seconds of one process).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return fn(**kwargs)


class DaskExecutor:
    """Runs tasks on a ``distributed.Client`` (a LocalCluster or a remote scheduler)."""

    def __init__(self, client: Any) -> None:
        self.client = client

    def map(self, fn: Callable[..., Any], calls: list[dict[str, Any]]) -> list[Any]:
        """Submit every call (BLAS single-threaded), then gather the results in order."""
        futures = [self.client.submit(run_single_threaded, fn, c, pure=False) for c in calls]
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
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler)
    # Dask sets MALLOC_TRIM_THRESHOLD_ in its worker processes, which also turns
    # off glibc's adaptive mmap threshold: every numpy temporary of more than
    # 128 KiB is then mapped and unmapped afresh. Measured on the registration
    # tasks: 2.6x the CPU seconds of the same tasks without it.
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
        cluster = LocalCluster(
            n_workers=1 if threads else workers,
            threads_per_worker=workers if threads else 1,
            processes=not threads,
            memory_limit=memory_limit,
            dashboard_address=None,
        )
    return Client(cluster)
