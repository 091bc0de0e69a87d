"""Where chunks run: in this process, a local Dask cluster (``--workers``) or a Dask
scheduler (``--scheduler tcp://HOST:PORT``), one task per chunk of samples.

:func:`open_executor` connects before anything is written, so an unreachable scheduler is a
UserError with nothing on disk. The executor yields each finished chunk's result as it
arrives (:meth:`Executor.results`); a Ctrl-C cancels the tasks still queued.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from tiltquad_px4.errors import UserError

__all__ = ["CONNECT_TIMEOUT_S", "Executor", "check_address", "open_executor"]

#: how long to wait for a scheduler to answer, s
CONNECT_TIMEOUT_S = 10.0


def check_address(address: str) -> str:
    """A Dask scheduler address ``tcp://HOST:PORT`` (or ``tls://``), else UserError."""
    m = re.match(r"^(tcp|tls)://([A-Za-z0-9_.\-]+|\[[0-9a-fA-F:]+\]):(\d{1,5})$", address)
    if not m or not 0 < int(m.group(3)) < 65536:
        raise UserError(f"--scheduler: {address!r} is not a scheduler address "
                        "tcp://HOST:PORT")
    return address


@dataclass
class Executor:
    """Runs ``fn(chunk)`` for every chunk: in this process (``client`` None) or on Dask."""

    client: Any = None
    cluster: Any = None
    where: str = "this process"
    _futures: list = field(default_factory=list)

    def results(self, fn: Callable[[Any], Any], chunks: list) -> Iterator[Any]:
        """Each chunk's ``fn(chunk)`` as it finishes (in order of completion on Dask)."""
        if self.client is None:
            for c in chunks:
                yield fn(c)
            return
        from dask.distributed import as_completed

        self._futures = self.client.map(fn, chunks, pure=False)
        for fut in as_completed(self._futures):
            yield fut.result()

    def close(self) -> None:
        """Cancel what is queued; close the client and a local cluster."""
        if self.client is not None:
            try:
                if self._futures:
                    self.client.cancel(self._futures)
            finally:
                self.client.close()
                if self.cluster is not None:
                    self.cluster.close()


def open_executor(scheduler: str | None, workers: int | None) -> Executor:
    """The executor of ``--scheduler``/``--workers``; UserError when the scheduler does not
    answer within CONNECT_TIMEOUT_S."""
    if scheduler is None and not workers:
        return Executor()
    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        check_address(scheduler)
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise UserError(f"--scheduler {scheduler}: cannot reach the Dask scheduler "
                            f"({type(exc).__name__}: {exc})") from None
        n = len(client.scheduler_info().get("workers", {}))
        return Executor(client, None, f"the Dask scheduler at {scheduler} ({n} workers)")
    cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None)
    return Executor(Client(cluster), cluster, f"a local Dask cluster of {workers} processes")
