"""Results files of the benchmarks: ``benchmarks/results/<name>.json``.

Each benchmark script measures its figures, compares them with its targets and writes them
here together with a description of the machine, so the figures quoted in the documentation
name the file, the machine and the date they come from.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
from dataclasses import dataclass
from pathlib import Path
from typing import Any

RESULTS_DIR = Path(__file__).resolve().parent / "results"


@dataclass(frozen=True)
class Target:
    """A figure's target: ``figure`` compared with ``limit`` by ``op`` (``>=`` or ``<=``)."""

    figure: str
    op: str
    limit: float

    def met(self, figures: dict[str, Any]) -> bool:
        """True when the figure exists, is finite and meets the limit."""
        value = figures.get(self.figure)
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            return False
        return value >= self.limit if self.op == ">=" else value <= self.limit


def machine() -> dict[str, Any]:
    """Host name, processor, CPU count, Python and NumPy versions and the load at the end."""
    import numpy

    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    return {"node": platform.node(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "cpus_usable": usable,
            "python": platform.python_version(), "numpy": numpy.__version__,
            "platform": platform.platform(), "load_average_1min": load}


def add_results_option(ap: argparse.ArgumentParser, name: str) -> None:
    """Add ``--results PATH`` (default ``benchmarks/results/<name>.json``) to a parser."""
    ap.add_argument("--results", type=Path, default=RESULTS_DIR / f"{name}.json",
                    help=f"results file to write (default benchmarks/results/{name}.json)")


def _clean(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


def write_results(path: Path, name: str, figures: dict[str, Any], targets: list[Target],
                  settings: dict[str, Any] | None = None) -> bool:
    """Write the results file; returns True when every target is met.

    Parameters
    ----------
    path : Path
        Output JSON file (its folder is created).
    name : str
        Benchmark name (the script's name without ``.py``).
    figures : dict
        Measured figures, by name (units in the names).
    targets : list of Target
        Targets on some of the figures.
    settings : dict, optional
        The options the benchmark ran with.
    """
    checks = [{"figure": t.figure, "op": t.op, "limit": t.limit,
               "value": figures.get(t.figure), "passed": t.met(figures)} for t in targets]
    passed = all(c["passed"] for c in checks)
    doc = {"benchmark": name,
           "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
           "machine": machine(), "settings": settings or {}, "figures": figures,
           "targets": checks, "passed": passed}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_clean(doc), indent=2) + "\n", encoding="utf-8")
    print(f"results written to {path}")
    return passed
