"""``tiltquad-px4 log``: flight-log info, reports, comparison and export."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from tiltquad_px4.cli import command_group, input_path, number, output_file, path_word
from tiltquad_px4.errors import UserError
from tiltquad_px4.formatting import text_table

if TYPE_CHECKING:
    from concurrent.futures import ProcessPoolExecutor

LOG_SUFFIXES = (".ulg", ".tlog", ".mcap")


__all__ = ["LOG_SUFFIXES", "ReportJob", "cmd_compare", "cmd_export", "cmd_info", "cmd_report",
           "compare_metrics", "expand_inputs", "register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``log`` command group."""
    sub = command_group(subparsers, "log", "flight-log tools (PX4 ULog, MAVLink tlog, MCAP)")
    for add in (_add_info, _add_report, _add_compare, _add_export):
        add(sub)


def _add_info(sub: argparse._SubParsersAction) -> None:
    q = sub.add_parser("info", help="format, software, vehicle, duration, topics",
                       description="Show a log's format, software version, vehicle type, "
                                   "duration, integrity and topics/messages with counts and "
                                   "rates.")
    q.add_argument("file", type=path_word("a flight log"), metavar="FILE")
    q.add_argument("--json", action="store_true", help="print JSON instead of text")
    q.set_defaults(func=cmd_info)


def _add_report(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("report", help="HTML report and metrics.json per log",
                       description="Analyse logs and write DIR/report.html (self-contained) and "
                                   "DIR/metrics.json; several files or a folder give one "
                                   "sub-folder per log plus DIR/index.html comparing them.")
    r.add_argument("files", type=input_path("a log file or folder"), nargs="+", metavar="FILE",
                   help="log files (.ulg, .tlog, .mcap) or folders holding them")
    r.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    r.add_argument("--jobs", type=number(1, 64, integer=True), default=None, metavar="N",
                   help="worker processes for batches (default: the number of cores, at "
                        "most 2)")
    r.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the reports of a batch on a Dask scheduler, tcp://HOST:PORT "
                        "(logs and DIR at the same paths on its workers)")
    r.add_argument("--no-plots", action="store_true", help="tables only (faster)")
    r.add_argument("--png", action="store_true",
                   help="also write the figures as PNG files for print (attitude.png, "
                        "rates.png, outputs.png, vibration.png) beside each report")
    _add_attitude(r)
    r.add_argument("--strict", action="store_true",
                   help="a log lacking the topics of an analysis is an error (exit 2) instead "
                        "of a note")
    naming = r.add_mutually_exclusive_group()
    naming.add_argument("--tiltquad", dest="tiltquad", action="store_true", default=None,
                        help="name outputs motor1-4, phi2, phi4, theta2, theta4 regardless of "
                             "the airframe")
    naming.add_argument("--generic", dest="tiltquad", action="store_false",
                        help="never use the tilt-quad output names")
    r.set_defaults(func=cmd_report)


def _add_attitude(p: argparse.ArgumentParser) -> None:
    p.add_argument("--attitude", choices=("estimate", "truth"), default="estimate",
                   help="for simulation recordings: judge the estimate (default, as in flight "
                        "logs) or the true attitude")


