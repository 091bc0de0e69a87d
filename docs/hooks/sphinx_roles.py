"""MkDocs hook: the docstrings' Sphinx roles as cross-references.

The library's docstrings name other objects with Sphinx roles (``:class:`Plant```,
``:func:`tiltquad_px4.sim.metrics.step_response```). mkdocstrings renders the role's name as
text before the code span; this hook drops it and turns a dotted target into an optional
mkdocs-autorefs link (no warning when the target is not in the manual), so the API pages read
as the docstrings mean. A leading ``~`` shows only the last component, as in Sphinx.
"""

from __future__ import annotations

import html
import re

_ROLE = re.compile(r":(?:class|func|mod|meth|data|attr|exc|obj|const):<code>(~?)([\w.]+)</code>")


def _link(match: re.Match) -> str:
    short, target = match.group(1), match.group(2)
    title = target.rsplit(".", 1)[-1] if short else target
    code = f"<code>{html.escape(title)}</code>"
    if "." not in target:
        return code
    return f'<autoref identifier="{html.escape(target)}" optional>{code}</autoref>'


def on_page_content(content: str, page, config, files) -> str:
    """Rewrite the roles in a page's HTML (before mkdocs-autorefs resolves its links)."""
    return _ROLE.sub(_link, content)
