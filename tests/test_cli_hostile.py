"""Hostile command lines for every command and option of the CLI (property-based).

Every option of the argparse tree built by :func:`tiltquad_px4.cli.build_parser` has an entry in
:data:`COMMANDS`; a test checks the two agree, so a new option cannot escape.  Each case runs
``main(argv)`` in-process, in a fresh current folder, with one option given a hostile value
(0, negative, NaN, infinities, huge, empty, junk text; for files a missing path, a folder, an
empty, binary, garbage or truncated file, an output under a read-only or non-existent folder)
and the others at quick valid values.  The promise checked: exit 2 with an error line naming
the option or the file, or a normal exit; never a traceback, never past a time bound, never a
file written outside the outputs the command line names.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import re
import shutil
import signal
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

from tiltquad_px4.cli import build_parser, main

REPO = Path(__file__).resolve().parents[1]
MIXERS = REPO / "mixers"
SHORT_SCENARIO = 'name = "short"\nduration = 0.2\n[[step]]\ntime = 0.1\nsignal = "roll"\n' \
                 'value = 5.0\n'
PROC_OUT = "/proc/tiltquad-hostile/out"      # under a folder nobody, root included, writes to


# -- option kinds ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Num:
    """A numeric option whose valid values are ``lo..hi`` (used for hostile-only commands)."""

    lo: float | None = None
    hi: float | None = None
    integer: bool = False
    tried: float | None = None     # valid values above it are not tried: they wait that long


@dataclass(frozen=True)
class Kind:
    """Any other option: ``text``, ``choice``, ``flag``, ``in`` (input file), ``out``."""

    name: str


TEXT, CHOICE, FLAG, IN, OUT = (Kind(n) for n in ("text", "choice", "flag", "in", "out"))


@dataclass(frozen=True)
class Command:
    """A leaf command: quick valid words (``{name}`` = a valid file or a fresh output path),
    what each option is, the exit codes of a normal end, and whether only values that must
    be refused may be tried (commands that would run for long on a valid value)."""

    base: tuple[str, ...]
    options: dict[str, object]
    ok: tuple[int, ...] = (0,)
    hostile_only: bool = False
    examples: int = 12
    seconds: float = 30.0
    drop: dict[str, tuple[str, ...]] = field(default_factory=dict)
    refusal: tuple[str, ...] = ()      # hostile-only: a value refused up front, given with flags


VEH = IN        # --vehicle: a built-in name or a TOML file
COMMON_SITL = {"--vehicle": VEH, "--instance": Num(0, 9, True), "--seed": Num(0, 2**32 - 1, True),
               "--home": TEXT, "--speed": Num(0), "--gps-correlation-time": Num(0),
               "--rate": Num(1, 1e4), "--plant-dt": Num(1e-6, 0.1), "--stall-timeout": Num(1e-3),
               "--channel-map": TEXT, "--legacy": FLAG, "--live": FLAG,
               "--live-port": Num(0, 65535, True), "--no-gps": FLAG,
               "--mocap-port": Num(1, 65535, True), "--mocap-noise": Num(0, 1),
               "--mocap-latency": Num(0, 1)}

COMMANDS: dict[tuple[str, ...], Command] = {
    ("model", "show"): Command(("model", "show"), {"--vehicle": VEH, "--toml": FLAG}),
    ("model", "trim"): Command(("model", "trim"), {"--vehicle": VEH, "--json": FLAG}),
    ("model", "linearize"): Command(("model", "linearize"), {"--vehicle": VEH, "--json": FLAG}),
    # the quick recording is too short to identify from: a valid run ends with exit 2 too
    ("model", "identify"): Command(
        ("model", "identify", "{logs}", "--out", "{out}"),
        {"logs": IN, "--vehicle": VEH, "--out": OUT, "--report": OUT, "--json": FLAG},
        ok=(0, 2), examples=8),
    ("model", "validate"): Command(
        ("model", "validate", "{log}"),
        {"log": IN, "--vehicle": VEH, "--out": OUT, "--json": FLAG}, ok=(0, 2), examples=8),
    ("mixer", "check"): Command(("mixer", "check", "{files}"), {"files": IN, "--quiet": FLAG}),
    ("mixer", "eval"): Command(
        ("mixer", "eval", "{file}"),
        {"file": IN, "--roll": Num(), "--pitch": Num(), "--yaw": Num(), "--thrust": Num(),
         "--control": TEXT, "--pwm-min": TEXT, "--pwm-max": TEXT, "--pwm-disarmed": TEXT,
         "--motors": Num(0, 4, True), "--json": FLAG}),
    ("mixer", "show"): Command(("mixer", "show", "{file}"), {"file": IN, "--json": FLAG}),
    ("mixer", "compare"): Command(("mixer", "compare", "{a}", "{b}"),
                                  {"a": IN, "b": IN, "--all": FLAG, "--json": FLAG}),
    ("mixer", "generate"): Command(
        ("mixer", "generate", "--out", "{out}"),
        {"--vehicle": VEH, "--out": OUT, "--px4": CHOICE, "--layout": CHOICE,
         "--mixer-name": TEXT, "--lateral-forces": FLAG, "--px4-default-gains": FLAG,
         "--mocap": FLAG, "--companion-tilts": FLAG}),
    ("control", "design"): Command(
        ("control", "design"),
        {"--vehicle": VEH, "--weights": CHOICE, "--rate": Num(1, 1e4), "--ideal": FLAG,
         "--json": FLAG}, examples=6),
    ("control", "px4-gains"): Command(
        ("control", "px4-gains"),
        {"--vehicle": VEH, "--px4": CHOICE, "--rate": Num(50, 2000),
         "--gyro-cutoff": Num(0, 1000), "--dgyro-cutoff": Num(0, 1000), "--json": FLAG},
        examples=6),
    ("sim", "run"): Command(
        ("sim", "run", "{scenario}", "--out", "{out}", "--no-plots"),
        {"scenario": IN, "--out": OUT, "--seed": Num(0, 2**32 - 1, True), "--vehicle": VEH,
         "--controller": CHOICE, "--mixer": IN, "--aux-mixer": IN, "--estimator": CHOICE,
         "--no-gps-altitude": FLAG, "--thrust-model-error": Num(-0.9, 10),
         "--weights": CHOICE, "--attitude-rate": Num(1, 1e5), "--altitude-rate": Num(1, 1e5),
         "--plant-rate": Num(1, 1e5), "--tilt-compensation": CHOICE, "--no-plots": FLAG,
         "--png": FLAG, "--json": FLAG, "--live": FLAG, "--live-port": Num(0, 65535, True),
         "--design-vehicle": VEH, "--companion": FLAG},
        examples=8),
    ("sim", "scenarios"): Command(("sim", "scenarios"), {}),
    ("sim", "campaign"): Command(
        ("sim", "campaign", "{file}", "--out", "{out}", "--no-progress"),
        {"file": IN, "--out": OUT, "--samples": Num(1, 1_000_000, True),
         "--workers": Num(1, 256, True), "--scheduler": TEXT, "--engine": CHOICE,
         "--no-progress": FLAG}, hostile_only=True, examples=4, seconds=15.0,
        refusal=("--samples", "0")),
    ("sitl", "bridge"): Command(
        ("sitl", "bridge", "--port", "0", "--accept-timeout", "0.2", "--no-record"),
        {**COMMON_SITL, "--host": TEXT, "--port": Num(0, 65535, True), "--airframe": IN,
         "--free-run": FLAG, "--stall-action": CHOICE, "--on-disconnect": CHOICE,
         "--duration": Num(0, 1e6), "--record": OUT, "--no-record": FLAG,
         "--record-every": Num(1, None, True), "--bad-controls": CHOICE, "--gps-rate": Num(0, 1e4),
         "--no-noise": FLAG, "--accept-timeout": Num(0, tried=1.0), "--summary": OUT,
         "--ready-file": OUT},
        ok=(0, 1), examples=6, seconds=5.0, drop={"--record": ("--no-record",)}),
    ("sitl", "run"): Command(
        ("sitl", "run", "--px4", "{px4}", "--no-netns", "--no-report", "--out", "{out}"),
        {**COMMON_SITL, "--px4": IN, "--airframe": IN, "--mixer": IN, "--maneuver": CHOICE,
         "--out": OUT, "--client": CHOICE, "--no-netns": FLAG, "--timeout": Num(1),
         "--keep-workdir": FLAG, "--no-report": FLAG, "--companion": FLAG,
         "--no-companion": FLAG, "--kill-companion-at": Num(0), "--leave-offboard-at": Num(0)},
        ok=(0, 1), hostile_only=True, examples=2, seconds=4.0, refusal=("--instance", "10")),
    ("companion",): Command(
        ("companion", "--connect", "udpin://127.0.0.1:14991", "--maneuver", "hover",
         "--duration", "0.2"),
        {"--connect": TEXT, "--vehicle": VEH, "--maneuver": CHOICE, "--waypoints": IN,
         "--forward-setpoints": FLAG, "--gcs": TEXT, "--rate": Num(1, 1000),
         "--max-lateral-force": Num(0), "--duration": Num(0, tried=1.0), "--engage": FLAG,
         "--record": OUT, "--mocap": TEXT, "--px4-servos": TEXT},
        examples=6, seconds=10.0, drop={"--waypoints": ("--maneuver", "hover"),
                                        "--forward-setpoints": ("--maneuver", "hover")}),
    ("demo",): Command(("demo", "--out", "{out}"),
                       {"--out": OUT, "--vehicle": VEH, "--seeds": Num(1, 1000, True),
                        "--jobs": Num(1, None, True), "--png": FLAG}, hostile_only=True, examples=4,
                       seconds=4.0, refusal=("--seeds", "0")),
    ("log", "info"): Command(("log", "info", "{file}"), {"file": IN, "--json": FLAG}),
    ("log", "report"): Command(
        ("log", "report", "{files}", "--out", "{out}", "--no-plots"),
        {"files": IN, "--out": OUT, "--jobs": Num(1, 64, True), "--scheduler": TEXT,
         "--no-plots": FLAG, "--png": FLAG,
         "--attitude": CHOICE, "--strict": FLAG, "--tiltquad": FLAG, "--generic": FLAG},
        examples=6),
    ("log", "compare"): Command(
        ("log", "compare", "{a}", "{b}"),
        {"a": IN, "b": IN, "--json": OUT, "--attitude": CHOICE, "--out": OUT}, examples=6),
    ("log", "export"): Command(
        ("log", "export", "{file}", "--to", "csv", "--out", "{out}"),
        {"file": IN, "--to": CHOICE, "--out": OUT}, examples=8),
}

#: cases known to fail, each to be fixed in its command's own module (none today):
#: (command words, options) -> (reason, run); ``run=False`` where a failure starts a long run
FAILING_TODAY: list[tuple[tuple[str, ...], tuple[str, ...], str, bool]] = []
XFAIL = {path + (option,): (why, run) for path, options, why, run in FAILING_TODAY
         for option in options}


# -- the argparse tree -----------------------------------------------------------------------
def leaf_parsers(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(command words, parser) of every leaf command."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
        return
    for name, sub in subs[0].choices.items():
        yield from leaf_parsers(sub, path + (name,))


def option_names(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """Each option (first option string) or positional (dest) of a leaf parser."""
    return {(a.option_strings[0] if a.option_strings else a.dest): a for a in parser._actions
            if not isinstance(a, (argparse._HelpAction, argparse._VersionAction))}


def test_every_command_and_option_is_covered():
    tree = {path: set(option_names(p)) for path, p in leaf_parsers(build_parser())}
    covered = {path: set(c.options) for path, c in COMMANDS.items()}
    assert set(tree) == set(covered), "commands: " + str(set(tree) ^ set(covered))
    for path, names in tree.items():
        assert names == covered[path], f"{' '.join(path)}: options not covered " \
            f"{sorted(names - covered[path])}, gone {sorted(covered[path] - names)}"


# -- files -----------------------------------------------------------------------------------
SUFFIXES = ("", ".toml", ".mix", ".ulg", ".tlog", ".mcap")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    """Valid quick inputs and hostile files, made once."""
    d = tmp_path_factory.mktemp("inputs")
    (d / "short.toml").write_text(SHORT_SCENARIO)
    (d / "campaign.toml").write_text('name = "c"\nscenarios = ["short.toml"]\nsamples = 1\n')
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        assert main(["sim", "run", str(d / "short.toml"), "--out", str(d / "sim"),
                     "--no-plots"]) == 0
    mcap = d / "sim" / "run.mcap"
    build = d / "px4build"
    (build / "bin").mkdir(parents=True)
    (build / "etc" / "init.d-posix").mkdir(parents=True)
    (build / "bin" / "px4").write_text("#!/bin/sh\nexit 1\n")
    (build / "bin" / "px4").chmod(0o755)
    files = {"mixer": MIXERS / "tilt_quad.main.mix", "mixer8": MIXERS / "tilt_quad_main8.main.mix",
             "scenario": d / "short.toml", "mcap": mcap, "px4": build,
             "campaign": d / "campaign.toml"}
    (d / "folder").mkdir()
    (d / "folder.mcap").mkdir()
    files["folder"], files["folder.mcap"] = d / "folder", d / "folder.mcap"
    data = mcap.read_bytes()
    for suffix in SUFFIXES:
        for what, content in (("empty", b""), ("binary", bytes(range(256)) * 8),
                              ("garbage", "garbage [[ = \n\u00e9 = \x7f\n S: 9 9\n".encode()),
                              ("truncated", data[: len(data) // 2])):
            p = d / f"{what}{suffix}"
            p.write_bytes(content)
            files[p.name] = p
    return files


VALID = {"files": "mixer", "file": "mixer", "a": "mixer", "b": "mixer8", "scenario": "scenario",
         "logs": "mcap", "log": "mcap"}
LOG_VALID = {"files": "mcap", "file": "mcap", "a": "mcap", "b": "mcap"}
CAMPAIGN_VALID = {"file": "campaign"}
NOT_THERE = ["missing", "missing.toml", "missing.mcap", "no/such/folder/x.mix"]


def hostile_files(inputs: dict[str, Path]):
    hostile = sorted(k for k in inputs if k.startswith(("folder", "empty", "binary", "garbage",
                                                        "truncated")))
    return st.one_of(st.sampled_from(hostile).map(lambda k: str(inputs[k])),
                     st.sampled_from(NOT_THERE + [""]))


def hostile_outputs(hostile_only: bool):
    # an output under a folder that does not exist yet is valid: only quick commands get it
    outs = ["existing-file", PROC_OUT, "", "/proc/self/status"] + \
        ([] if hostile_only else ["not/yet/there/out", "read-only/out"])
    return st.sampled_from(outs)


JUNK = ["", " ", "x", "-", "--", "-x", "nan", "0", "-1", "1e999", "\u00e9\u00e9", "a,b", "1:2",
        "=", "9:9=1", "99999999999999999999", "-6.4e-05"]


def hostile_numbers(kind: Num, hostile_only: bool):
    special = ["nan", "-nan", "inf", "-inf", "1e999", "-1e999", "", " ", "x", "1,5", "0x10",
               "\u0661", "1e308", "-1e308"]
    if kind.integer:
        special += ["1.5", "1e3", str(2**64), str(-(2**64))]
    if kind.lo is not None:
        special += [repr(kind.lo - 1), repr(-abs(kind.lo) - 1e-3)] + \
            (["-1", "0"] if kind.lo > 0 else ["-1"])
    if kind.hi is not None:
        special += [repr(kind.hi * 10 + 1), str(int(kind.hi) * 1000 + 1)]
    if hostile_only:                 # only what must be refused: a valid one would run long
        return st.sampled_from([v for v in special if outside(kind, v) or not parses(kind, v)])
    anything = st.one_of(st.floats().map(repr), st.integers(-(2**70), 2**70).map(str),
                         st.sampled_from(["0", "-0", "1", "-1", "-6.4e-05", "2", "100"]))
    return st.one_of(st.sampled_from(special), anything).filter(lambda v: not waits(kind, v))


def waits(kind: Num, value: str) -> bool:
    """Whether ``value`` is a valid number above ``kind.tried`` (a wait that long)."""
    return kind.tried is not None and parses(kind, value) and not outside(kind, value) \
        and float(value) > kind.tried


TEXTS = st.one_of(st.sampled_from(JUNK),
                  st.text(st.characters(blacklist_characters="\x00",
                                        blacklist_categories=("Cs",)), max_size=12))


def explicit(kind, command: Command, inputs) -> list[str]:
    """The hostile values every run tries, besides the drawn ones."""
    if isinstance(kind, Num):
        return ["nan", "-1", "inf"] + (["0"] if kind.lo is not None and kind.lo > 0 else [])
    if kind is IN:
        return ["", str(inputs["folder"]), str(inputs["binary"]), "missing.toml"]
    if kind is OUT:
        return ["existing-file", PROC_OUT, ""]
    return ["", "-x"]


def strategy(kind, command: Command, inputs):
    if isinstance(kind, Num):
        return hostile_numbers(kind, command.hostile_only)
    if kind is IN:
        return hostile_files(inputs)
    if kind is OUT:
        return hostile_outputs(command.hostile_only)
    return TEXTS


# -- running the CLI -------------------------------------------------------------------------
class Hang(Exception):
    """The command did not end within its time bound."""


@dataclass
class Outcome:
    code: int
    out: str
    err: str


def run_cli(argv: list[str], seconds: float) -> Outcome:
    """``main(argv)`` in-process with output captured and a wall-clock bound (SIGALRM; the
    timer already running, pytest-timeout's, is put back with what is left of it)."""
    def alarm(signum, frame):
        raise Hang(f"no answer within {seconds:g} s: {argv}")

    old = signal.signal(signal.SIGALRM, alarm)
    t0 = time.monotonic()
    outer, _ = signal.setitimer(signal.ITIMER_REAL, seconds)
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 2
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        if outer > 0:
            signal.setitimer(signal.ITIMER_REAL, max(outer - (time.monotonic() - t0), 1e-3))
    return Outcome(code, out.getvalue(), err.getvalue())


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def fill(command: Command, option: str, value: str | None, inputs, cwd: Path,
         joined: bool) -> tuple[list[str], list[Path]]:
    """The argv of one case and the output paths it names."""
    valid = dict(VALID, **(LOG_VALID if command.base[0] == "log" else {}),
                 **(CAMPAIGN_VALID if command.base[:2] == ("sim", "campaign") else {}))
    words, outs = [], []
    for w in command.base:
        if w.startswith("{"):
            name = w[1:-1]
            if name == option:
                words.append(value)
            elif name in ("out",):
                words.append(str(cwd / "out"))
            else:
                words.append(str(inputs[valid.get(name, name)]))
        else:
            words.append(w)
    if option.startswith("--"):
        for extra in command.drop.get(option, ()):
            words.remove(extra)
        kind = command.options[option]
        if option in words:                  # replace the base value
            i = words.index(option)
            del words[i:i + (1 if kind is FLAG else 2)]
        if kind is FLAG:
            words.append(option)
        else:
            words += [f"{option}={value}"] if joined else [option, value]
    for opt, kind in command.options.items():
        if kind is OUT and opt in words:
            outs.append(Path(words[words.index(opt) + 1]))
        elif kind is OUT and any(w.startswith(opt + "=") for w in words):
            outs.append(Path(next(w for w in words if w.startswith(opt + "="))[len(opt) + 1:]))
    return words, outs


def names_of(option: str, action: argparse.Action) -> list[str]:
    """How an error may name the option: --opt-name, opt_name, "opt name"; a positional by
    its metavar (the word argparse uses)."""
    if not option.startswith("-"):
        return [str(action.metavar or option)]
    words = option.lstrip("-")
    return [option] + ([words.replace("-", "_"), words.replace("-", " ")] if "-" in words
                       else [])


def parses(kind: Num, value: str) -> bool:
    """Whether argparse's ``int``/``float`` reads ``value``."""
    try:
        (int if kind.integer else float)(value)
    except ValueError:
        return False
    return True


def outside(kind: Num, value: str | None) -> bool:
    """Whether ``value`` is a number outside the option's valid range."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        return False
    return not math.isfinite(x) or (kind.lo is not None and x < kind.lo) \
        or (kind.hi is not None and x > kind.hi)


def judge(res: Outcome, command: Command, option: str, action: argparse.Action,
          value: str | None, files: list[str]) -> None:
    """Exit 0 (or the command's other normal codes), or 2 with a line naming the option,
    the file given to it, or (a valid flag turning a note into an error) one of ``files``."""
    assert "Traceback" not in res.err, res.err
    assert res.code in command.ok + (2,), f"exit status {res.code}: {res.err[-600:]}"
    kind = command.options[option]
    if isinstance(kind, Num) and outside(kind, value):
        assert res.code == 2, f"{option} {value}: accepted, outside {kind.lo}..{kind.hi}"
    if res.code == 2:
        assert "usage:" not in res.err, res.err
        names = names_of(option, action) + ([value] if value and command.options[option]
                                            in (IN, OUT) else []) + files
        lines = [ln for ln in res.err.splitlines() if "error" in ln.lower()
                 or any(n and ln.startswith(n) for n in names)]     # FILE:LINE: message
        assert any(re.search(rf"(?<![\w-]){re.escape(n)}(?![\w-])", ln)
                   for ln in lines for n in names if n), \
            f"no error line names {names}: {res.err[-600:]}"


def cases():
    for path, command in COMMANDS.items():
        for option in command.options:
            why, run = XFAIL.get(path + (option,), (None, True))
            marks = [pytest.mark.xfail(strict=False, reason=why, run=run)] if why else []
            yield pytest.param(path, option, marks=marks,
                               id=" ".join(path) + " " + option)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("path,option", list(cases()))
def test_hostile_value_is_refused_or_handled(path, option, inputs, tmp_path, monkeypatch):
    command = COMMANDS[path]
    action = option_names(dict(leaf_parsers(build_parser(path[0])))[path])[option]
    kind = command.options[option]
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    counter = iter(range(10**6))

    def one(value: str | None, joined: bool, extra: tuple[str, ...] = ()) -> None:
        cwd = tmp_path / f"case{next(counter)}"
        cwd.mkdir()
        (cwd / "existing-file").write_text("not a folder\n")
        (cwd / "read-only").mkdir(mode=0o555)     # (root writes there all the same)
        monkeypatch.chdir(cwd)
        if value == "existing-file":
            value = str(cwd / "existing-file")
        before, inputs_before = tree(cwd), tree(inputs["scenario"].parent)
        argv, outs = fill(command, option, value, inputs, cwd, joined)
        res = run_cli(argv + list(extra), command.seconds)
        assert not extra or (res.code == 2 and extra[0] in res.err), res.err
        files = [w for w in argv if command.options[option] is FLAG and Path(w).is_file()] \
            + list(extra[:1])
        judge(res, command, option, action, value, files)
        allowed = [o if o.is_absolute() else cwd / o for o in outs]
        new = {cwd / p for p in tree(cwd) - before}
        stray = [p for p in new
                 if not any(p == a or a in p.parents or p in a.parents for a in allowed)]
        assert not stray, f"{argv}: wrote {sorted(map(str, stray))}"
        assert tree(inputs["scenario"].parent) == inputs_before, f"{argv}: wrote into inputs"
        shutil.rmtree(cwd, ignore_errors=True)

    if kind is FLAG:
        # a flag alone would be a long run: it is parsed, and the run refused by another option
        one(None, False, command.refusal if command.hostile_only else ())
        return

    @settings(max_examples=command.examples, deadline=None, database=None,
              phases=[Phase.explicit, Phase.generate],
              derandomize=bool(os.environ.get("CI")),
              suppress_health_check=list(HealthCheck))
    @given(value=strategy(kind, command, inputs), joined=st.booleans())
    def check(value: str, joined: bool) -> None:
        one(value, joined)

    for value in explicit(kind, command, inputs):
        check = example(value=value, joined=False)(check)
    check()


# -- the refusals every user met, one by one --------------------------------------------------
KNOWN = [
    (["control", "design", "--rate", "0"], "--rate"),
    (["control", "design", "--rate", "-40"], "--rate"),
    (["control", "design", "--rate", "nan"], "--rate"),
    (["sim", "run", "{scenario}", "--out", "{out}", "--seed", "-1"], "--seed"),
    (["sim", "run", "{scenario}", "--out", "{out}", "--attitude-rate", "nan"], "--attitude-rate"),
    (["sim", "run", "{scenario}", "--out", "{out}", "--plant-rate", "0"], "--plant-rate"),
    (["sim", "run", "{scenario}", "--out", "{out}", "--plant-rate", "-1000"], "--plant-rate"),
    (["sim", "run", "{binary.toml}", "--out", "{out}"], "binary.toml"),
    (["sim", "run", "{long}", "--out", "{out}"], "duration"),
    (["mixer", "eval", "{mixer}", "--pwm-min", "2000", "--pwm-max", "1000"], "--pwm-min"),
    (["mixer", "eval", "{mixer}", "--control", "9:9=0.1"], "--control"),
    (["model", "show", "--vehicle", "{folder}"], "is a folder"),
    (["control", "design", "--vehicle", "{folder}"], "is a folder"),
    (["demo", "--out", "{existing}"], "existing-file"),
    (["demo", "--out", PROC_OUT], str(Path(PROC_OUT).parent)),
    (["log", "report", "{mcap}", "--out", "{out}", "--jobs", "0"], "--jobs"),
    (["log", "report", "{mcap}", "--out", "{out}", "--jobs", "-2"], "--jobs"),
]


@pytest.mark.parametrize("argv, named", KNOWN)
def test_known_bad_input_is_refused_on_one_line(argv, named, inputs, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "existing-file").write_text("a file\n")
    long = tmp_path / "long.toml"
    long.write_text('name = "long"\nduration = 1e9\n')
    where = {**{k: str(v) for k, v in inputs.items()}, "out": str(tmp_path / "out"),
             "long": str(long), "existing": str(tmp_path / "existing-file")}
    res = run_cli([where[w[1:-1]] if w.startswith("{") else w for w in argv], 20.0)
    lines = res.err.strip().splitlines()
    assert res.code == 2 and len(lines) == 1 and named in lines[0], res.err
    assert "Traceback" not in res.err and not (tmp_path / "out").exists()


def test_negative_numbers_as_python_prints_them(capsys):
    """``--pitch -6.4e-05`` is the value -6.4e-05 (argparse alone takes it for an option)."""
    mixer = str(MIXERS / "tilt_quad.main.mix")
    spaced = run_cli(["mixer", "eval", mixer, "--json", "--pitch", "-6.4e-05", "--yaw", "-.5",
                      "--roll", "-1E-3"], 20.0)
    joined = run_cli(["mixer", "eval", mixer, "--json", "--pitch=-6.4e-05", "--yaw=-0.5",
                      "--roll=-0.001"], 20.0)
    assert spaced.code == joined.code == 0, spaced.err
    assert spaced.out == joined.out
    import json

    controls = json.loads(spaced.out)["controls"]
    assert (controls["pitch"], controls["yaw"], controls["roll"]) == (-6.4e-05, -0.5, -0.001)
    # an infinity is a value too, refused as one; a real unknown option stays an option error
    res = run_cli(["mixer", "eval", mixer, "--pitch", "-inf"], 20.0)
    assert res.code == 2 and "--pitch -inf: not a finite number" in res.err
    res = run_cli(["mixer", "eval", mixer, "--pitch", "-x"], 20.0)
    assert res.code == 2 and "--pitch: expected one argument" in res.err


def test_control_design_suggests_only_options_it_has(tmp_path):
    """A vehicle the LQRs cannot control: the advice names options of the command it names."""
    res = run_cli(["control", "design", "--vehicle",
                   str(REPO / "tests" / "data" / "tricopter_yaw_servo.toml")], 60.0)
    assert res.code == 2 and "controllability rank" in res.err
    parsers = dict(leaf_parsers(build_parser()))
    for m in re.finditer(r"(?:'(sim run) )?(--[a-z-]+)", res.err):
        command = tuple(m.group(1).split()) if m.group(1) else ("control", "design")
        assert m.group(2) in option_names(parsers[command]), (m.group(0), res.err)


def test_log_export_default_is_the_current_folder(inputs, tmp_path, monkeypatch):
    """``log export FILE --to csv|mcap`` without --out: the current folder, named after FILE,
    as its --help says; nothing lands beside FILE."""
    src = tmp_path / "logs"
    src.mkdir()
    shutil.copy(inputs["mcap"], src / "run.mcap")
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    for to in ("csv", "mcap"):
        res = run_cli(["log", "export", str(src / "run.mcap"), "--to", to], 60.0)
        assert res.code == 0, res.err
    assert "current folder" in option_names(dict(leaf_parsers(build_parser()))[
        ("log", "export")])["--out"].help
    assert sorted(p.name for p in src.iterdir()) == ["run.mcap"]
    assert sorted(p.name for p in here.iterdir()) == ["run.mcap", "run_csv"]
    assert any((here / "run_csv").glob("*.csv"))
