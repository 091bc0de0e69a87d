"""MkDocs hook: the Performance page's tables, read from the benchmarks' results files.

A line ``<!-- results: NAME -->`` in a page is replaced by the figures of
``benchmarks/results/NAME.json`` (machine, date, every figure, every target with its
verdict), so the page always quotes the files as they are committed. A missing or unreadable
file is an error: the build stops and names it.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

from mkdocs.exceptions import PluginError

_MARKER = re.compile(r"^<!-- results: ([\w-]+) -->$", re.M)


def _fmt(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return "-" if v is None else ("yes" if v else "no")
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        if abs(v) >= 1000:
            return f"{v:,.0f}"
        return f"{v:.3g}" if abs(v) < 10 else f"{v:.1f}"
    if isinstance(v, list):
        return ", ".join(_fmt(x) for x in v)
    return str(v)


def _flatten(d: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            rows.extend(_flatten(v, key + "."))
        else:
            rows.append((key, v))
    return rows


def results_table(doc: dict[str, Any], src: str) -> str:
    """Markdown for one results file: provenance line, targets table, figures table."""
    m = doc["machine"]
    lines = [f"From `{src}`, {doc['date']}: host `{m['node']}`, {m['cpu_count']} CPUs "
             f"({m['processor']}), Python {m['python']}, NumPy {m['numpy']}, load average "
             f"{_fmt(m.get('load_average_1min'))} at the end of the run; settings "
             + (", ".join(f"`{k}` = {_fmt(v)}" for k, v in doc.get("settings", {}).items())
                or "defaults") + ".", ""]
    if doc["targets"]:
        lines += ["| target | value | met |", "|---|---|---|"]
        for t in doc["targets"]:
            lines.append(f"| `{t['figure']}` {t['op']} {_fmt(t['limit'])} | "
                         f"{_fmt(t['value'])} | {'yes' if t['passed'] else '**no**'} |")
        lines.append("")
    lines += ["| figure | value |", "|---|---|"]
    lines += [f"| `{k}` | {_fmt(v)} |" for k, v in _flatten(doc["figures"])]
    return "\n".join(lines) + "\n"


def on_page_markdown(markdown: str, page, config, files) -> str:
    """Replace every results marker of the page by its tables."""
    root = Path(config["config_file_path"]).parent

    def table(match: re.Match) -> str:
        rel = f"benchmarks/results/{match.group(1)}.json"
        try:
            doc = json.loads((root / rel).read_text(encoding="utf-8"))
            return results_table(doc, rel)
        except (OSError, ValueError, KeyError) as exc:
            raise PluginError(f"{page.file.src_path}: {rel}: {exc}") from None

    return _MARKER.sub(table, markdown)
