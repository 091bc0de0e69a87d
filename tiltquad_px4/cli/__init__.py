"""The ``tiltquad-px4`` command: a thin layer that parses, calls the library and prints.

Each command group lives in a module of this package with a ``register(subparsers)``
function; every sub-command sets ``func(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from tiltquad_px4 import __version__
from tiltquad_px4.errors import UserError

#: help of the ``--vehicle`` option
VEHICLE_HELP = "built-in vehicle name (aliv3) or path to a vehicle TOML file (default: aliv3)"

#: command groups, in the order ``--help`` lists them
GROUPS = [
    "model",
    "mixer",
    "control",
    "sim",
    "sitl",
    "demo",
    "log",
]


def add_vehicle_option(p: argparse.ArgumentParser) -> None:
    """The ``--vehicle`` option shared by every command that needs a vehicle."""
    p.add_argument("--vehicle", default="aliv3", metavar="NAME|FILE", help=VEHICLE_HELP)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser with every command group registered, or only group ``only``.

    Each group's module imports the parts of the library it needs, some of them heavy
    (numba, scipy); registering only the group being run keeps start-up to what it uses.
    """
    parser = argparse.ArgumentParser(
        prog="tiltquad-px4",
        description="Model, PX4 configuration, HIL/SITL bridge and log tools for tilt-rotors.",
    )
    parser.add_argument("--version", action="version", version=f"tiltquad-px4 {__version__}")
    sub = parser.add_subparsers(dest="group", metavar="COMMAND")
    sub.required = True
    for name in GROUPS:
        if only is None or name == only:
            importlib.import_module(f"tiltquad_px4.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (0 ok, 2 user error, 130 interrupted)."""
    words = sys.argv[1:] if argv is None else argv
    first = next((w for w in words if not w.startswith("-")), None)
    parser = build_parser(first if first in GROUPS else None)
    args = parser.parse_args(words)
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"tiltquad-px4: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tiltquad-px4: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
