"""Start-up of the command line: building every parser imports none of the numerical
libraries, and the parsers' literal choice tables equal the library's own."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tiltquad_px4.cli import GROUPS, choices

HEAVY = ("numpy", "scipy", "numba", "matplotlib", "bokeh", "jinja2", "pyulog", "mcap",
         "pymavlink", "orjson", "tomllib")

_PROBE = """
import sys
from tiltquad_px4.cli import build_parser, main
parser = build_parser()
for words in {words!r}:
    try:
        main(words)
    except SystemExit as exc:
        assert exc.code == 0, (words, exc.code)
heavy = sorted(m for m in sys.modules if m.split(".")[0] in {heavy!r})
print("imported:" + ",".join(heavy))
"""


def _help_words() -> list[list[str]]:
    """``--help`` of the top level, of every group and of every sub-command."""
    from tiltquad_px4.cli import build_parser

    parser = build_parser()
    words = [["--help"]]
    groups = parser._subparsers._group_actions[0].choices          # noqa: SLF001
    for name, group in groups.items():
        words.append([name, "--help"])
        if group._subparsers is None:                                # noqa: SLF001
            continue                                                 # a single command
        for command in group._subparsers._group_actions[0].choices:  # noqa: SLF001
            words.append([name, command, "--help"])
    return words


def test_every_help_imports_no_numerical_library():
    words = _help_words()
    assert len(words) > 1 + len(GROUPS)          # the sub-commands are there too
    run = subprocess.run([sys.executable, "-c", _PROBE.format(words=words, heavy=HEAVY)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    last = run.stdout.splitlines()[-1]
    assert last.startswith("imported:"), run.stdout[-500:]
    assert last == "imported:", f"--help {last}"


def test_group_help_is_what_each_group_registers():
    from tiltquad_px4.cli import GROUP_HELP, build_parser

    listed = {a.dest: a.help for a in build_parser()._subparsers._group_actions[0]
              ._choices_actions}                                     # noqa: SLF001
    assert listed == GROUP_HELP
    assert list(listed) == GROUPS


def test_help_prints_usage_of_every_group():
    run = subprocess.run([sys.executable, "-m", "tiltquad_px4", "--help"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    for name in GROUPS:
        assert name in run.stdout


@pytest.mark.parametrize("name, home, attribute", [
    ("CONTROLLERS", "tiltquad_px4.sim.simulator", "CONTROLLERS"),
    ("ESTIMATORS", "tiltquad_px4.sim.simulator", "ESTIMATORS"),
    ("TILT_COMPENSATION", "tiltquad_px4.sim.simulator", "TILT_COMPENSATION"),
    ("LAYOUTS", "tiltquad_px4.px4.generate", "LAYOUTS"),
    ("PX4_TARGETS", "tiltquad_px4.px4.generate", "PX4_TARGETS"),
    ("DEFAULT_LIVE_PORT", "tiltquad_px4.recording.live", "DEFAULT_LIVE_PORT"),
    ("BUILTIN_SCENARIOS", "tiltquad_px4.sim.scenarios", "BUILTIN"),
])
def test_choice_table_equals_the_library(name, home, attribute):
    import importlib

    assert getattr(choices, name) == getattr(importlib.import_module(home), attribute)


def test_maneuver_names_are_the_maneuvers():
    from sitl_bridge.maneuvers import MANEUVERS

    assert choices.MANEUVER_NAMES == tuple(MANEUVERS)


def test_weight_names_are_the_weight_sets():
    from tiltquad_px4.gnc.control import WEIGHT_SETS

    assert choices.WEIGHT_NAMES == tuple(sorted(WEIGHT_SETS))
