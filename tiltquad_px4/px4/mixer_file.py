"""Read, check and evaluate PX4 legacy mixer files (PX4 <= v1.13) with PX4's own semantics.

What PX4 does, and what this module reproduces (``src/lib/mixer``, ``mixer_load.c``):

* Only lines whose first character is an ASCII capital letter and whose second is ``:`` are
  kept (``load_mixer_file``); everything else is comment. Runs of spaces are compacted and the
  kept lines must fit PX4's 2048-byte ``mixer load`` buffer.
* ``M: n`` starts a summing mixer with ``n >= 1`` inputs (``M: 0`` is rejected). An optional
  ``O: <-ve> <+ve> <offset> <lower> <upper> [<traversal>]`` line follows (default
  ``10000 10000 0 -10000 10000 0``), then ``n`` lines ``S: <group> <index> <-ve> <+ve> <offset>
  <lower> <upper>``. Integers are in 1/10000.
* Scaler (``SimpleMixer::scale``): ``y = x*neg + offset`` if ``x < 0`` else ``x*pos + offset``,
  then clamped to ``[lower, upper]``. Each input is read from its control group/index, clamped
  to -1..1 (``MixingOutput::controlCallback``), scaled and clamped by its ``S:`` scaler; the sum
  goes through the ``O:`` scaler. Arithmetic is single precision, as on the autopilot.
* ``Z:`` is the null mixer: one output with no value (NaN), which the output driver turns into
  the channel's disarmed PWM.
* ``R:`` (multirotor) and ``H:`` (helicopter) mixers are recognised but not evaluated here.
* PWM (``output_limit_calc``): ``pwm = v*(max-min)/2 + (max+min)/2`` (the second half in
  integer arithmetic), truncated to an integer and clamped to ``[min, max]``.

Check rules that go beyond what PX4 itself rejects are there because PX4 would silently misread
the file (a scaler count that does not match ``M:``, stray ``S:``/``O:`` lines, unknown tags,
extra fields, a missing final newline).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tiltquad_px4.errors import UserError

__all__ = ["control_name", "CONTROL_NAMES", "ControlInput", "DEFAULT_OUTPUT", "Diagnostic",
           "LIMIT_RAW", "LINE_BUFFER_BYTES", "LOAD_BUFFER_BYTES", "MixerFile", "MixerFileError",
           "N_CONTROL_GROUPS", "N_CONTROL_INDICES", "NullMixer", "parse_mixer_text", "pwm_exact",
           "pwm_from_output", "read_mixer_file", "Scaler", "SimpleMixer", "UnsupportedMixer"]

#: PX4 ``mixer load`` reads the kept lines into a buffer of this many bytes (``mixer.cpp``)
LOAD_BUFFER_BYTES = 2048
#: ``load_mixer_file`` reads lines with ``fgets`` into a buffer of this many bytes
LINE_BUFFER_BYTES = 120
#: control groups PX4 documents (0 attitude .. 6 payload) and inputs per group
N_CONTROL_GROUPS = 7
N_CONTROL_INDICES = 8
#: limits PX4's ``SimpleMixer::scale_check`` accepts are +-1.001; offsets and limits beyond
#: +-1 make no difference to an output that the driver clamps to -1..1, so they are refused.
LIMIT_RAW = 10000

CONTROL_NAMES = {
    (0, 0): "roll", (0, 1): "pitch", (0, 2): "yaw", (0, 3): "thrust",
    (0, 4): "flaps", (0, 5): "spoilers", (0, 6): "airbrakes", (0, 7): "gear",
    (3, 0): "rc roll", (3, 1): "rc pitch", (3, 2): "rc yaw", (3, 3): "rc throttle",
    (3, 4): "rc mode", (3, 5): "rc aux1", (3, 6): "rc aux2", (3, 7): "rc aux3",
}

_INT = re.compile(r"[+-]?[0-9]+\Z")
_OUTPUT_TAG = re.compile(r"#?\s*@output\s+(\S+)\s*(.*)")


def control_name(group: int, index: int) -> str:
    """Human name of control ``group``/``index`` (section 4.2 of the PX4 interface notes)."""
    return CONTROL_NAMES.get((group, index), f"group {group} index {index}")


@dataclass(frozen=True)
class Scaler:
    """A PX4 mixer scaler in file units (1/10000) with its line number."""

    negative: int
    positive: int
    offset: int
    lower: int
    upper: int
    line: int | None = None  #: None for the default output scaler

    @property
    def values(self) -> tuple[float, float, float, float, float]:
        """(negative, positive, offset, lower, upper) as PX4 holds them (float32 of raw/10000)."""
        d = np.float32(10000.0)
        return tuple(float(np.float32(x) / d) for x in (  # type: ignore[return-value]
            self.negative, self.positive, self.offset, self.lower, self.upper))

    def apply(self, x: float) -> float:
        """``SimpleMixer::scale``: piecewise-linear scale, offset, clamp (single precision)."""
        neg, pos, off, lo, hi = (np.float32(v) for v in self.values)
        x32 = np.float32(x)
        y = x32 * neg + off if x32 < 0 else x32 * pos + off
        y = np.float32(y)
        if y < lo:
            y = lo
        elif y > hi:
            y = hi
        return float(y)

    def is_default_output(self) -> bool:
        return (self.negative, self.positive, self.offset, self.lower, self.upper) == (
            10000, 10000, 0, -10000, 10000)


DEFAULT_OUTPUT = Scaler(10000, 10000, 0, -10000, 10000, None)


@dataclass(frozen=True)
class ControlInput:
    """One ``S:`` line: which control it reads and how it scales it."""

    group: int
    index: int
    scaler: Scaler
    note: str = ""  #: '#' comment lines directly above the S: line (generated files explain here)

    @property
    def name(self) -> str:
        return control_name(self.group, self.index)


@dataclass(frozen=True)
class SimpleMixer:
    """``M:`` summing mixer: one output."""

    line: int
    inputs: tuple[ControlInput, ...]
    output: Scaler
    traversal: int = 0  #: O: 6th field, minimum time lower -> upper in 1/10000 s (slew limit)
    label: str = ""  #: the comment text just above the block, e.g. "Motor 1"

    kind = "simple"

    def mix(self, controls: dict[tuple[int, int], float]) -> float:
        """Output in -1..1 for the given controls (missing controls are 0), as PX4 mixes it."""
        total = np.float32(0.0)
        for c in self.inputs:
            x = float(np.clip(controls.get((c.group, c.index), 0.0), -1.0, 1.0))
            total = np.float32(total + np.float32(c.scaler.apply(x)))
        return self.output.apply(float(total))


@dataclass(frozen=True)
class NullMixer:
    """``Z:`` null mixer: one output without a value (the driver sends the disarmed PWM)."""

    line: int
    label: str = ""
    kind = "null"

    def mix(self, controls: dict[tuple[int, int], float]) -> float:
        return math.nan


@dataclass(frozen=True)
class UnsupportedMixer:
    """``R:`` or ``H:`` mixer: recognised, not evaluated."""

    line: int
    tag: str
    text: str
    label: str = ""
    kind = "unsupported"


@dataclass(frozen=True)
class Diagnostic:
    path: str
    line: int
    message: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.message}"


class MixerFileError(UserError):
    """A mixer file PX4 would reject or misread; ``diagnostics`` lists every problem."""

    def __init__(self, diagnostics: list[Diagnostic]):
        self.diagnostics = diagnostics
        super().__init__("\n".join(str(d) for d in diagnostics))


@dataclass(frozen=True)
class MixerFile:
    """A parsed mixer file: its mixers in output order."""

    path: str
    mixers: tuple[SimpleMixer | NullMixer | UnsupportedMixer, ...]
    output_tags: tuple[tuple[str, str], ...] = ()  #: ("MAIN1", "motor 1") from @output comments
    warnings: tuple[Diagnostic, ...] = field(default=())
    load_bytes: int = 0  #: size of the compacted text PX4 loads

    @property
    def n_outputs(self) -> int:
        return len(self.mixers)

    def output_label(self, i: int) -> str:
        """Label of output ``i`` (0-based): its @output tag if present, else the block comment."""
        if len(self.output_tags) == len(self.mixers):
            port, text = self.output_tags[i]
            return f"{port} {text}".strip()
        return self.mixers[i].label or f"output {i + 1}"

    def controls_used(self) -> list[tuple[int, int]]:
        """All (group, index) pairs read by any simple mixer, sorted."""
        used = {(c.group, c.index) for m in self.mixers if isinstance(m, SimpleMixer)
                for c in m.inputs}
        return sorted(used)

    def evaluate(self, controls: dict[tuple[int, int], float]) -> list[float]:
        """Every output in -1..1 (NaN for a null mixer).

        Raises
        ------
        UserError
            If the file holds an ``R:``/``H:`` mixer, whose outputs this module cannot compute.
        """
        for m in self.mixers:
            if isinstance(m, UnsupportedMixer):
                raise UserError(f"{self.path}:{m.line}: {_unsupported_message(m)}")
        return [m.mix(controls) for m in self.mixers]  # type: ignore[union-attr]


def _unsupported_message(m: UnsupportedMixer) -> str:
    what = "multirotor" if m.tag == "R" else "helicopter"
    return (f"{m.tag}: {what} mixer ('{m.text}') is recognised but not supported: its outputs "
            "come from PX4's geometry tables, desaturation and thrust curve, which this tool "
            "does not reproduce")


def pwm_from_output(value: float, pwm_min: int = 1000, pwm_max: int = 2000,
                    pwm_disarmed: int = 900) -> int:
    """PWM in us that PX4's output driver sends for a mixer output (``output_limit_calc``).

    ``pwm = v*(max-min)/2 + (max+min)/2`` with the second term in integer arithmetic, truncated
    to an integer and clamped to [min, max]; a NaN output (null mixer) gives ``pwm_disarmed``.
    """
    if math.isnan(value):
        return int(pwm_disarmed)
    v = np.float32(value)
    eff = np.float32(v * np.float32(pwm_max - pwm_min) / np.float32(2.0)) + np.float32(
        (pwm_max + pwm_min) // 2)
    pwm = int(eff) if eff >= 0 else 0  # C float -> uint16 conversion truncates
    return max(pwm_min, min(pwm_max, pwm))


def pwm_exact(value: float, pwm_min: float = 1000, pwm_max: float = 2000) -> float:
    """The same mapping without integer truncation: ``v*(max-min)/2 + (max+min)/2``, clamped."""
    if math.isnan(value):
        return math.nan
    pwm = value * (pwm_max - pwm_min) / 2 + (pwm_max + pwm_min) / 2
    return float(min(pwm_max, max(pwm_min, pwm)))


# ----------------------------------------------------------------------------- parsing


@dataclass
class _Line:
    number: int
    text: str  #: without the line ending
    has_newline: bool

    @property
    def tag(self) -> str | None:
        t = self.text
        if len(t) >= 2 and "A" <= t[0] <= "Z" and t[1] == ":":
            return t[0]
        return None

    @property
    def body(self) -> str:
        return self.text[2:]


def _split_lines(text: str) -> list[_Line]:
    """Lines as PX4's ``fgets`` sees them: split on LF only; a trailing CR is dropped."""
    parts = text.split("\n")
    lines = []
    for i, p in enumerate(parts):
        last = i == len(parts) - 1
        if last and p == "":
            break
        lines.append(_Line(i + 1, p[:-1] if p.endswith("\r") else p, not last))
    return lines


