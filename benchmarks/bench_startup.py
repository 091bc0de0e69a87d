"""Start-up of the command line: ``tiltquad-px4 --help`` and every group's ``--help``.

Each is timed as a whole process (``python -m tiltquad_px4 ... --help``: interpreter start,
imports, building the parser, printing), median of several runs, against ``python -c pass``
timed alternately in the same run. Target: the slowest ``--help`` <= 0.3 s.

Run:  python benchmarks/bench_startup.py [--repeat N] [--results FILE]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from _results import Target, add_results_option, write_results

REPO = Path(__file__).resolve().parents[1]
TARGET_S = 0.3


def _once(cmd: list[str], env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def help_words() -> list[list[str]]:
    """``--help`` of the top level and of every command group, in ``--help``'s order."""
    sys.path.insert(0, str(REPO))
    from tiltquad_px4.cli import GROUPS

    return [["--help"]] + [[g, "--help"] for g in GROUPS]


def time_helps(repeat: int, env: dict[str, str]) -> tuple[dict[str, float], float]:
    """Median wall time of each ``--help`` and of ``python -c pass``, alternating."""
    words = help_words()
    cmds = {" ".join(w): [sys.executable, "-m", "tiltquad_px4", *w] for w in words}
    base = [sys.executable, "-c", "pass"]
    for cmd in cmds.values():          # warm the file cache and the byte-code files
        _once(cmd, env)
    times: dict[str, list[float]] = {k: [] for k in cmds}
    passes: list[float] = []
    for _ in range(repeat):
        for key, cmd in cmds.items():
            passes.append(_once(base, env))
            times[key].append(_once(cmd, env))
    return {k: statistics.median(v) for k, v in times.items()}, statistics.median(passes)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=9, help="runs of each command (default 9)")
    add_results_option(ap, "bench_startup")
    args = ap.parse_args()
    env = dict(os.environ, PYTHONPATH=str(REPO))
    helps, python_s = time_helps(args.repeat, env)
    print(f"python -c pass: median {python_s * 1e3:6.0f} ms")
    for key, t in helps.items():
        print(f"tiltquad-px4 {key:16s} median {t * 1e3:6.0f} ms "
              f"({(t - python_s) * 1e3:+5.0f} ms above python -c pass)")
    slowest = max(helps, key=helps.get)
    fig = {"python_pass_s": python_s, "help_s": {k: helps[k] for k in helps},
           "slowest_help": slowest, "slowest_help_s": helps[slowest],
           "slowest_help_above_python_s": helps[slowest] - python_s}
    print(f"slowest: {slowest} {helps[slowest]:.3f} s (target <= {TARGET_S} s) -> "
          f"{'PASS' if helps[slowest] <= TARGET_S else 'FAIL'}")
    ok = write_results(args.results, "bench_startup", fig,
                       [Target("slowest_help_s", "<=", TARGET_S)], {"repeat": args.repeat})
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
