"""The ``tiltquad-px4`` command: a thin layer that parses, calls the library and prints.

Each command group lives in a module of this package with a ``register(subparsers)``
function; every sub-command sets ``func(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tiltquad_px4 import __version__
from tiltquad_px4.errors import UserError

__all__ = ["add_json_option", "add_vehicle_option", "build_parser", "command_group", "GROUPS",
           "input_path", "main", "NEGATIVE_NUMBER", "number", "output_file", "output_folder",
           "Parser", "path_word", "seed", "VEHICLE_HELP"]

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
    "companion",
]


#: a negative number as Python prints one (-40, -0.5, -6.4e-05, -inf, -nan): a value, not an
#: option (argparse's own pattern knows neither exponents nor infinities)
NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$",
                             re.IGNORECASE)


class Parser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` that takes negative numbers as values and reports a bad
    command line on one line (``PROG: error: MESSAGE``, exit status 2)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER

    def _get_values(self, action: argparse.Action, arg_strings: list[str]):
        # argparse < 3.13 takes "--opt --" as an empty list for a one-value option
        if action.option_strings and action.nargs is None and arg_strings == ["--"]:
            raise argparse.ArgumentError(action, "expected one argument")
        return super()._get_values(action, arg_strings)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def number(lo: float | None = None, hi: float | None = None, *, integer: bool = False,
           above: bool = False) -> Callable[[str], float]:
    """An argparse ``type``: a finite number (an integer with ``integer``) in ``lo..hi``
    (``lo`` itself excluded with ``above``); anything else is refused with the range."""
    def show(x: float) -> str:
        return str(int(x)) if integer else f"{x:g}"

    bounds = ([f"{'>' if above else '>='} {show(lo)}"] if lo is not None else []) \
        + ([f"<= {show(hi)}"] if hi is not None else [])
    want = " ".join(["an integer" if integer else "a number", " and ".join(bounds)]).strip()

    def parse(text: str) -> float:
        try:
            x = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}") from None
        if not math.isfinite(x):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number (expected "
                                             f"{want})")
        if (lo is not None and (x <= lo if above else x < lo)) or (hi is not None and x > hi):
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        return x

    return parse


_SEED_RANGE = number(0, 2**32 - 1, integer=True)


def seed(text: str) -> int:
    """An argparse ``type`` for ``--seed`` of every command that draws noise: an integer
    0..2**32 - 1 (numpy's legacy seeds are 32-bit)."""
    return int(_SEED_RANGE(text))


def path_word(what: str) -> Callable[[str], str]:
    """An argparse ``type`` for a word naming ``what`` (a file, or a built-in name): an empty
    word or a folder is refused at once; a missing file is left to the reader, which names
    what it looked for."""

    def parse(text: str) -> str:
        if not text.strip():
            raise argparse.ArgumentTypeError(f"expected {what}, got an empty word")
        if Path(text).is_dir():
            raise argparse.ArgumentTypeError(f"{text} is a folder, not {what}")
        return text

    return parse


def input_path(what: str) -> Callable[[str], Path]:
    """An argparse ``type`` for a file or folder to read: an empty word is refused at once (it
    would name the current folder); a missing path is left to the reader."""

    def parse(text: str) -> Path:
        if not text.strip():
            raise argparse.ArgumentTypeError(f"expected {what}, got an empty word")
        return Path(text)

    return parse


def output_file(text: str) -> Path:
    """An argparse ``type`` for a file to write: refused when empty or an existing folder."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a file, got an empty word")
    if Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder, not a file")
    return Path(text)


def output_folder(text: str) -> str:
    """An argparse ``type`` for an output folder: refused when empty or an existing file."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder, got an empty word")
    if Path(text).exists() and not Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file, not a folder")
    return text


def add_vehicle_option(p: argparse.ArgumentParser) -> None:
    """The ``--vehicle`` option shared by every command that needs a vehicle."""
    p.add_argument("--vehicle", type=path_word("a vehicle name or TOML file"), default="aliv3",
                   metavar="NAME|FILE", help=VEHICLE_HELP)


def add_json_option(p: argparse.ArgumentParser) -> None:
    """The ``--json`` option of every command with machine-readable output."""
    p.add_argument("--json", action="store_true", help="machine-readable output")


def command_group(sub: Any, name: str, help: str) -> Any:
    """A command group ``tiltquad-px4 NAME SUBCOMMAND``: its (required) subcommands."""
    group = sub.add_parser(name, help=help)
    commands = group.add_subparsers(dest="command", metavar="SUBCOMMAND")
    commands.required = True
    return commands


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser with every command group registered, or only group ``only``.

    Each group's module imports the parts of the library it needs, some of them heavy
    (numba, scipy); registering only the group being run keeps start-up to what it uses.
    """
    parser = Parser(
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
    except OSError as exc:           # a file or folder the user named: unreadable, unwritable
        where = ": ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
        print(f"tiltquad-px4: error: {where or 'input/output'}: {exc.strerror or exc}",
              file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