def _add_compare(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser("compare", help="compare two logs (e.g. simulation against flight)",
                       description="Print the metrics of two logs side by side with their "
                                   "differences.")
    c.add_argument("a", type=input_path("a flight log"), metavar="A")
    c.add_argument("b", type=input_path("a flight log"), metavar="B")
    c.add_argument("--json", type=output_file, metavar="FILE",
                   help="also write the comparison as JSON")
    _add_attitude(c)
    c.add_argument("--out", type=Path, metavar="DIR",
                   help="also write DIR/compare.html (table and overlay plots) and "
                        "DIR/compare.json")
    c.set_defaults(func=cmd_compare)


def _add_export(sub: argparse._SubParsersAction) -> None:
    e = sub.add_parser("export", help="convert a log to MCAP or CSV",
                       description="Export a log to MCAP (JSON channels with JSON schemas that "
                                   "Foxglove plots) or to CSV files, one per signal.")
    e.add_argument("file", type=input_path("a flight log"), metavar="FILE")
    e.add_argument("--to", choices=("mcap", "csv"), required=True, help="output format")
    e.add_argument("--out", type=Path, metavar="PATH",
                   help="output file (mcap) or folder (csv); default in the current folder: "
                        "NAME.mcap or NAME_csv/ after FILE's name")
    e.set_defaults(func=cmd_export)


# -- helpers ---------------------------------------------------------------------------------
def expand_inputs(paths: list[Path]) -> list[Path]:
    """Files as given, folders expanded to the logs they hold (sorted, recursive)."""
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted(q for q in p.rglob("*") if q.suffix.lower() in LOG_SUFFIXES
                           and q.is_file())
            if not found:
                raise UserError(f"{p}: folder holds no .ulg, .tlog or .mcap file")
            out.extend(found)
        else:
            out.append(p)
    return out


def _warn_integrity(path: Path, m: dict[str, Any]) -> None:
    integ = m["integrity"]
    if not integ["ok"]:
        what = " and ".join(w for w, f in (("truncated", integ["truncated"]),
                                           ("corrupt", integ["corrupt"])) if f)
        until = integ["good_until_s"]
        print(f"warning: {path}: {what}" + (f"; good data ends at {until:.3f} s" if until
                                             is not None else ""), file=sys.stderr)
        for n in integ["notes"]:
            print(f"  - {n}", file=sys.stderr)
    for miss in m.get("missing", []):
        print(f"note: {path}: not analysed: {miss}", file=sys.stderr)


# -- info ------------------------------------------------------------------------------------
def cmd_info(args: argparse.Namespace) -> int:
    """``log info FILE``."""
    from tiltquad_px4.logs import load_log

    log = load_log(args.file)
    info = {
        "file": str(log.path), "format": log.format, "software": log.software,
        "vehicle_type": log.vehicle_type, "airframe": log.airframe,
        "duration_s": log.duration_s,
        "integrity": log.integrity.to_dict(),
        "signals": {k: {"samples": len(s), "columns": list(s.columns), "unit": s.unit,
                        "source": s.source} for k, s in log.signals.items()},
        "topics": [{"name": t.name, "count": t.count,
                    "rate_hz": None if math.isnan(t.rate_hz) else t.rate_hz}
                   for t in log.topics],
        "parameters": len(log.parameters), "messages": len(log.messages),
    }
    if args.json:
        from tiltquad_px4.logs.results import jsonable

        print(json.dumps(jsonable(info), indent=1))
        return 0
    print(f"file:         {log.path}")
    print(f"format:       {log.format}")
    print(f"software:     {log.software or '-'}")
    print(f"vehicle type: {log.vehicle_type or '-'}")
    print(f"airframe:     {log.airframe or '-'}")
    print(f"duration:     {log.duration_s:.3f} s")
    status = "ok" if log.integrity.ok else " and ".join(
        w for w, f in (("TRUNCATED", log.integrity.truncated),
                       ("CORRUPT", log.integrity.corrupt)) if f)
    if not log.integrity.ok and not math.isnan(log.integrity.good_until_s):
        status += f" (good data ends at {log.integrity.good_until_s:.3f} s)"
    print(f"integrity:    {status}")
    for n in log.integrity.notes:
        print(f"  - {n}")
    print(f"parameters:   {len(log.parameters)}; logged messages: {len(log.messages)}")
    print()
    print(text_table(["topic / message", "count", "rate [Hz]"],
                 [[t.name, t.count, t.rate_hz] for t in log.topics]))
    return 0


# -- report ----------------------------------------------------------------------------------
class ReportJob(NamedTuple):
    """One log of ``log report`` (picklable, for the worker processes)."""

    path: str
    out: str
    plots: bool
    tiltquad: bool | None
    strict: bool
    progress: bool = False
    attitude: str = "estimate"
    png: bool = False


#: what a report job gives back: path, metrics, error, seconds
_Result = tuple[str, Any, str | None, float]


def _report_worker(job: ReportJob) -> _Result:
    """Process-pool worker: one log's report; user errors come back as text."""
    from tiltquad_px4.logs.report import report_one

    progress = _progress_printer(job.path) if job.progress else None
    t0 = time.perf_counter()
    try:
        m = report_one(Path(job.path), Path(job.out), plots=job.plots, tiltquad=job.tiltquad,
                       progress=progress, attitude=job.attitude, png=job.png)
        if job.strict and m["missing"]:
            return job.path, m, f"{job.path}: missing topics: " + "; ".join(m["missing"]), \
                time.perf_counter() - t0
        return job.path, m, None, time.perf_counter() - t0
    except UserError as exc:
        return job.path, None, str(exc), time.perf_counter() - t0
    except Exception as exc:  # a bug on one file must not stop a batch
        return job.path, None, f"{job.path}: internal error {type(exc).__name__}: {exc}", \
            time.perf_counter() - t0


def _progress_printer(path: str):
    """A progress callback printing every further 10 % to stderr."""
    last = [0]

    def show(fraction: float) -> None:
        pct = int(fraction * 10) * 10
        if pct > last[0]:
            last[0] = pct
            print(f"  reading {path}: {pct} %", file=sys.stderr, flush=True)

    return show


def _size(path: str) -> int:
    try:
        return os.path.getsize(path)
    except OSError:
        return 0


def _unique_names(paths: list[Path]) -> list[str]:
    names: list[str] = []
    seen: dict[str, int] = {}
    for p in paths:
        base = p.stem + p.suffix.replace(".", "_")
        k = seen.get(base, 0)
        seen[base] = k + 1
        names.append(base if k == 0 else f"{base}-{k + 1}")
    return names


def cmd_report(args: argparse.Namespace) -> int:
    """``log report FILE... --out DIR``."""
    if args.scheduler is not None:
        from tiltquad_px4.campaign.executor import check_address

        check_address(args.scheduler)
    files = expand_inputs(args.files)
    if len(files) == 1 and not args.files[0].is_dir():
        return _report_single(files[0], args)
    names = _unique_names(files)
    jobs = [ReportJob(str(f), str(args.out / n), not args.no_plots, args.tiltquad, args.strict,
                      False, args.attitude, args.png)
            for f, n in zip(files, names, strict=True)]
    n_jobs = args.jobs if args.jobs is not None else min(2, os.cpu_count() or 1)
    if n_jobs < 1:
        raise UserError(f"--jobs {args.jobs}: must be at least 1")
    fleet = None
    if args.scheduler is not None:
        from tiltquad_px4.campaign.fleet import open_fleet

        fleet = open_fleet(args.scheduler)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{args.out}: cannot create the output folder: "
                        f"{exc.strerror or exc}") from exc
    results = _run_batch(jobs, n_jobs, fleet)
    rows = _write_batch(args.out, files, names, results)
    from tiltquad_px4.campaign.fleet import write_summary_table

    write_summary_table(args.out, rows)
    print(_summary(rows))
    failed = [r for r in rows if r.get("error")]
    print(f"{len(rows) - len(failed)} of {len(rows)} logs reported -> {args.out / 'index.html'}",
          file=sys.stderr)
    for r in failed:
        print(f"tiltquad-px4: error: {r['error']}", file=sys.stderr)
    return 2 if failed else 0


