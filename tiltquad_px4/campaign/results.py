"""results.parquet: rows written part by part as chunks finish, joined at the end.

A finished chunk goes to ``DIR/parts/part-<first sample>.parquet`` at once (written to a
temporary name, then renamed, so a part is whole or absent); :func:`join_parts` joins every
part into ``DIR/results.parquet`` sorted by sample and scenario, the columns of every
scenario together (a column a scenario does not have is null there).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

__all__ = ["PARTS", "RESULTS", "join_parts", "read_results", "write_part"]

RESULTS = "results.parquet"
PARTS = "parts"


def write_part(out: Path, rows: list[dict[str, Any]]) -> None:
    """Write ``rows`` (one chunk) as a part of the results; nothing for no rows."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not rows:
        return
    folder = out / PARTS
    folder.mkdir(parents=True, exist_ok=True)
    first = min(r["sample"] for r in rows)
    path = folder / f"part-{first:09d}.parquet"
    tmp = path.with_suffix(".tmp")
    pq.write_table(pa.Table.from_pylist(rows), tmp)
    os.replace(tmp, path)


def join_parts(out: Path) -> int:
    """Join the parts into results.parquet (the parts folder removed); the number of rows."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder = out / PARTS
    parts = sorted(folder.glob("part-*.parquet")) if folder.is_dir() else []
    if not parts:
        return 0
    table = pa.concat_tables([pq.read_table(p) for p in parts], promote_options="default")
    table = table.sort_by([("sample", "ascending"), ("scenario", "ascending")])
    tmp = out / (RESULTS + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, out / RESULTS)
    shutil.rmtree(folder, ignore_errors=True)
    return table.num_rows


def read_results(path: Path) -> list[dict[str, Any]]:
    """The rows of a results.parquet, as dicts."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()
