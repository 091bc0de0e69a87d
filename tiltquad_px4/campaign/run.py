"""``sim campaign``: every chunk of samples on the chosen executor, the rows written as they
come, then results.parquet, the worst samples' vehicle files and summary.html.

A Ctrl-C stops the campaign where it is: every finished chunk (in this process: every
finished sample) is already on disk and goes into results.parquet and the summary, which say
how many of the samples ran; the interrupt is then re-raised (exit status 130).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

from tiltquad_px4.campaign.engine import EngineSpec, run_chunk
from tiltquad_px4.campaign.executor import open_executor
from tiltquad_px4.campaign.results import join_parts, read_results, write_part
from tiltquad_px4.campaign.spec import Campaign
from tiltquad_px4.errors import UserError

__all__ = ["CampaignOutcome", "chunks_of", "run_campaign"]


@dataclass
class CampaignOutcome:
    """What a campaign wrote: rows, samples run of all, where, whether it was interrupted."""

    out: Path
    rows: int
    samples_done: int
    samples: int
    where: str
    interrupted: bool = False


def chunks_of(n: int, size: int) -> list[list[int]]:
    """Sample indices 0..n-1 in chunks of ``size``."""
    return [list(range(i, min(i + size, n))) for i in range(0, n, size)]


def _progress(total: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="sample", desc="campaign", disable=not enabled,
                file=sys.stderr, dynamic_ncols=True)


def _work(spec: EngineSpec, executor: Any, out: Path, bar: Any) -> int:
    """Run every chunk; each finished one written as a part; the samples done."""
    c = spec.campaign
    done = 0
    if executor.client is None and spec.engine == "sequential":
        # in this process, one sample at a time: a Ctrl-C loses no finished sample
        for chunk in chunks_of(c.samples, c.chunk):
            rows: list[dict] = []
            try:
                for i in chunk:
                    rows += run_chunk(spec, [i])
                    done += 1
                    bar.update(1)
            finally:
                write_part(out, rows)
        return done
    for rows in executor.results(partial(run_chunk, spec), chunks_of(c.samples, c.chunk)):
        write_part(out, rows)
        n = len({r["sample"] for r in rows})
        done += n
        bar.update(n)
    return done


def run_campaign(campaign: Campaign, out: Path, *, engine: str = "sequential",
                 samples: int | None = None, workers: int | None = None,
                 scheduler: str | None = None, progress: bool = True,
                 on_ready: Callable[[str], None] | None = None) -> CampaignOutcome:
    """Fly ``campaign`` into ``out``: results.parquet, summary.html, worst/*.toml.

    Connects to the executor first: an unreachable scheduler is a UserError with nothing
    written. ``on_ready(where)`` is called once the executor is up.
    """
    from tiltquad_px4.model.vehicle import load_vehicle, vehicle_to_dict

    if samples is not None:
        campaign = replace(campaign, samples=int(samples))
    doc = vehicle_to_dict(load_vehicle(campaign.vehicle))
    spec = EngineSpec(campaign, engine, doc)
    spec.check()
    from tiltquad_px4.campaign.sampling import draw_samples

    draw_samples(campaign, doc, [0])          # a parameter key the vehicle lacks: refused now
    executor = open_executor(scheduler, workers)
    try:
        _prepare(out)
        if on_ready is not None:
            on_ready(executor.where)
        bar = _progress(campaign.samples, progress)
        interrupted = False
        done = 0
        try:
            done = _work(spec, executor, out, bar)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            bar.close()
    finally:
        executor.close()
    n_rows = join_parts(out)
    outcome = CampaignOutcome(out, n_rows, _samples_in(out) if interrupted else done,
                              campaign.samples, executor.where, interrupted)
    if n_rows:
        from tiltquad_px4.campaign.summary import write_summary

        write_summary(spec, out, read_results(out / "results.parquet"), outcome)
    if interrupted:
        raise KeyboardInterrupt
    return outcome


def _samples_in(out: Path) -> int:
    import pyarrow.parquet as pq

    path = out / "results.parquet"
    if not path.is_file():
        return 0
    return len(set(pq.read_table(path, columns=["sample"]).column("sample").to_pylist()))


def _prepare(out: Path) -> None:
    """Create ``out``; refuse a folder holding another campaign's unfinished parts."""
    from tiltquad_px4.campaign.results import PARTS, RESULTS

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{out}: cannot create the output folder: {exc.strerror}") from None
    if (out / PARTS).exists():
        raise UserError(f"{out}: holds the parts of an unfinished campaign ({out / PARTS}); "
                        "remove them or choose another --out")
    (out / RESULTS).unlink(missing_ok=True)
