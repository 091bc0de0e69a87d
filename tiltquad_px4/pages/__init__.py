"""Interactive, self-contained HTML pages: Jinja2 templates and Bokeh figure builders.

:func:`render_page` fills a template of ``templates/`` (``base.html`` with the block list of
``blocks.html``) and inlines BokehJS; :mod:`.figures` builds zoomable, linked plots from
arrays; :mod:`.decimate` keeps long traces small without losing their peaks.
"""

from tiltquad_px4.pages.decimate import envelope
from tiltquad_px4.pages.render import fmt, render_page

__all__ = ["envelope", "fmt", "render_page"]