def _report_single(path: Path, args: argparse.Namespace) -> int:
    """One log given as a file: its report in ``--out`` itself, progress shown."""
    from tiltquad_px4.logs.report import summary_row

    job = ReportJob(str(path), str(args.out), not args.no_plots, args.tiltquad, args.strict,
                    True, args.attitude, args.png)
    print(f"[1/1] {path} ...", file=sys.stderr, flush=True)
    _, m, err, dt = _report_worker(job)
    if err is not None:
        raise UserError(err)
    _warn_integrity(path, m)
    print(f"[1/1] {path} done in {dt:.2f} s -> {args.out / 'report.html'}", file=sys.stderr)
    print(_summary([summary_row(path.name, m)]))
    return 0


def _batch_results(jobs: list[ReportJob],
                   n_jobs: int) -> tuple[Iterator[_Result], ProcessPoolExecutor | None]:
    """``(path, metrics, error, seconds)`` of each job as they finish, and the pool (None
    when the jobs run in this process)."""
    if n_jobs == 1 or len(jobs) == 1:
        return map(_report_worker, jobs), None
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from tiltquad_px4.logs.report import warm_up

    try:
        ctx = mp.get_context("fork")
        warm_up(tlogs=any(j.path.lower().endswith(".tlog") for j in jobs),
                plots=any(j.plots for j in jobs))  # shared by the forks
    except ValueError:
        ctx = mp.get_context()
    pool = ProcessPoolExecutor(max_workers=n_jobs, mp_context=ctx)
    # largest files first, so no worker is left alone with a big file at the end
    order = sorted(jobs, key=lambda j: -_size(j.path))
    futures = [pool.submit(_report_worker, j) for j in order]
    return (f.result() for f in as_completed(futures)), pool


