"""Side-by-side comparison of two legacy mixer files, with an explanation of each difference.

Outputs are paired by position (output 1 with output 1, ...). For every control an output
reads, the comparison uses its small-signal gain ``d(output)/d(control)`` for positive inputs
(``O:`` positive scale times ``S:`` positive scale) and explains a difference by the first rule
that fits:

1. thrust: the PWM range that thrust 0..1 sweeps in each file;
2. the same size relative to the file's own thrust gain on that output (the factor is the
   thrust-range convention, e.g. 0..1 -> mid..max PWM versus 0..1 -> min..max PWM);
3. the same share of the output's largest coefficient (the output is scaled as a whole);
4. otherwise the shares differ, with both shares, and a note when a value is a round figure;
   a generated file's own comment above the ``S:`` line (its unrounded value and method) is
   quoted as well.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from tiltquad_px4.px4.mixer_file import (
    MixerFile,
    SimpleMixer,
    control_name,
    pwm_exact,
)

__all__ = ["Coefficient", "compare", "Comparison", "format_comparison", "REL_TOL", "THRUST"]

THRUST = (0, 3)
REL_TOL = 0.02  #: relative tolerance for "the same" in rules 2 and 3


@dataclass(frozen=True)
class Coefficient:
    """One (output, control) pair of a comparison."""

    output: int  #: 1-based
    control: tuple[int, int]
    a: float | None  #: gain in A, None if A's output does not read the control
    b: float | None
    explanation: str

    @property
    def name(self) -> str:
        return control_name(*self.control)

    @property
    def differs(self) -> bool:
        a = 0.0 if self.a is None else self.a
        b = 0.0 if self.b is None else self.b
        return abs(a - b) > 0.5e-4


@dataclass(frozen=True)
class Comparison:
    a: MixerFile
    b: MixerFile
    coefficients: tuple[Coefficient, ...]
    notes: tuple[str, ...]  #: output-level remarks (counts, O: scalers, null mixers)


def _gains(m: SimpleMixer) -> dict[tuple[int, int], float]:
    out: dict[tuple[int, int], float] = {}
    o_pos = m.output.values[1]
    for c in m.inputs:
        out[(c.group, c.index)] = out.get((c.group, c.index), 0.0) + o_pos * c.scaler.values[1]
    return out


def _notes(m: SimpleMixer) -> dict[tuple[int, int], str]:
    return {(c.group, c.index): c.note for c in m.inputs if c.note}


def _thrust_pwm(m: SimpleMixer) -> tuple[float, float]:
    lo = pwm_exact(m.mix({THRUST: 0.0}))
    hi = pwm_exact(m.mix({THRUST: 1.0}))
    return lo, hi


def _round_figure(x: float) -> bool:
    raw = round(x * 10000)
    return raw != 0 and raw % 500 == 0


def _explain(ctrl: tuple[int, int], a: float | None, b: float | None, ma: SimpleMixer,
             mb: SimpleMixer, note_b: str) -> str:
    ga, gb = _gains(ma), _gains(mb)
    if ctrl == THRUST:
        (a0, a1), (b0, b1) = _thrust_pwm(ma), _thrust_pwm(mb)
        text = (f"thrust 0..1 drives A from {a0:.0f} to {a1:.0f} us, B from {b0:.0f} to "
                f"{b1:.0f} us")
        if abs(a0 - 1500) < 1 and abs(a1 - 2000) < 1:
            text += " (A idles the motor at mid-range: thrust scaler 10000 10000)"
        return text
    va = 0.0 if a is None else a
    vb = 0.0 if b is None else b
    max_a = max((abs(x) for k, x in ga.items() if k != THRUST), default=0.0)
    max_b = max((abs(x) for k, x in gb.items() if k != THRUST), default=0.0)
    share_a = va / max_a if max_a else 0.0
    share_b = vb / max_b if max_b else 0.0
    quote = f"; B: {note_b}" if note_b else ""
    if a is None or va == 0:
        return f"only in B ({share_b:+.3f} of B's largest coefficient){quote}"
    if b is None or vb == 0:
        return f"only in A ({share_a:+.3f} of A's largest coefficient)"
    if va * vb < 0:
        return f"opposite sign{quote}"
    ratio = vb / va
    ta, tb = ga.get(THRUST, 0.0), gb.get(THRUST, 0.0)
    if ta and tb and abs(ratio - tb / ta) <= REL_TOL * abs(tb / ta):
        return (f"x{ratio:.3f}: the same size relative to each file's thrust gain "
                f"(A {va / ta:+.4f}, B {vb / tb:+.4f} per unit thrust gain); the factor is the "
                f"thrust-range convention{quote}")
    if abs(share_a - share_b) <= REL_TOL:
        return (f"x{ratio:.3f}: the same share of the output's largest coefficient "
                f"({share_a:+.3f}); the output is scaled as a whole{quote}")
    text = (f"x{ratio:.3f}: share of the output's largest coefficient differs: A {share_a:+.3f}, "
            f"B {share_b:+.3f}")
    if _round_figure(va) and not _round_figure(vb):
        text += " (A's value is a round figure)"
    return text + quote


def compare(a: MixerFile, b: MixerFile) -> Comparison:
    """Pair the outputs of ``a`` and ``b`` and explain every coefficient that differs."""
    notes: list[str] = []
    if a.n_outputs != b.n_outputs:
        notes.append(f"A has {a.n_outputs} outputs, B has {b.n_outputs}; only the first "
                     f"{min(a.n_outputs, b.n_outputs)} are paired")
    coefs: list[Coefficient] = []
    for i in range(min(a.n_outputs, b.n_outputs)):
        ma, mb = a.mixers[i], b.mixers[i]
        if not (isinstance(ma, SimpleMixer) and isinstance(mb, SimpleMixer)):
            if ma.kind != mb.kind:
                notes.append(f"output {i + 1}: A is a {ma.kind} mixer, B a {mb.kind} mixer")
            continue
        if (ma.output.negative, ma.output.positive, ma.output.offset, ma.output.lower,
                ma.output.upper) != (mb.output.negative, mb.output.positive, mb.output.offset,
                                     mb.output.lower, mb.output.upper):
            notes.append(f"output {i + 1}: output scalers differ: A O: {_o(ma)}, B O: {_o(mb)}")
        ga, gb = _gains(ma), _gains(mb)
        nb = _notes(mb)
        for ctrl in sorted(set(ga) | set(gb)):
            va, vb = ga.get(ctrl), gb.get(ctrl)
            coefs.append(Coefficient(i + 1, ctrl, va, vb,
                                     _explain(ctrl, va, vb, ma, mb, nb.get(ctrl, ""))))
    return Comparison(a, b, tuple(coefs), tuple(notes))


def _o(m: SimpleMixer) -> str:
    o = m.output
    return f"{o.negative} {o.positive} {o.offset} {o.lower} {o.upper}"


def format_comparison(c: Comparison, show_all: bool = False) -> str:
    """Text table: output, control, A, B, B-A and the explanation."""
    rows = []
    for k in c.coefficients:
        if not show_all and not k.differs:
            continue
        rows.append([str(k.output), c.a.output_label(k.output - 1), k.name,
                     _fmt(k.a), _fmt(k.b),
                     _fmt((k.b or 0.0) - (k.a or 0.0)), k.explanation if k.differs else "same"])
    head = [f"A: {c.a.path}", f"B: {c.b.path}"]
    if not rows:
        head.append("no coefficient differs")
    else:
        header = ["out", "label (A)", "control", "A", "B", "B-A"]
        widths = [max(len(r[j]) for r in rows + [header]) for j in range(6)]
        head.append("  ".join(h.ljust(w) for h, w in zip(header, widths)) + "  explanation")
        for r in rows:
            head.append("  ".join(x.ljust(w) for x, w in zip(r[:6], widths)) + "  " + r[6])
    head += [f"note: {n}" for n in c.notes]
    return "\n".join(head)


def _fmt(x: float | None) -> str:
    if x is None:
        return "-"
    if math.isnan(x):
        return "nan"
    return f"{x:+.4f}"
