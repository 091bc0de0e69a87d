"""MkDocs hook: units in square brackets in docstrings are not cross-references.

The library's docstrings state units as ``[rad]``, ``[m]`` or ``[deg]``; after another
bracketed word (``[roll, pitch, yaw] [rad]``) Markdown reads that as a reference link and
mkdocs-autorefs warns that it cannot find the target, which fails ``mkdocs build --strict``.
API objects are referred to by dotted paths (``tiltquad_px4.model.vehicle.Vehicle``), so only
unresolved targets without a dot are dropped; every other warning is kept.
"""

from __future__ import annotations

import logging
import re

_UNRESOLVED = re.compile(r"Could not find cross-reference target '([^'.]*)'")


class _UnitBrackets(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return _UNRESOLVED.search(record.getMessage()) is None


def on_config(config):
    """Install the filter on mkdocs-autorefs' loggers (the plugin is loaded by now)."""
    names = [n for n in logging.Logger.manager.loggerDict
             if n.startswith("mkdocs.plugins.mkdocs_autorefs")]
    for name in names or ["mkdocs.plugins.mkdocs_autorefs"]:
        logging.getLogger(name).addFilter(_UnitBrackets())
    return config
