"""Numbers as people read them, and a plain text table for the command line.

One formatter for every table of the project (CLI and HTML): :func:`format_value` turns a
value into its display text by its quantity (``kind``), :func:`kind_of` tells the quantity
from a metrics key's unit suffix (``mean_us``, ``rise_time_s``, ``rmse_deg``, ...) and
:func:`text_table` lays rows out in aligned columns.

Quantities
----------
``us``      PWM pulse widths: whole microseconds (1101.4 -> "1101").
``s``       times: 3 significant digits, at most millisecond resolution, never exponent
            notation (0.1534 -> "0.153", 6.5 -> "6.50", 57.63 -> "57.6", 1174.1 -> "1174").
``deg``     angles and angular rates (``deg_s``): at most 2 decimals (16.27 -> "16.3").
``m``       lengths: at most 3 decimals (mm).
``ratio``   fractions and correlations (0..1): 3 decimals ("0.012").
``pct``     percentages: 1 decimal.
``hz``      frequencies: at most 1 decimal.
``""``      anything else: 4 significant digits, exponent notation only outside 1e-3..1e6.

A missing value (None, NaN) shows as "-"; integers as they are; booleans as "yes"/"no".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

__all__ = ["KINDS", "MISSING", "format_value", "kind_of", "text_table"]

#: text of a missing value
MISSING = "-"
#: the quantities and (significant digits, most decimals) of each
KINDS: dict[str, tuple[int, int]] = {
    "us": (0, 0), "s": (3, 3), "deg": (3, 2), "deg_s": (3, 2), "m": (3, 3),
    "ratio": (0, 3), "pct": (0, 1), "hz": (3, 1), "": (4, 6),
}
#: metrics-key suffixes and the quantity they name, longest first
_SUFFIXES = (("_deg_s", "deg_s"), ("_us", "us"), ("_deg", "deg"), ("_pct", "pct"),
             ("_hz", "hz"), ("_s", "s"), ("_m", "m"), ("fraction", "ratio"),
             ("correlation", "ratio"), ("ratio", "ratio"))


#: a table title's unit in brackets (``"mean [us]"``) and the quantity it names
_BRACKETS = {"us": "us", "s": "s", "deg": "deg", "deg/s": "deg_s", "m": "m", "%": "pct",
             "hz": "hz"}


def kind_of(key: str) -> str:
    """The quantity a metrics key names by its suffix (``"mean_us"`` -> ``"us"``) or a table
    title by its unit in brackets (``"rise [s]"`` -> ``"s"``), ``""`` when it names none."""
    k = key.lower().strip()
    if k.endswith("]") and "[" in k:
        return _BRACKETS.get(k[k.rindex("[") + 1:-1].strip(), "")
    for suffix, kind in _SUFFIXES:
        if k.endswith(suffix):
            return kind
    return ""


def _decimals(x: float, significant: int, most: int) -> int:
    """Decimals that show ``significant`` digits of ``x``, at most ``most``."""
    if x == 0 or significant == 0:
        return most
    lead = math.floor(math.log10(abs(x)))
    return max(0, min(most, significant - 1 - lead))


def format_value(value: Any, kind: str = "") -> str:
    """The display text of ``value`` as a quantity of ``kind`` (see the module docstring).

    Raises
    ------
    ValueError
        ``kind`` is not one of :data:`KINDS`.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown quantity {kind!r} (one of {', '.join(map(repr, KINDS))})")
    if value is None:
        return MISSING
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int) and kind in ("", "us"):
        return str(value)
    if not isinstance(value, (int, float)) and not hasattr(value, "__float__"):
        return str(value)
    x = float(value)
    if not math.isfinite(x):
        return MISSING if math.isnan(x) else ("inf" if x > 0 else "-inf")
    significant, most = KINDS[kind]
    if kind == "" and x != 0 and not 1e-3 <= abs(x) < 1e6:
        return f"{x:.{significant - 1}e}"
    text = f"{x:.{_decimals(x, significant, most)}f}"
    if kind == "" and "." in text:
        text = text.rstrip("0").rstrip(".")
    return text[1:] if text.startswith("-") and float(text) == 0 else text


def text_table(head: Sequence[str], rows: Sequence[Sequence[Any]],
               kinds: Sequence[str] | None = None, align: str | None = None,
               left: int = 1) -> str:
    """Rows in aligned columns under a header and a dashed rule.

    Parameters
    ----------
    head : sequence of str
        Column titles.
    rows : sequence of sequences
        Cells; strings are shown as they are, numbers with :func:`format_value`.
    kinds : sequence of str, optional
        Quantity of each column (default: :func:`kind_of` of its title).
    align : str, optional
        ``"l"`` or ``"r"`` per column; default the first ``left`` columns left, the rest right.
    left : int
        Columns aligned left when ``align`` is not given.
    """
    n = len(head)
    kinds = list(kinds) if kinds is not None else [kind_of(h) for h in head]
    align = align if align is not None else "l" * left + "r" * max(0, n - left)
    if len(kinds) != n or len(align) != n or any(len(r) != n for r in rows):
        raise ValueError(f"text_table: {n} columns, but kinds/align/rows differ in length")
    cells = [list(head)] + [[c if isinstance(c, str) else format_value(c, k)
                             for c, k in zip(r, kinds, strict=True)] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(n)]
    lines = []
    for j, r in enumerate(cells):
        lines.append("  ".join(c.ljust(w) if a == "l" else c.rjust(w)
                               for c, w, a in zip(r, widths, align, strict=True)).rstrip())
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)