class _Parser:
    def __init__(self, text: str, path: str):
        self.path = path
        self.lines = _split_lines(text)
        self.errors: list[Diagnostic] = []
        self.warnings: list[Diagnostic] = []
        self.pos = 0
        self.mixers: list[SimpleMixer | NullMixer | UnsupportedMixer] = []
        self.tags: list[tuple[str, str]] = []
        self.pending_label = ""
        self.pending_note: list[str] = []

    def err(self, line: int, msg: str) -> None:
        self.errors.append(Diagnostic(self.path, line, msg))

    def warn(self, line: int, msg: str) -> None:
        self.warnings.append(Diagnostic(self.path, line, msg))

    def ints(self, ln: _Line, names: list[str], optional: int = 0) -> list[int] | None:
        """The integer fields of a tag line, or None after reporting an error."""
        tokens = ln.body.split()
        need = len(names)
        if not (need - optional <= len(tokens) <= need):
            want = f"{need - optional} or {need}" if optional else f"{need}"
            self.err(ln.number, f"{ln.tag}: line needs {want} integer fields "
                     f"({' '.join(names)}), found {len(tokens)}")
            return None
        out = []
        for name, tok in zip(names, tokens, strict=False):
            if not _INT.match(tok):
                self.err(ln.number, f"{ln.tag}: field {name} is not an integer: '{tok}'")
                return None
            val = int(tok)
            if abs(val) > 2**31 - 1:
                self.err(ln.number, f"{ln.tag}: field {name} is out of range: {tok}")
                return None
            out.append(val)
        return out

    def scaler(self, ln: _Line, vals: list[int]) -> Scaler | None:
        neg, pos, off, lo, hi = vals
        ok = True
        for name, v in (("offset", off), ("lower limit", lo), ("upper limit", hi)):
            if abs(v) > LIMIT_RAW:
                why = ("PX4 rejects the mixer beyond +-10010 (scale_check: +-1.001)"
                       if abs(v) > LIMIT_RAW + 10 else
                       "PX4 tolerates up to +-10010 but its outputs are clamped to -1..1")
                self.err(ln.number, f"{ln.tag}: {name} {v} is out of -10000..10000; {why}")
                ok = False
        if lo > hi:
            self.err(ln.number, f"{ln.tag}: lower limit {lo} is above upper limit {hi}")
            ok = False
        return Scaler(neg, pos, off, lo, hi, ln.number) if ok else None

    def next_tagged(self) -> _Line | None:
        """Advance to the next tag line, collecting comments (labels, @output tags)."""
        while self.pos < len(self.lines):
            ln = self.lines[self.pos]
            if ln.tag is not None:
                return ln
            self.pos += 1
            stripped = ln.text.strip()
            if stripped.startswith("#") and not stripped.startswith("# @"):
                self.pending_note.append(stripped.lstrip("#").strip())
            elif not stripped:
                self.pending_note = []
            m = _OUTPUT_TAG.match(stripped)
            if m:
                self.tags.append((m.group(1), m.group(2).strip()))
                continue
            if len(stripped) >= 2 and "A" <= stripped[0] <= "Z" and stripped[1] == ":" and \
                    stripped[0] in "MOSZRH":
                self.warn(ln.number, f"'{stripped[:2]}' is indented: PX4 only reads tag lines "
                          "that start in the first column, so it ignores this line")
            if stripped and not stripped.startswith("#") and not set(stripped) <= set("=-*_ "):
                self.pending_label = stripped
        return None

    def take_label(self) -> str:
        label, self.pending_label = self.pending_label, ""
        return label

    def parse(self) -> MixerFile:
        if not self.lines or all(not ln.text.strip() for ln in self.lines):
            self.err(1, "empty file: no mixer definitions")
            raise MixerFileError(self.errors)
        while True:
            ln = self.next_tagged()
            if ln is None:
                break
            self.pos += 1
            tag = ln.tag
            if tag == "M":
                self.parse_simple(ln)
            elif tag == "Z":
                if ln.body.strip():
                    self.err(ln.number, f"Z: takes no fields, found '{ln.body.strip()}'")
                self.mixers.append(NullMixer(ln.number, self.take_label()))
            elif tag in ("R", "H"):
                self.mixers.append(UnsupportedMixer(ln.number, tag, ln.text.strip(),
                                                    self.take_label()))
                if tag == "H":  # the helicopter mixer's own T:/P:/S: lines belong to it
                    while (nxt := self.next_tagged()) is not None and \
                            nxt.tag not in ("M", "Z", "R", "H"):
                        self.pos += 1
            elif tag == "S":
                self.err(ln.number, "S: line outside a mixer: no M: line declares it "
                         "(check the M: count of the block above)")
            elif tag == "O":
                self.err(ln.number, "O: line outside a mixer: it must directly follow an M: line")
            else:
                self.err(ln.number, f"unknown tag '{tag}:': PX4 keeps every line that starts "
                         "with a capital letter and ':' and would misparse this one")
        self.final_checks()
        if self.errors:
            raise MixerFileError(self.errors)
        return MixerFile(self.path, tuple(self.mixers), tuple(self.tags), tuple(self.warnings),
                         self.load_bytes)

    def parse_simple(self, mline: _Line) -> None:
        label = self.take_label()
        vals = self.ints(mline, ["inputs"])
        if vals is None:
            return
        n = vals[0]
        if n <= 0:
            self.err(mline.number, f"M: {n} is rejected by PX4: a summing mixer needs at least "
                     "one S: line")
            return
        output = DEFAULT_OUTPUT
        traversal = 0
        ok = True
        nxt = self.next_tagged()
        if nxt is not None and nxt.tag == "O":
            self.pos += 1
            ov = self.ints(nxt, ["-ve", "+ve", "offset", "lower", "upper", "traversal"],
                           optional=1)
            if ov is None:
                ok = False
            else:
                sc = self.scaler(nxt, ov[:5])
                if sc is None:
                    ok = False
                else:
                    output = sc
                traversal = ov[5] if len(ov) == 6 else 0
        inputs: list[ControlInput] = []
        for _ in range(n):
            self.pending_note = []
            nxt = self.next_tagged()
            if nxt is None or nxt.tag != "S":
                where = f"line {nxt.number} is '{nxt.text.strip()[:20]}'" if nxt else \
                    "the file ends"
                self.err(mline.number, f"M: {n} declares {n} S: line(s) but only "
                         f"{len(inputs)} follow ({where})")
                return
            self.pos += 1
            sv = self.ints(nxt, ["group", "index", "-ve", "+ve", "offset", "lower", "upper"])
            if sv is None:
                ok = False
                continue
            g, i = sv[0], sv[1]
            if not 0 <= g < N_CONTROL_GROUPS:
                self.err(nxt.number, f"S: unknown control group {g} (PX4 groups are 0..6)")
                ok = False
            if not 0 <= i < N_CONTROL_INDICES:
                self.err(nxt.number, f"S: control index {i} is out of 0..7")
                ok = False
            sc = self.scaler(nxt, sv[2:])
            if sc is None:
                ok = False
                continue
            inputs.append(ControlInput(g, i, sc, " ".join(self.pending_note)))
        if ok:
            self.mixers.append(SimpleMixer(mline.number, tuple(inputs), output, traversal, label))

    def final_checks(self) -> None:
        tagged = [ln for ln in self.lines if ln.tag is not None]
        if not self.mixers and not self.errors:
            self.err(self.lines[-1].number, "no mixer definitions (M:, Z:, R: or H: lines) found")
        if tagged and not tagged[-1].has_newline:
            self.err(tagged[-1].number, "the file does not end with a newline: PX4 cannot finish "
                     "the last line and drops the mixer it belongs to")
        size = 1
        for ln in tagged:
            if len(ln.text) + 1 >= LINE_BUFFER_BYTES:
                self.err(ln.number, f"line is {len(ln.text)} characters long: PX4 reads lines in "
                         f"{LINE_BUFFER_BYTES}-byte pieces and would split it")
            size += len(re.sub(" {2,}", " ", ln.text)) + 1
        self.load_bytes = size
        if size >= LOAD_BUFFER_BYTES:
            self.err(tagged[-1].number, f"the mixer lines take {size} bytes after PX4 compacts "
                     f"spaces; 'mixer load' accepts at most {LOAD_BUFFER_BYTES - 1}")
        for m in self.mixers:
            if isinstance(m, UnsupportedMixer):
                self.err(m.line, _unsupported_message(m))


def parse_mixer_text(text: str, path: str = "<text>") -> MixerFile:
    """Parse mixer-file text.

    Raises
    ------
    MixerFileError
        With one ``FILE:LINE: message`` per problem.
    """
    return _Parser(text, path).parse()


def read_mixer_file(path: str | Path) -> MixerFile:
    """Read and parse a mixer file (see :func:`parse_mixer_text`)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise UserError(f"{p}: cannot read: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise UserError(f"{p}:{line}: not a text file (invalid UTF-8)") from None
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        raise UserError(f"{p}:{line}: not a text file (NUL byte)")
    return parse_mixer_text(text, str(p))
