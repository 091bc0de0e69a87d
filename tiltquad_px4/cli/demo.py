"""``tiltquad-px4 demo``: the main job on the built-in ALIV3, no arguments needed."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from tiltquad_px4.cli import add_vehicle_option, number, output_folder
from tiltquad_px4.errors import UserError

__all__ = ["cmd_demo", "register"]


def register(sub: Any) -> None:
    p = sub.add_parser(
        "demo", help="generate the PX4 files, run the thesis scenarios, compare with the thesis",
        description="Generate the mixers and airframes, run every built-in scenario (thesis "
                    "figs. 4.1-4.11, section 5.3) and the estimation scenario over several "
                    "seeds, fly the flight test (section 5.3) in position mode through the "
                    "generated mixer, and write MCAP files, an interactive summary.html "
                    "per run, index.html, table.md (thesis target / thesis result / ours) "
                    "and summary.json into the output folder.")
    p.add_argument("--out", default="tiltquad-demo", metavar="DIR", type=output_folder,
                   help="output folder (default ./tiltquad-demo)")
    add_vehicle_option(p)
    p.add_argument("--seeds", type=number(1, 1000, integer=True), default=10,
                   help="seeds of the estimation scenario for tables 4.2/4.3, 1..1000 "
                        "(default 10)")
    p.add_argument("--jobs", type=number(1, integer=True), default=2,
                   help="parallel simulator processes (default 2)")
    p.add_argument("--png", action="store_true",
                   help="also write each run's figures as PNG for print")
    p.set_defaults(func=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> int:
    from tiltquad_px4.sim.demo import run_demo, table_markdown

    try:
        Path(args.out).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {args.out}: cannot create the folder {exc.filename}: "
                        f"{exc.strerror or exc}") from None
    summary = run_demo(args.out, args.vehicle, seeds=args.seeds, jobs=args.jobs,
                       png=args.png)
    print(table_markdown(summary["table"]))
    for r in summary["table"]:
        if not r["pass"]:
            print(f"fails: {r['quantity']}: {r['reason']}")
    print(f"\n{summary['passed']} of {summary['rows']} rows pass; open {args.out}/index.html")
    return 0
