"""Interactive, self-contained HTML pages: Jinja2 templates and Bokeh figure builders.

``render_page("base.html", {"title": ..., "blocks": [...], "figures": {...}, "footer": ...})``
writes a page: ``blocks`` are dicts with one of the keys ``h2``, ``p`` (with ``muted``),
``banner`` (a class ``ok``/``warn``/``bad`` with ``title``, ``text``, ``items``), ``table``
(``head``, ``rows``, ``left``: how many columns align left; a cell ``{"href", "text"}`` is a
link), ``details`` (a summary over a ``table``), ``plot`` (the name of a figure) and
``image`` (a file linked beside the page). :mod:`.figures` builds the figures from arrays
(zoom, hover values, time axes linked across the page) and BokehJS, inlined, draws them;
:mod:`.decimate` keeps long traces small without losing their peaks.
"""

from tiltquad_px4.pages.decimate import envelope
from tiltquad_px4.pages.render import fmt, render_page

__all__ = ["envelope", "fmt", "render_page"]