def _run_batch(jobs: list[ReportJob], n_jobs: int,
               fleet: Any = None) -> dict[str, tuple[Any, str | None]]:
    """Run the jobs (in ``n_jobs`` worker processes, or on the Dask ``fleet``), reporting each
    as it finishes; path -> (metrics, error)."""
    results: dict[str, tuple[Any, str | None]] = {}
    iterator, pool = ((fleet.results(_report_worker, jobs), fleet) if fleet is not None
                      else _batch_results(jobs, n_jobs))
    try:
        for done, (path, m, err, dt) in enumerate(iterator, start=1):
            results[path] = (m, err)
            if err is None:
                print(f"[{done}/{len(jobs)}] {path} ok ({dt:.2f} s)", file=sys.stderr,
                      flush=True)
                _warn_integrity(Path(path), m)
            else:
                print(f"[{done}/{len(jobs)}] {path} FAILED: {err}", file=sys.stderr,
                      flush=True)
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return results


def _write_batch(out: Path, files: list[Path], names: list[str],
                 results: dict[str, tuple[Any, str | None]]) -> list[dict[str, Any]]:
    """DIR/index.html and DIR/metrics.json of a batch; the summary rows."""
    from tiltquad_px4.logs.report import render_index, summary_row
    from tiltquad_px4.logs.results import jsonable

    rows, links, entries = [], {}, []
    for f, n in zip(files, names, strict=True):
        m, err = results[str(f)]
        rows.append(summary_row(n, m, err))
        if err is None or m is not None:
            links[n] = f"{n}/report.html"
        entries.append({"file": str(f), "name": n, "report": f"{n}/report.html" if err is None
                        else None, "error": err, "metrics": m})
    (out / "index.html").write_text(render_index(rows, links), encoding="utf-8")
    (out / "metrics.json").write_text(json.dumps(jsonable({"logs": entries}), indent=1))
    return rows


def _summary(rows: list[dict[str, Any]]) -> str:
    head = ["log", "format", "duration [s]", "roll RMSE [deg]", "pitch RMSE [deg]",
            "yaw RMSE [deg]", "outputs", "max sat.", "steps", "status"]
    body = []
    for r in rows:
        if r.get("error"):
            body.append([r["log"], "-", "-", "-", "-", "-", "-", "-", "-", "FAILED"])
        else:
            body.append([r["log"], r["format"], r["duration_s"], r["roll_rmse_deg"],
                         r["pitch_rmse_deg"], r["yaw_rmse_deg"], r["outputs"],
                         r["max_saturation"], r["steps"], r["status"]])
    return text_table(head, body)


