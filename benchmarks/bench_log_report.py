"""Benchmark: ``log report`` on the largest shared ULog against pyulog's parse of it.

Targets, measured in the same run: ``tiltquad-px4 log report FILE --out DIR`` as a whole
process (interpreter start, imports, the interactive page) <= 3x a
``python -c "from pyulog import ULog; ULog(FILE)"`` process, medians of alternating runs;
in this process, after one warm-up of each, the report <= 2x ``pyulog.ULog(path)``; the
page <= 5 MB. Also printed: peak memory of a report (tracemalloc and the process's max
RSS) and a batch over the shared folder with one and with two workers.

Run: ``PYTHONPATH=. python benchmarks/bench_log_report.py [--repeat N] [--results FILE]``
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

from _results import Target, add_results_option, write_results

REPO = Path(__file__).resolve().parents[1]
TARGET_RATIO = 2.0          # in-process report / parse
TARGET_COLD_RATIO = 3.0     # whole processes
TARGET_PAGE_KB = 5000.0


def shared_logs() -> Path:
    for cand in (REPO.parent / "shared", REPO.parent.parent / "shared"):
        if (cand / "data" / "logs").is_dir():
            return cand / "data" / "logs"
    sys.exit("shared/data/logs not found beside the repository")


def parse_vs_report(big: Path, small: Path, out: Path, repeat: int) -> dict:
    """Median times of ``pyulog.ULog(path)`` and of a report, alternating, after warm-ups."""
    from pyulog import ULog

    from tiltquad_px4.logs.report import report_one

    report_one(small, out / "warm")          # imports, fonts
    ULog(str(big))
    parse, report = [], []
    for i in range(repeat):
        t0 = time.perf_counter()
        ULog(str(big))
        parse.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        report_one(big, out / f"r{i}")
        report.append(time.perf_counter() - t0)
    tp, tr = statistics.median(parse), statistics.median(report)
    ratio = tr / tp
    print(f"pyulog.ULog(path) parse:      median {tp * 1e3:7.1f} ms "
          f"(min {min(parse) * 1e3:.1f}, n={len(parse)})")
    print(f"log report (plots included):  median {tr * 1e3:7.1f} ms "
          f"(min {min(report) * 1e3:.1f}, n={len(report)})")
    print(f"ratio report / parse: {ratio:.2f} (target <= {TARGET_RATIO:.1f}) -> "
          f"{'PASS' if ratio <= TARGET_RATIO else 'FAIL'}")
    size = (out / "r0" / "report.html").stat().st_size
    print(f"report.html: {size / 1e3:.0f} kB")
    return {"parse_median_ms": tp * 1e3, "report_median_ms": tr * 1e3,
            "report_to_parse_ratio": ratio, "report_html_kb": size / 1e3}


def memory(big: Path, out: Path) -> dict:
    """Peak traced memory of a report and of pyulog's parse; the process's max RSS."""
    from pyulog import ULog

    from tiltquad_px4.logs.report import report_one

    tracemalloc.start()
    report_one(big, out / "mem")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    tracemalloc.start()
    ULog(str(big))
    _, peak_parse = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak traced memory: report {peak / 1e6:.1f} MB, pyulog parse "
          f"{peak_parse / 1e6:.1f} MB; process max RSS {rss:.0f} MB")
    return {"report_peak_traced_mb": peak / 1e6, "parse_peak_traced_mb": peak_parse / 1e6,
            "process_max_rss_mb": rss}


def _timed(cmd: list[str], env: dict, quiet: bool = True) -> float:
    out = subprocess.DEVNULL if quiet else None
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, stdout=out, stderr=out)
    return time.perf_counter() - t0


def command_line(big: Path, logs: Path, out: Path, repeat: int) -> dict:
    """Whole-process times (interpreter start and imports included), medians of
    alternating runs, and a batch."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    parse_cmd = [sys.executable, "-c", f"from pyulog import ULog; ULog({str(big)!r})"]
    report_cmd = [sys.executable, "-m", "tiltquad_px4", "log", "report", str(big),
                  "--out", str(out / "cli")]
    _timed(parse_cmd, env)
    _timed(report_cmd, env)                  # byte-code and file cache warm for both
    parses, reports = [], []
    for _ in range(repeat):
        parses.append(_timed(parse_cmd, env))
        reports.append(_timed(report_cmd, env))
    cold_parse, cold_report = statistics.median(parses), statistics.median(reports)
    ratio = cold_report / cold_parse
    print(f"whole processes (interpreter start and imports included), medians of {repeat}: "
          f"pyulog {cold_parse:.2f} s, log report {cold_report:.2f} s, ratio {ratio:.2f} "
          f"(target <= {TARGET_COLD_RATIO:.1f}) -> "
          f"{'PASS' if ratio <= TARGET_COLD_RATIO else 'FAIL'}")
    fig = {"cold_parse_s": cold_parse, "cold_report_s": cold_report,
           "cold_report_to_parse_ratio": ratio}
    n_logs = sum(1 for p in logs.iterdir() if p.suffix in (".ulg", ".tlog", ".mcap"))
    fig["batch_logs"] = n_logs
    for jobs in (1, 2):
        wall = _timed([sys.executable, "-m", "tiltquad_px4", "log", "report", str(logs),
                       "--out", str(out / f"batch{jobs}"), "--jobs", str(jobs)], env)
        print(f"batch of {n_logs} shared logs, --jobs {jobs}: {wall:.2f} s")
        fig[f"batch_jobs{jobs}_s"] = wall
    return fig


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--no-cli", action="store_true", help="skip the command-line timings")
    add_results_option(ap, "bench_log_report")
    args = ap.parse_args()
    logs = shared_logs()
    ulogs = sorted(logs.glob("*.ulg"), key=lambda p: p.stat().st_size)
    big, small = ulogs[-1], ulogs[0]
    print(f"largest shared ULog: {big.name} ({big.stat().st_size / 1e6:.2f} MB)")
    fig: dict = {"ulog": big.name, "ulog_mb": big.stat().st_size / 1e6}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        fig.update(parse_vs_report(big, small, out, args.repeat))
        fig.update(memory(big, out))
        if not args.no_cli:
            fig.update(command_line(big, logs, out, args.repeat))
    targets = [Target("report_to_parse_ratio", "<=", TARGET_RATIO),
               Target("report_html_kb", "<=", TARGET_PAGE_KB)]
    if not args.no_cli:
        targets.append(Target("cold_report_to_parse_ratio", "<=", TARGET_COLD_RATIO))
    ok = write_results(args.results, "bench_log_report", fig, targets,
                       {"repeat": args.repeat, "cli": not args.no_cli})
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
