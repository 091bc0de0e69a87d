"""Fleet log analysis on the campaign's executor: ``log report FOLDER --scheduler ADDRESS``.

Each log's report is one task on the Dask cluster (the logs and the output folder must be
at the same paths on the workers: a shared file system); the summary rows of every log go
into one table, ``DIR/summary.parquet``, beside the batch's ``index.html``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from tiltquad_px4.campaign.executor import Executor, open_executor

__all__ = ["FleetPool", "SUMMARY_TABLE", "open_fleet", "write_summary_table"]

SUMMARY_TABLE = "summary.parquet"


class FleetPool:
    """The log-report jobs on a Dask executor, shaped as ``log report``'s process pool."""

    def __init__(self, executor: Executor) -> None:
        self.executor = executor
        self.where = executor.where

    def results(self, fn: Callable[[Any], Any], jobs: list) -> Iterator[Any]:
        """Each job's ``fn(job)`` as it finishes."""
        return self.executor.results(fn, jobs)

    def shutdown(self, cancel_futures: bool = True) -> None:
        """Cancel what is queued and disconnect."""
        self.executor.close()


def open_fleet(scheduler: str) -> FleetPool:
    """Connect to the scheduler (UserError, nothing written, when it does not answer)."""
    return FleetPool(open_executor(scheduler, None))


def write_summary_table(out: Path, rows: list[dict[str, Any]]) -> Path:
    """``out/summary.parquet``: one row per log (its summary columns, ``error`` for a log
    that failed)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = sorted({k for r in rows for k in r}, key=lambda k: (k != "log", k))
    table = pa.Table.from_pylist([{k: r.get(k) for k in cols} for r in rows])
    path = out / SUMMARY_TABLE
    tmp = path.with_suffix(".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path