# -- compare ---------------------------------------------------------------------------------
def compare_metrics(ma: dict[str, Any], mb: dict[str, Any]) -> list[dict[str, Any]]:
    """Rows ``{metric, a, b, difference}`` for every metric both logs have."""
    rows: list[dict[str, Any]] = []

    def add(name: str, a: Any, b: Any) -> None:
        if a is None and b is None:
            return
        diff = b - a if isinstance(a, (int, float)) and isinstance(b, (int, float)) else None
        rows.append({"metric": name, "a": a, "b": b, "difference": diff})

    add("duration_s", ma["duration_s"], mb["duration_s"])
    for grp, keys in (("attitude", ("rmse_deg", "max_abs_error_deg", "lag_s")),
                      ("rates", ("rmse_deg_s", "max_abs_error_deg_s", "lag_s"))):
        for ax in ("roll", "pitch", "yaw"):
            da, db = (ma.get(grp) or {}).get(ax) or {}, (mb.get(grp) or {}).get(ax) or {}
            for k in keys:
                add(f"{grp}.{ax}.{k}", da.get(k), db.get(k))
    for ax in ("roll", "pitch", "yaw"):
        for k in ("rise_time_s", "settling_time_s", "overshoot_pct"):
            va = [s[k] for s in ma.get("steps", []) if s["signal"] == ax and s[k] is not None]
            vb = [s[k] for s in mb.get("steps", []) if s["signal"] == ax and s[k] is not None]
            if va or vb:
                add(f"steps.{ax}.mean_{k}", sum(va) / len(va) if va else None,
                    sum(vb) / len(vb) if vb else None)
    acts_b = {a["name"]: a for a in mb.get("actuators", [])}
    for a in ma.get("actuators", []):
        b = acts_b.get(a["name"])
        if b is None:
            continue
        for k in ("mean_us", "std_us", "max_us", "saturation_fraction"):
            add(f"actuators.{a['name']}.{k}", a[k], b[k])
    return rows


def cmd_compare(args: argparse.Namespace) -> int:
    """``log compare A B``."""
    from tiltquad_px4.logs import load_log
    from tiltquad_px4.logs.analysis import analyse
    from tiltquad_px4.logs.results import jsonable

    ms, logs, ans = [], [], []
    for p in (args.a, args.b):
        print(f"reading {p} ...", file=sys.stderr, flush=True)
        log = load_log(p)
        if args.attitude == "truth":
            from tiltquad_px4.logs.report import use_truth

            use_truth(log)
        an = analyse(log)
        m = an.to_dict()
        _warn_integrity(p, m)
        ms.append(m)
        logs.append(log)
        ans.append(an)
    rows = compare_metrics(*ms)
    if len(rows) <= 1:
        raise UserError(f"{args.a} and {args.b}: no common metric besides the duration "
                        "(need attitude tracking, steps or actuator outputs with the same names "
                        "in both)")
    print(f"A = {args.a}\nB = {args.b}")
    print(text_table(["metric", "A", "B", "B - A"],
                 [[r["metric"], r["a"], r["b"], r["difference"]] for r in rows]))
    doc = json.dumps(jsonable({"a": str(args.a), "b": str(args.b), "rows": rows}), indent=1)
    try:
        if args.json:
            args.json.write_text(doc)
        if args.out:
            from tiltquad_px4.logs.report import render_compare

            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "compare.json").write_text(doc)
            (args.out / "compare.html").write_text(render_compare(logs, ans, rows),
                                                   encoding="utf-8")
            print(f"wrote {args.out / 'compare.html'}", file=sys.stderr)
    except OSError as exc:
        raise UserError(f"{args.json or args.out}: cannot write: {exc.strerror or exc}") from exc
    return 0


# -- export ----------------------------------------------------------------------------------
def cmd_export(args: argparse.Namespace) -> int:
    """``log export FILE --to mcap|csv``."""
    from tiltquad_px4.logs import load_log
    from tiltquad_px4.logs.export import export_csv, export_mcap

    log = load_log(args.file)
    if not log.integrity.ok:
        print(f"warning: {args.file}: damaged log; exporting what is readable",
              file=sys.stderr)
    if args.to == "mcap":
        out = args.out or Path(args.file.stem + ".mcap")
        if out.resolve() == args.file.resolve():
            out = out.with_name(args.file.stem + ".export.mcap")
        n = export_mcap(log, out)
        print(f"wrote {out} ({n} messages)")
    else:
        out = args.out or Path(args.file.stem + "_csv")
        files = export_csv(log, out)
        print(f"wrote {len(files)} CSV files to {out}")
    return 0
