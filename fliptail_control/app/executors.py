"""The executor a study runs its chunks on: local processes, or a Dask distributed cluster's client (``--workers``,
``--scheduler``, ``--scheduler-timeout`` of ``fliptail robustness`` and ``fliptail compare``). Light: the command line
imports it for its defaults."""

from __future__ import annotations

import os
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager

from fliptail_sim.validation import ConfigError, in_range, integer

#: Wall seconds a Dask client tries to reach its scheduler before the command is refused (--scheduler-timeout).
SCHEDULER_TIMEOUT = 20.0


@contextmanager
def executor_for(scheduler: str | None, workers: int | None,
                 scheduler_timeout: float = SCHEDULER_TIMEOUT) -> Iterator[Executor]:
    """Local processes by default; with ``scheduler`` (``tcp://HOST:PORT``) a Dask distributed client's executor,
    refused if the scheduler does not answer within ``scheduler_timeout`` wall seconds."""
    if scheduler:
        wait = in_range("--scheduler-timeout", scheduler_timeout, 0.1, 3600.0, "s", ConfigError)
        try:
            from distributed import Client
        except ImportError:
            raise ConfigError("--scheduler needs Dask distributed: pip install 'distributed'") from None
        try:
            client = Client(scheduler, timeout=f"{wait}s")
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"no Dask scheduler answers at {scheduler}: {exc}") from None
        try:
            yield client.get_executor()
        finally:
            client.close()
        return
    count = integer("--workers", workers if workers is not None else (os.cpu_count() or 1), 1, 1024, ConfigError)
    with ProcessPoolExecutor(max_workers=count) as ex:
        yield ex
