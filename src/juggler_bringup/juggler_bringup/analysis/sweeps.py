"""Run a list of independent tasks serially, on local worker processes or on a Dask cluster.

Sweeps that cannot use a closed form (servo-tracked basins, Monte-Carlo runs over seeds)
are lists of independent tasks ``function(*task)``: module-level functions and picklable
arguments whose result depends only on the arguments (every random generator is seeded from
them). :func:`run_tasks` returns the results in the tasks' order whatever runs them, so a
parallel run gives exactly the serial run's results:

- ``workers`` ≤ 1 and no ``scheduler``: here, one after the other;
- ``workers`` = N > 1: a pool of N local processes (``concurrent.futures``, forked where
  the platform can, else spawned);
- ``scheduler`` = ADDRESS: the tasks go to the Dask distributed scheduler at ADDRESS
  (``tcp://host:8786``), which hands them to its workers (``dask worker ADDRESS`` on each
  machine, with this project installed).
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from juggler_core.errors import ParameterError

#: Seconds to wait for a Dask scheduler to answer before giving up.
CONNECT_TIMEOUT = 5.0


def check(workers: int, scheduler: str | None) -> None:
    """Refuse a bad ``--workers`` / ``--scheduler`` pair (one-line errors, exit 2).

    Raises:
        ParameterError: ``workers`` < 1 or more than 256, or both given.
    """
    if not 1 <= workers <= 256:
        raise ParameterError("workers", "must be between 1 and 256")
    if scheduler is not None and workers > 1:
        raise ParameterError("workers", "give --workers or --scheduler, not both")
    if scheduler is not None and not scheduler.strip():
        raise ParameterError("scheduler", "must be an address such as tcp://127.0.0.1:8786")


def run_tasks(function: Callable[..., Any], tasks: Sequence[tuple[Any, ...]], workers: int = 1,
              scheduler: str | None = None,
              progress: Callable[[float], object] | None = None) -> list[Any]:
    """``[function(*task) for task in tasks]``, in order, on whatever runs them.

    ``progress(1)`` is called as each task finishes (in any order).

    Raises:
        ParameterError: a scheduler that cannot be reached (names ``scheduler``).
    """
    check(workers, scheduler)
    if scheduler is not None:
        return _on_dask(function, tasks, scheduler, progress)
    if workers <= 1 or len(tasks) <= 1:
        results = []
        for task in tasks:
            results.append(function(*task))
            if progress is not None:
                progress(1)
        return results
    results: list[Any] = [None] * len(tasks)
    # fork where there is one: the workers start with this process's modules imported (a
    # spawned worker imports the project again, seconds each on a loaded machine)
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=context) as pool:
        futures = {pool.submit(function, *task): i for i, task in enumerate(tasks)}
        for future in as_completed(futures):
            results[futures[future]] = future.result()
            if progress is not None:
                progress(1)
    return results


def _on_dask(function: Callable[..., Any], tasks: Sequence[tuple[Any, ...]], address: str,
             progress: Callable[[float], object] | None) -> list[Any]:
    from distributed import Client
    from distributed import as_completed as dask_completed

    try:
        client = Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as error:
        raise ParameterError("scheduler", f"cannot reach the Dask scheduler at {address}: "
                             f"{error}") from None
    try:
        futures = [client.submit(function, *task, pure=False) for task in tasks]
        index = {future.key: i for i, future in enumerate(futures)}
        results: list[Any] = [None] * len(tasks)
        for future in dask_completed(futures, loop=client.loop):
            results[index[future.key]] = future.result()
            if progress is not None:
                progress(1)
        return results
    finally:
        client.close()


def chunks(count: int, pieces: int) -> list[range]:
    """``range(count)`` cut into about ``pieces`` consecutive ranges (none empty)."""
    pieces = max(1, min(pieces, count))
    size, extra = divmod(count, pieces)
    out, start = [], 0
    for i in range(pieces):
        stop = start + size + (1 if i < extra else 0)
        out.append(range(start, stop))
        start = stop
    return out
